"""Soak of `flightctl serve`: RSS over time (not part of the test suite).

    nice -n 19 python docs/results/service-soak/soak.py 600 OUT_DIR

serve (real time, 50 Hz, cycle log on, rotating at 5 MB) against sitl on track-A; the
service's VmRSS every 10 s into OUT_DIR/rss.csv; a line fitted to the second half (after
warm-up) gives the growth per minute (OUT_DIR/result.json).
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[3]


def main(duration_s: float, out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = yaml.safe_load((REPO / "config" / "flightctl.yaml").read_text())
    cfg["log_max_bytes"] = 5_000_000
    (out / "soak.yaml").write_text(yaml.safe_dump(cfg))
    cli = [sys.executable, "-m", "flightctl.cli"]
    serve = subprocess.Popen(
        cli + ["serve", "--config", str(out / "soak.yaml"), "--arm", "--device",
               f"udpin:127.0.0.1:{port}", "--log", str(out / "serve.jsonl")],
        stdout=open(out / "serve.out", "w"), stderr=subprocess.STDOUT)
    time.sleep(8)                                 # controller initialised
    sitl = subprocess.Popen(
        cli + ["sitl", "--scenario", "track-A", "--duration", str(duration_s + 30),
               "--connect", f"udpout:127.0.0.1:{port}"],
        stdout=open(out / "sitl.out", "w"), stderr=subprocess.STDOUT)
    t0 = time.monotonic()
    samples = []
    with open(out / "rss.csv", "w") as fh:
        while time.monotonic() - t0 < duration_s and serve.poll() is None:
            status = Path(f"/proc/{serve.pid}/status").read_text().splitlines()
            rss_mb = int(next(v for v in status if v.startswith("VmRSS")).split()[1]) / 1024
            t = time.monotonic() - t0
            samples.append((t, rss_mb))
            fh.write(f"{t:.1f},{rss_mb:.3f}\n")
            fh.flush()
            time.sleep(10)
    serve.send_signal(signal.SIGINT)
    serve.wait(30)
    sitl.terminate()
    sitl.wait(30)
    a = np.array(samples)
    half = a[a[:, 0] >= a[-1, 0] / 2]
    result = {"duration_s": duration_s, "rss_first_mb": a[0, 1], "rss_last_mb": a[-1, 1],
              "slope_mb_per_min_second_half": np.polyfit(half[:, 0] / 60, half[:, 1], 1)[0],
              "samples": len(a), "load": os.getloadavg()}
    (out / "result.json").write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    print(main(float(sys.argv[1]), Path(sys.argv[2])))
