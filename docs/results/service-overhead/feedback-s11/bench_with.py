"""`flightctl bench --service-overhead S` with controller settings applied to the service's
controller (not part of the test suite; issue 10, section 6, eleventh session).

    python docs/results/service-overhead/feedback-s11/bench_with.py S [KEY=VALUE ...]

The bench generates its own scenario file (track-A's circuit, `tracking_sim` controller),
so a service YAML cannot reach the controller's settings; here the serve process runs
through this file (`--serve`), which applies KEY=VALUE (e.g. qp.affine_feedback=true) to
the scenario's controller before the service builds it, and prints at exit what
`flightctl.affine` counted. Without KEY=VALUE it is the plain bench. Prints the bench's
report (as `flightctl bench --service-overhead S`).
"""

import json
import os
import subprocess
import sys

HERE = os.path.abspath(__file__)


def _value(text: str):
    import yaml
    return yaml.safe_load(text)     # true/false, numbers, strings as in the YAML files


def bench(duration_s: float, sets: list[str]) -> None:
    from flightctl.service import bench as b
    popen = subprocess.Popen

    def wrapped(cmd, *a, **k):
        if "serve" in cmd and sets:
            i = cmd.index("-m")
            cmd = cmd[:i] + [HERE, "--serve", json.dumps(sets)] + cmd[i + 2:]
        return popen(cmd, *a, **k)

    b.subprocess.Popen = wrapped
    print(b.format_overhead(b.service_overhead(duration_s)))


def serve(sets: list[str], argv: list[str]) -> int:
    import atexit

    from flightctl.cli import main
    from flightctl.config import replace_path
    from flightctl.service import loop

    make = loop.make_controller
    built = []

    def make_controller(kind, scenario, **kw):
        cfg = scenario.controller
        for item in sets:
            key, _, value = item.partition("=")
            cfg = replace_path(cfg, key, _value(value))
        c = make(kind, scenario.with_controller(cfg), **kw)
        built.append(c)
        return c

    loop.make_controller = make_controller

    @atexit.register
    def _counts():
        a = getattr(built[-1].rti, "affine", None) if built else None
        if a is not None and os.environ.get("AFFINE_COUNTS"):
            with open(os.environ["AFFINE_COUNTS"], "a") as fh:
                fh.write(json.dumps({k: getattr(a, k) for k in (
                    "prepared", "guessed", "stepped", "unprepared", "accepted",
                    "rejected_primal", "rejected_dual", "corrected")}) + "\n")

    if os.environ.get("KEEP_LOG") and "--log" in argv:   # the cycle log, kept at exit
        log = argv[argv.index("--log") + 1]
        atexit.register(lambda: os.path.exists(log) and __import__("shutil").copy(
            log, os.environ["KEEP_LOG"]))
    sys.argv = ["flightctl"] + argv
    return main()


if __name__ == "__main__":
    if sys.argv[1] == "--serve":
        sys.exit(serve(json.loads(sys.argv[2]), sys.argv[3:]))
    bench(float(sys.argv[1]), sys.argv[2:])
