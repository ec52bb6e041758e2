"""Compile CasADi functions to C once, cache the shared library, call it into numpy buffers.

The C source is generated on every start (milliseconds) and hashed; the library is built
only when no library of that hash is cached yet. Without a C compiler the CasADi virtual
machine runs the same functions (about ten times slower), and a log line says so.

Small dense kernels (the gain recursion, the DARE, the tubes: `native=True`) are built with
`-O3 -march=native`: fused multiply-adds and vector registers halve their time. Such a
library only runs on the CPU it was built for, so its cache key includes this CPU's
identity; if the compiler refuses the flags, the portable `-O2` build is used.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

log = logging.getLogger(__name__)


def cache_dir() -> Path:
    root = os.environ.get("FLIGHTCTL_CACHE_DIR") or Path.home() / ".cache" / "flightctl"
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


PORTABLE_FLAGS = ("-O2",)
NATIVE_FLAGS = ("-O3", "-march=native")


@functools.lru_cache(maxsize=1)
def cpu_identity() -> str:
    """What a `-march=native` build depends on: the CPU model and its feature flags."""
    try:
        info = Path("/proc/cpuinfo").read_text().split("\n\n")[0]
    except OSError:
        return platform.machine() + platform.processor()
    return "\n".join(line for line in info.splitlines()
                     if line.split(":")[0].strip() in ("model name", "flags", "Features"))


def compile_functions(functions: list[ca.Function], name: str,
                      description: str = "", optimisation: str = "-O2",
                      native: bool = False) -> dict[str, ca.Function]:
    """Return the functions by name, backed by a compiled library when a compiler exists.
    `description` ("the model for N = 35") names the work in the progress log line;
    `optimisation` the compiler's -O level (portable code either way); `native` builds
    for this CPU instead (NATIVE_FLAGS)."""
    compiler = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if compiler is None or os.environ.get("FLIGHTCTL_NO_CODEGEN"):
        log.warning("no C compiler (or FLIGHTCTL_NO_CODEGEN set): running %s in the CasADi "
                    "virtual machine, expect about ten times slower linearisation", name)
        return {f.name(): f for f in functions}
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for f in functions:
            gen.add(f)
        source_path = Path(gen.generate(tmp + os.sep))
        source = source_path.read_bytes()
        flags = "" if optimisation == "-O2" else optimisation   # -O2 libraries keep their hash
        key = source + compiler.encode() + flags.encode()
        if native:
            key += " ".join(NATIVE_FLAGS).encode() + cpu_identity().encode()
        digest = hashlib.sha256(key).hexdigest()[:16]
        library = cache_dir() / f"{name}_{digest}.so"
        if not library.exists():
            log.info("compiling %s to C: once per machine per setting, about 5-20 s "
                     "(cached in %s)", description or name, library)
            start = time.monotonic()
            partial = library.with_suffix(f".{os.getpid()}.tmp")
            command = [compiler, "-fPIC", "-shared", "-o", str(partial), str(source_path),
                       "-lm"]
            try:
                subprocess.run(command + (list(NATIVE_FLAGS) if native else [optimisation]),
                               check=True, capture_output=True)
            except subprocess.CalledProcessError:
                if not native:
                    raise
                log.warning("%s refused %s: building %s portably", compiler,
                            " ".join(NATIVE_FLAGS), name)
                subprocess.run(command + list(PORTABLE_FLAGS), check=True,
                               capture_output=True)
            os.replace(partial, library)  # atomic: parallel workers never load a partial file
            log.info("compiled %s in %.1f s", description or name, time.monotonic() - start)
    return {f.name(): ca.external(f.name(), str(library)) for f in functions}


class BufferedCall:
    """A CasADi function bound to preallocated numpy arrays: one call, no conversions.

    CasADi stores matrices column-major, so a (rows, cols) output lands in a numpy array of
    shape (cols, rows); `outputs[i]` are those raw arrays and callers take views of them.
    """

    def __init__(self, function: ca.Function):
        self.inputs = [np.zeros((function.size_in(i)[1], function.size_in(i)[0]))
                       for i in range(function.n_in())]
        self.outputs = [np.zeros((function.size_out(i)[1], function.size_out(i)[0]))
                        for i in range(function.n_out())]
        for i in range(function.n_out()):
            if function.sparsity_out(i).nnz() != function.numel_out(i):
                raise ValueError(f"{function.name()} output {i} is sparse: densify it")
        self._buffer, self._eval = function.buffer()
        for i, arr in enumerate(self.inputs):
            self._buffer.set_arg(i, memoryview(arr))
        for i, arr in enumerate(self.outputs):
            self._buffer.set_res(i, memoryview(arr))

    def bind_input(self, i: int, array: np.ndarray) -> None:
        """Read input i from `array` (float64, C-contiguous, of its size) from now on:
        state that lives outside, shared by several functions, without a copy per call."""
        if (array.dtype != np.float64 or not array.flags.c_contiguous
                or array.size != self.inputs[i].size):
            raise ValueError(f"input {i}: expected a contiguous float64 array of "
                             f"{self.inputs[i].size} values")
        self.inputs[i] = array
        self._buffer.set_arg(i, memoryview(array))

    def __call__(self) -> None:
        self._eval()
