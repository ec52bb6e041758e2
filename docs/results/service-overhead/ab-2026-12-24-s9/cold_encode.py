"""The command path's cost on a cold cache, in-process (not part of the test suite; issue
10, section 6; ninth session).

    python docs/results/service-overhead/ab-2026-12-24-s9/cold_encode.py

Before each call a 64 MB array is summed (the caches hold none of the call's code or data,
as after the service's 15 ms sleep, roughly), then `CommandOutput.encode(...).pack(...)` is
timed: the compiled path (`flightctl.service.command_frame`) and the Python path
(`compiled=False`), and the socket send alone (Python's `sendto` and the compiled
`send_all`); medians in us, 200 calls each (100 with a 15 ms sleep as well), three rounds.
Warm (back to back) for comparison.
"""

import socket
import time
import timeit

import numpy as np

from flightctl.rotors import RotorUnits
from flightctl.service import command_frame
from flightctl.service.output import CommandOutput
from hw_interface._mavlink import mavlink
from hw_interface.actuators import ActuatorOutput

units = RotorUnits(100.0, 1100.0, 1e5)
fast = CommandOutput(units, ActuatorOutput())
slow = CommandOutput(units, ActuatorOutput(), compiled=False)
mav = mavlink.MAVLink(None, 1, 191)
u = [0.31, 0.29, 0.33, 0.30]                 # the failsafe's list
junk = np.ones(8_000_000)
pc = time.perf_counter_ns


def cold(f, n=200, sleep=0.0):
    r = []
    for _ in range(n):
        junk.sum()
        if sleep:
            time.sleep(sleep)
        t = pc()
        f()
        r.append(pc() - t)
    return float(np.median(r)) / 1e3


tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
rx.bind(("127.0.0.1", 0))
rx.setblocking(False)
clients = {rx.getsockname()}
frame = bytes(60)
send_all = command_frame.send_all()


def drain():
    try:
        while True:
            rx.recv(100)
    except BlockingIOError:
        pass


def py_send():
    for a in clients:
        tx.sendto(frame, a)


def c_send():
    send_all(tx.fileno(), frame, clients)


def sends(f, n=200):
    r = []
    for _ in range(n):
        junk.sum()
        drain()
        t = pc()
        f()
        r.append(pc() - t)
    return float(np.median(r)) / 1e3


def encode_fast():
    fast.encode(mav, u, True, 0.1).pack(mav)


def encode_slow():
    slow.encode(mav, u, True, 0.1).pack(mav)


for k in range(3):
    print(f"round {k + 1}: encode+pack cold compiled {cold(encode_fast):.1f} "
          f"python {cold(encode_slow):.1f}; with a 15 ms sleep compiled "
          f"{cold(encode_fast, 100, 0.015):.1f} python {cold(encode_slow, 100, 0.015):.1f}; "
          f"sendto cold python {sends(py_send):.1f} compiled {sends(c_send):.1f}")
n = 100000
for name, f in (("compiled", encode_fast), ("python", encode_slow)):
    print(f"warm encode+pack {name}: {timeit.timeit(f, number=n) / n * 1e6:.2f} us")
