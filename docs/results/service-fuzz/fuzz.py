"""Fuzz a flying `flightctl serve` (not part of the test suite; issue 10, section 1).

    nice -n 19 python docs/results/service-fuzz/fuzz.py 60 OUT_DIR [RATE_PER_S [BUDGET_MS]]

serve (real time, 50 Hz, config/flightctl.yaml) against `flightctl sitl` on track-A; once
armed, a third process sends RATE_PER_S datagrams a second (default 500) cycling through
the KINDS below (bad framing, bad values, finite but absurd values, spoofed time stamps
and commands from strangers) to the service's port. Then the timer probe at 50 Hz for the
same time, for the skipped periods this machine's scheduler alone causes. Results (cycle
work median / p99 / max and their ratio, skipped periods, rejections by reason, commands
out of range) into OUT_DIR/result.json; the plant's own verdict (sitl's `event`) beside.
FUZZ_REALTIME (JSON, e.g. '{"prewarm_every_s": 0}') overrides keys of the service's
`realtime` section, for a before/after in one sitting.
"""

import json
import math
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(REPO))

from flightctl.bench import timer_probe  # noqa: E402
from flightctl.model import hover_state  # noqa: E402
from hw_interface._mavlink import mavlink  # noqa: E402
from hw_interface.odometry import encode_odometry  # noqa: E402

F32_MAX = float(np.finfo(np.float32).max)


def packed(msg_fn, system_id=1, component_id=1):
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    return bytes(msg_fn(mav).pack(mav))


def odometry(mutate=None, time_s=None, system_id=1, component_id=2, reset_counter=0):
    """An ODOMETRY from another component of the vehicle's system (so the vehicle's own
    200 Hz stream does not supersede it before it is decoded), hovering at 1 m."""
    def build(mav):
        t = time.monotonic() if time_s is None else time_s
        m = encode_odometry(mav, t, hover_state([0.0, 0.0, 1.0]), reset_counter=reset_counter)
        if mutate:
            mutate(m)
        return m
    return lambda: packed(build, system_id, component_id)


def setter(**fields):
    def mutate(m):
        for k, v in fields.items():
            setattr(m, k, v)
    return mutate


def command(cmd, p1, system_id, component_id=1):
    return lambda: packed(lambda mav: mav.command_long_encode(
        1, 191, cmd, 0, p1, 0, 0, 0, 0, 0, 0), system_id, component_id)


def corrupt_crc(make):
    def f():
        b = bytearray(make())
        b[-1] ^= 0xFF
        return bytes(b)
    return f


