"""Child processes that end with the process that started them.

`flightctl faults` starts one `flightctl sitl --with-serve` at a time, each in its own
session (so that a hung flight is ended with its service by one `killpg`), and `sitl`
starts `flightctl serve`. A session of its own also means that a signal to the parent does
not reach the child: a killed `faults` run once left a lockstep vehicle running on its own
for 1 h 50 min. `die_with_parent` makes the kernel send the child a signal when its parent
ends, however it ends (SIGKILL included): Linux's PR_SET_PDEATHSIG, set in the child
between fork and exec. Elsewhere it does nothing.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM):
    """A `preexec_fn` for `subprocess.Popen`: the child gets `sig` when this process ends.

    (The kernel ties it to the thread that forks: call Popen from the main thread.)"""
    parent = os.getpid()

    def preexec() -> None:
        if not sys.platform.startswith("linux"):
            return
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        if os.getppid() != parent:        # the parent ended before the prctl took hold
            os.kill(os.getpid(), int(sig))

    return preexec
