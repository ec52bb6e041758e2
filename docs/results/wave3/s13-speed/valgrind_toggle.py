"""`toggle()`: CALLGRIND_TOGGLE_COLLECT from Python (a tiny ctypes library built on first use
into $FLIGHTCTL_CACHE_DIR), so that callgrind counts only the instructions between two calls
(run with --collect-atstart=no). Outside valgrind the client request is a no-op."""
import ctypes
import os
import subprocess

_SRC = "#include <valgrind/callgrind.h>\nvoid toggle(void) { CALLGRIND_TOGGLE_COLLECT; }\n"
_so = os.path.join(os.environ.get("FLIGHTCTL_CACHE_DIR", "/tmp"), "valgrind_toggle.so")
if not os.path.exists(_so):
    c = _so[:-3] + ".c"
    with open(c, "w") as f:
        f.write(_SRC)
    subprocess.run(["cc", "-O2", "-shared", "-fPIC", c, "-o", _so], check=True)
toggle = ctypes.CDLL(_so).toggle