KINDS = {
    "nan_position": odometry(setter(x=math.nan)),
    "inf_velocity": odometry(setter(vz=math.inf)),
    "bad_quaternion": odometry(setter(q=[2.0, 0.0, 0.0, 0.0])),
    "zero_quaternion": odometry(setter(q=[0.0, 0.0, 0.0, 0.0])),
    "wrong_frame": odometry(setter(frame_id=mavlink.MAV_FRAME_BODY_FRD)),
    "time_backwards": odometry(time_s=1e-6),
    "time_far_future": odometry(time_s=2.0**62 * 1e-6),
    "wrong_system": odometry(system_id=7),
    "absurd_position": odometry(setter(x=1e30, y=-1e30, z=1e30)),
    "f32max_position": odometry(setter(x=F32_MAX, y=F32_MAX, z=-F32_MAX)),
    "f32max_velocity": odometry(setter(vx=F32_MAX, vy=-F32_MAX, vz=F32_MAX)),
    "absurd_rates": odometry(setter(rollspeed=1e30, pitchspeed=-1e30, yawspeed=1e30)),
    "absurd_reset": odometry(setter(x=1e30), reset_counter=9),
    "far_but_finite": odometry(setter(x=5e4, y=-5e4, z=-1e4)),
    "fast_but_finite": odometry(setter(vx=300.0)),
    "random_bytes": lambda: bytes(np.random.default_rng().integers(0, 256, 200,
                                                                  dtype=np.uint8)),
    "truncated": lambda: odometry()()[:40],
    "oversized": lambda: odometry()() * 40,
    "mavlink1": lambda: b"\xfe\x09\x00\x01\x01\x00" + bytes(11),
    "bad_crc": corrupt_crc(odometry()),
    "unknown_message": lambda: bytes([0xFD, 4, 0, 0, 0, 1, 1, 0x39, 0x30, 0x00])
    + bytes(4) + struct.pack("<H", 0),
    "disarm_from_stranger": command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 77),
    "arm_from_stranger": command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 77),
    "land_from_stranger": command(mavlink.MAV_CMD_NAV_LAND, 0.0, 42),
    "absurd_attitude": lambda: packed(lambda mav: mav.attitude_quaternion_encode(
        int(time.monotonic() * 1e3) % 2**32, 5.0, 0.0, 0.0, 0.0, 1e30, 1e30, 1e30), 1, 1),
    "absurd_vfr_hud": lambda: packed(lambda mav: mav.vfr_hud_encode(
        0.0, 0.0, 0, 0, 1e30, 1e30), 1, 1),
}


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main(duration_s: float, out: Path, rate_per_s: float = 500.0,
         budget_ms: float = 0.0) -> dict:
    """`budget_ms` replaces realtime.cycle_budget_ms (0: the config's, half the period)."""
    out.mkdir(parents=True, exist_ok=True)
    port = free_port()
    config = out / "serve.yaml"
    cfg = yaml.safe_load((REPO / "config" / "flightctl.yaml").read_text())
    cfg["realtime"]["cycle_budget_ms"] = budget_ms
    # FUZZ_REALTIME='{"prewarm_every_s": 0}': other realtime settings, for an A/B
    cfg["realtime"].update(json.loads(os.environ.get("FUZZ_REALTIME", "{}")))
    config.write_text(yaml.safe_dump(cfg))
    cli = [sys.executable, "-m", "flightctl.cli"]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    log = out / "serve.jsonl"
    serve = subprocess.Popen(
        cli + ["serve", "--config", str(config), "--arm",
               "--duration", str(duration_s), "--device", f"udpin:127.0.0.1:{port}",
               "--log", str(log)],
        env=env, stdout=open(out / "serve.out", "w"), stderr=subprocess.STDOUT)
    sitl = subprocess.Popen(
        cli + ["sitl", "--scenario", "track-A", "--duration", str(duration_s + 5),
               "--connect", f"udpout:127.0.0.1:{port}"],
        env=env, stdout=open(out / "sitl.out", "w"), stderr=subprocess.STDOUT)
    end = time.monotonic() + 120
    while time.monotonic() < end and not (log.exists() and '"armed": true' in log.read_text()):
        time.sleep(0.05)
    sent = dict.fromkeys(KINDS, 0)
    makers = list(KINDS.items())
    gap_s = 1.0 / rate_per_s
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        t_next = time.monotonic()
        stop = t_next + duration_s
        i = 0
        while time.monotonic() < stop and serve.poll() is None:
            name, make = makers[i % len(makers)]
            sock.sendto(make(), ("127.0.0.1", port))
            sent[name] += 1
            i += 1
            t_next += gap_s
            time.sleep(max(0.0, t_next - time.monotonic()))
    serve.wait(timeout=120)
    sitl.wait(timeout=120)
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    cycles = [r for r in lines if "k" in r]
    armed = [r for r in cycles if r["armed"]]
    work = np.array([r["work_ms"] for r in armed])
    summary = lines[-1]
    extra = summary["extra"]
    out_of_range = sum(1 for r in cycles for w in r["command_rad_s"]
                       if not (math.isfinite(w) and 0.0 <= w <= 1100.0))
    probe = timer_probe(50.0, duration_s)
    result = {
        "duration_s": duration_s, "datagrams_sent": sum(sent.values()), "kinds": len(KINDS),
        "sent": sent, "cycles_armed": len(armed),
        "work_ms": {"median": float(np.median(work)), "p99": float(np.percentile(work, 99)),
                    "max": float(work.max())},
        "worst_over_median": float(work.max() / np.median(work)),
        # the same without the cycles that initialise the controller (arming, an estimator
        # reset): Gauss-Newton iterations and a fresh QP by design, not the fuzz's doing
        "worst_over_median_not_initialising": float(
            max(r["work_ms"] for r in armed if not r.get("reinitialised"))
            / np.median(work)),
        # what the five longest cycles spent their time on (the cause, not only the ratio)
        "worst_cycles": [{key: armed[i].get(key) for key in (
            "k", "work_ms", "receive_ms", "feedback_ms", "preparation_ms", "qp_status",
            "qp_iterations", "reinitialised", "mode")}
            for i in np.argsort(work)[::-1][:5]],
        "cycles_over_3x_median": int(np.count_nonzero(work > 3 * np.median(work))),
        "skipped_periods": extra["skipped periods"],
        "qp_over_budget": extra.get("qp over budget"),
        "cycle_budget_ms": extra.get("cycle budget ms"),
        "modes": summary["summary"].get("modes"),
        "odometry_rejected": extra["odometry rejected"], "link_dropped": extra["link dropped"],
        "commands": extra["commands"], "commands_out_of_range": out_of_range,
        "serve_rc": serve.returncode,
        "sitl_tail": (out / "sitl.out").read_text().strip().splitlines()[-3:],
        "timer_probe_50hz": probe, "load_average": os.getloadavg(),
    }
    (out / "result.json").write_text(json.dumps(result, indent=1))
    if os.environ.get("FUZZ_KEEP_LOG") != "1":
        log.unlink()                   # large; the figures are in result.json
    return result


if __name__ == "__main__":
    args = sys.argv[1:]
    print(json.dumps(main(float(args[0]), Path(args[1]),
                          float(args[2]) if len(args) > 2 else 500.0,
                          float(args[3]) if len(args) > 3 else 0.0), indent=1))
