"""`flightctl serve` with each controller call (feedback, prepare, initialize) timed: wall
time, thread CPU time and the thread's voluntary / involuntary context switches
(`getrusage(RUSAGE_THREAD)`), dumped as JSON to $FLIGHTCTL_EXP_OUT at exit, the cycle log
(`--log`) copied beside it. Run by `preemption.py`; not part of the test suite."""

import atexit
import json
import os
import resource
import shutil
import sys
import time

from flightctl import controllers
from flightctl.cli import main

rows: list = []   # (call, perf start s, wall ms, thread CPU ms, involuntary, voluntary)
LOG = sys.argv[sys.argv.index("--log") + 1] if "--log" in sys.argv else None


def timed(f, name):
    def call(self, *a, **k):
        r0 = resource.getrusage(resource.RUSAGE_THREAD)
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            return f(self, *a, **k)
        finally:
            t1, c1 = time.perf_counter(), time.thread_time()
            r1 = resource.getrusage(resource.RUSAGE_THREAD)
            rows.append((name, t0, (t1 - t0) * 1e3, (c1 - c0) * 1e3,
                         r1.ru_nivcsw - r0.ru_nivcsw, r1.ru_nvcsw - r0.ru_nvcsw))
    return call


for _name in ("feedback", "prepare", "initialize"):
    setattr(controllers.Controller, _name, timed(getattr(controllers.Controller, _name), _name))


@atexit.register
def _dump():
    with open(os.environ["FLIGHTCTL_EXP_OUT"], "w") as fh:
        json.dump(rows, fh)
    if LOG:
        shutil.copy(LOG, os.environ["FLIGHTCTL_EXP_OUT"] + ".log")


if __name__ == "__main__":
    sys.argv = ["flightctl"] + sys.argv[1:]
    sys.exit(main())
