"""The commands of a deterministic flight, for a before/after comparison of the service's
ordering, and (since the ninth session) every datagram it sent to the vehicle socket in each
cycle, in hex, compared byte for byte (not part of the test suite; issue 10, section 6).

    python docs/results/service-overhead/commands_equal.py OUT.json [CYCLES]
    python docs/results/service-overhead/commands_equal.py --compare A.json B.json
    PREFETCH=1 python docs/results/service-overhead/commands_equal.py OUT.json [CYCLES]

One process: the service built by `build_service` from config/flightctl.yaml on a real
loopback MavlinkLink, its cycles on virtual ticks with the budget off (so that nothing
depends on the machine's speed), and a vehicle socket that sends what `flightctl sitl`
sends in a period (4 ODOMETRY, 4 ATTITUDE_QUATERNION, a VFR_HUD) of the state the
controller's own prediction reaches. Cycles 200-211 get no ODOMETRY (LEVEL, then the
recovery), cycle 300's newest ODOMETRY has a bad CRC, cycle 400 gets one at |r| = 1e30.
Writes each cycle's mode, estimate state, QP status, iterations and rotor command; run it
against two checkouts (PYTHONPATH) and compare. Two runs of one checkout give one of two
results, bit-identical or 7.2e-10 rad/s apart (numpy and ProxQP results depend on how
arrays are aligned in memory).
"""

import json
import os
import socket
import sys
import time

import numpy as np

from flightctl.service import loop
from flightctl.service.config import load_service_config
from hw_interface._mavlink import mavlink
from hw_interface.autopilot import encode_attitude_quaternion, encode_vfr_hud
from hw_interface.odometry import encode_odometry

PREFETCH = os.environ.get("PREFETCH") == "1"
"""PREFETCH=1 (eleventh session): the loop's prefetch and precheck before each cycle, as
`Service.run` does them in its slack (then the compiled message handling of
`flightctl.service.handle_c` takes the prechecked ODOMETRY too)."""

REPO = os.path.join(os.path.dirname(os.path.abspath(loop.__file__)), "..", "..")
T0_S = 1000.0


def fly(cycles: int) -> list[dict]:
    cfg = load_service_config(os.path.join(REPO, "config", "flightctl.yaml"),
                              **{"link.device": "udpin:127.0.0.1:0", "log_path": os.devnull})
    svc = loop.build_service(cfg, arm=True)
    svc.budget_s = None
    ctrl = svc.controller
    svc.start()
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    address = svc.link.local_address
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    x = np.array(svc.parts.initial_state, float)
    period = svc.period_s
    out = []
    for k in range(cycles):
        flying = svc.failsafe.mode.value in ("nominal", "fallback")
        if svc.failsafe.armed and ctrl.prediction is not None and flying:
            x_next = ctrl.prediction.x[1].copy()
        else:
            x_next = x.copy()
            x_next[0] += 1e-4          # not a frozen estimator
        for i in range(1, 5):
            xi = x + (x_next - x) * (i / 4)
            xi[6:10] /= np.linalg.norm(xi[6:10])
            t_s = k * period + i * period / 4
            if not 200 <= k < 212:
                odometry = bytearray(encode_odometry(mav, t_s, xi).pack(mav))
                if k == 300 and i == 4:
                    odometry[20] ^= 0xFF
                vehicle.sendto(bytes(odometry), address)
            vehicle.sendto(bytes(encode_attitude_quaternion(mav, t_s, xi[6:10], xi[10:13])
                                 .pack(mav)), address)
        if k == 400:
            absurd = x_next.copy()
            absurd[0] = 1e30
            vehicle.sendto(bytes(encode_odometry(mav, (k + 1) * period + 1e-4, absurd)
                                 .pack(mav)), address)
        vehicle.sendto(bytes(encode_vfr_hud(mav, float(x_next[2]), float(x_next[5]))
                             .pack(mav)), address)
        x = x_next.copy()
        time.sleep(0.001)                                   # the datagrams in the socket
        tick = T0_S + (k + 1) * period + 0.001
        if PREFETCH:              # what the loop does in its slack before a cycle
            early = svc.link.prefetch(loop.POLL_MAX_MESSAGES, loop.NEWEST_ONLY)
            if early:
                svc.tracker.precheck(early)
        rec = svc.cycle(k, tick, tick)
        time.sleep(0.0005)                                  # what it sent, in our socket
        sent = []
        vehicle.setblocking(False)
        while True:
            try:
                sent.append(vehicle.recv(4096).hex())
            except BlockingIOError:
                break
        out.append({"k": k, "mode": rec.mode, "u": rec.command_rad_s, "est": rec.estimate,
                    "qp": rec.qp_status, "it": rec.qp_iterations, "wire": sent})
    svc.shutdown()
    return out


def compare(a_path: str, b_path: str) -> str:
    a, b = json.load(open(a_path)), json.load(open(b_path))
    same = len(a) == len(b) and all(r[key] == s[key] for r, s in zip(a, b, strict=True)
                                    for key in ("mode", "est", "qp", "it"))
    d = max(float(np.max(np.abs(np.subtract(r["u"], s["u"])))) for r, s in zip(a, b, strict=True))
    modes = {}
    for r in a:
        modes[r["mode"]] = modes.get(r["mode"], 0) + 1
    text = (f"{len(a)} cycles {modes}; modes, estimate states, QP statuses and iterations "
            f"equal: {same}; largest command difference {d:.3g} rad/s")
    if "wire" not in a[0] or "wire" not in b[0]:
        return text + " (no datagrams recorded: flown before the ninth session)"
    wire = [r["wire"] == s["wire"] for r, s in zip(a, b, strict=True)]
    frames = sum(len(r["wire"]) for r in a)
    actuator = [f for r in a for f in r["wire"] if f[14:20] == "5d0000"]
    return (text + f"; datagrams sent {frames} (HIL_ACTUATOR_CONTROLS {len(actuator)}), "
            f"cycles whose datagrams are byte-identical: {sum(wire)} of {len(wire)}")


if __name__ == "__main__":
    if sys.argv[1] == "--compare":
        print(compare(sys.argv[2], sys.argv[3]))
    else:
        flown = fly(int(sys.argv[2]) if len(sys.argv) > 2 else 700)
        with open(sys.argv[1], "w") as fh:
            json.dump(flown, fh)
