"""Run the onboard service against the simulated vehicle, two processes over MAVLink/UDP,
from Python; then read the service's cycle log.

    python examples/serve_against_sitl.py [--duration S] [--out DIR]

Lockstep: the vehicle steps its plant once per command and the service cycles once per
estimate on virtual time, so the run is reproducible on any machine. Drop both
`--lockstep` flags for a real-time flight (50 Hz, as on the vehicle).
"""

import argparse
import json
import socket
import subprocess
import sys
from pathlib import Path


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3.0, help="flight seconds")
    ap.add_argument("--out", default=".", help="folder for the cycle log")
    args = ap.parse_args()
    port = free_udp_port()
    log = Path(args.out) / "cycles.jsonl"
    flightctl = [sys.executable, "-m", "flightctl.cli"]
    serve = subprocess.Popen(flightctl + [
        "serve", "--config", "config/flightctl.yaml", "--arm", "--lockstep",
        "--device", f"udpin:127.0.0.1:{port}", "--duration", str(args.duration),
        "--log", str(log)])
    sitl = subprocess.run(flightctl + [
        "sitl", "--scenario", "track-A", "--lockstep", "--connect",
        f"udpout:127.0.0.1:{port}", "--duration", str(args.duration)],
        capture_output=True, text=True, timeout=300)
    serve.wait(timeout=60)
    print(sitl.stdout.strip())
    cycles = [json.loads(line) for line in log.read_text().splitlines()]
    flown = [c for c in cycles if c.get("flight_t_s") is not None]
    modes = sorted({c["mode"] for c in flown})
    print(f"service: exit {serve.returncode}, {len(flown)} controller cycles, modes {modes}, "
          f"largest tube radius {max(c['rho_u_max'] for c in flown):.3f}")
    sys.exit(serve.returncode or sitl.returncode)


if __name__ == "__main__":
    main()
