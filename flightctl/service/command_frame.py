"""The service's command path in one compiled call: model input u -> the actuator frame.

`CommandOutput.encode` converts u to rotor speeds and wire controls (`flightctl.rotors
.RotorUnits`: the one finiteness check and the one clip), lays them out as the configured
actuator message (`hw_interface.actuators.ActuatorOutput`: the [0, 1] check of the wire)
and `MavlinkLink.send` packs the MAVLink 2 frame (`hw_interface._mavlink.pack_frame`). On
Python floats that chain was ~70 us a cycle on a cold cache, between the estimate and the
command. Here the same arithmetic, the same checks and the same frame are one C function
(`_SOURCE`: `frame`), compiled once per machine with the system compiler the way
`flightctl.codegen` compiles the CasADi code (cached by hash in `codegen.cache_dir()`),
and `send_all` puts the frame on the wire to every client of a listening link without
Python's socket layer. It is loaded as a small extension module (METH_FASTCALL), not
with ctypes: on a cold cache (the service sleeps 15 ms between cycles) a ctypes call
alone cost ~18 us, libffi and ctypes' argument conversion being code that no other part
of the cycle touches.

Same numbers and bytes, bit for bit: the speeds are `min(max(sqrt(max(v, 0) * scale), lo),
hi)` and the controls `(w - lo) / (hi - lo)` in double precision (IEEE operations, built
with `-ffp-contract=off` and without fast-math, so no fused multiply-add), the floats on
the wire are C's double -> float conversion (what `struct.pack('f')` does), the frame is
pymavlink's (trailing zero bytes of the payload dropped, X.25 CRC with the message's
CRC_EXTRA). `tests/test_command_frame.py` compares frames against pymavlink's encoder and
the speeds against `RotorUnits`' numpy conversion, for random and edge-case commands.

Anything the C function refuses (a non-finite u, a control outside [0, 1]) is handed back
to the Python path, which raises exactly as before; so do every input that is not a
float 4-vector, and signed links (the signature is pymavlink's SHA-256, in Python). No
compiler, or FLIGHTCTL_NO_CODEGEN set: `compiled_path` returns None and the Python path
runs alone.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import logging
import os
import shutil
import struct
import subprocess
import sys
import sysconfig
import threading

from flightctl.codegen import cache_dir
from hw_interface.actuators import (
    _ARMED_MODE,
    _HIL,
    _HIL_PAYLOAD,
    _SET_TARGET,
    _SET_TARGET_PAYLOAD,
    ActuatorOutput,
)

log = logging.getLogger(__name__)


_SOURCE = r"""
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <string.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>

/* the constants of one command path (a bytes object of this layout, `_CONSTS`) */
typedef struct {
    double lo, hi, scale;         /* rotor speed range [rad/s], input scale [rad^2/s^2] */
    int32_t order[4];             /* rotor i -> output channel order[i] */
    int32_t hil;                  /* 1: HIL_ACTUATOR_CONTROLS, 0: SET_ACTUATOR_CONTROL_TARGET */
    int32_t target_system, target_component;
    int32_t armed_mode;           /* HIL mode while armed */
} path_t;

static uint16_t crc_acc(uint16_t crc, const uint8_t *p, Py_ssize_t n) {
    for (Py_ssize_t i = 0; i < n; i++) {   /* MCRF4XX (X.25), pymavlink's x25crc */
        uint8_t tmp = (uint8_t)(p[i] ^ (uint8_t)(crc & 0xff));
        tmp = (uint8_t)(tmp ^ (uint8_t)(tmp << 4));
        crc = (uint16_t)((crc >> 8) ^ ((uint16_t)tmp << 8) ^ ((uint16_t)tmp << 3)
                         ^ ((uint16_t)tmp >> 4));
    }
    return crc;
}

static void put_f32(uint8_t *p, double v) { float f = (float)v; memcpy(p, &f, 4); }

static int small_int(PyObject *o, long *v) {          /* an int in 0..255 */
    if (!PyLong_Check(o)) return 0;
    *v = PyLong_AsLong(o);
    if (*v == -1 && PyErr_Occurred()) { PyErr_Clear(); return 0; }
    return 0 <= *v && *v <= 255;
}

/* frame(consts, u, armed, time_usec, seq, sysid, compid) -> (frame, speeds) or None.
   u: a list of 4 floats. None for anything the Python path must decide (a non-finite u,
   a control not in [0, 1], an argument out of its field's range). */
static PyObject *frame(PyObject *mod, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 7 || !PyBytes_CheckExact(args[0])
            || PyBytes_GET_SIZE(args[0]) != (Py_ssize_t)sizeof(path_t)) {
        PyErr_SetString(PyExc_TypeError, "frame(consts, u, armed, time_usec, seq, sysid, compid)");
        return NULL;
    }
    const path_t *c = (const path_t *)PyBytes_AS_STRING(args[0]);
    PyObject *ul = args[1];
    if (!PyList_CheckExact(ul) || PyList_GET_SIZE(ul) != 4) Py_RETURN_NONE;
    double u[4], w[4], ch[4];
    for (int i = 0; i < 4; i++) {
        PyObject *o = PyList_GET_ITEM(ul, i);
        if (!PyFloat_CheckExact(o)) Py_RETURN_NONE;
        u[i] = PyFloat_AS_DOUBLE(o);
        if (!isfinite(u[i])) Py_RETURN_NONE;
    }
    int armed = PyObject_IsTrue(args[2]);
    if (armed < 0) return NULL;
    if (!PyLong_Check(args[3])) Py_RETURN_NONE;
    unsigned long long time_usec = PyLong_AsUnsignedLongLong(args[3]);
    if (time_usec == (unsigned long long)-1 && PyErr_Occurred()) { PyErr_Clear(); Py_RETURN_NONE; }
    long seq, sysid, compid;
    if (!small_int(args[4], &seq) || !small_int(args[5], &sysid) || !small_int(args[6], &compid))
        Py_RETURN_NONE;
    double lo = c->lo, hi = c->hi, span = c->hi - c->lo;
    for (int i = 0; i < 4; i++) {
        double v = u[i];
        double m = (0.0 > v) ? 0.0 : v;             /* Python max(v, 0.0) */
        double s = sqrt(m * c->scale);
        s = (lo > s) ? lo : s;                      /* max(s, lo) */
        s = (hi < s) ? hi : s;                      /* min(s, hi) */
        w[i] = s;
    }
    for (int i = 0; i < 4; i++) ch[c->order[i]] = (w[i] - lo) / span;
    for (int i = 0; i < 4; i++)
        if (!(0.0 <= ch[i] && ch[i] <= 1.0)) Py_RETURN_NONE;
    uint8_t out[10 + 81 + 2];
    uint8_t *p = out + 10;
    int size, msgid, extra;
    if (c->hil) {
        size = 81; msgid = 93; extra = 47;
        memset(p, 0, 81);
        memcpy(p, &time_usec, 8);                   /* little-endian host */
        if (armed) {
            for (int i = 0; i < 4; i++) put_f32(p + 16 + 4 * i, ch[i]);
            p[80] = (uint8_t)c->armed_mode;
        }
    } else {
        size = 43; msgid = 139; extra = 168;
        memset(p, 0, 43);
        memcpy(p, &time_usec, 8);
        if (armed) {
            for (int i = 0; i < 4; i++) put_f32(p + 8 + 4 * i, ch[i]);
            put_f32(p + 8 + 4 * 7, 1.0);
        }
        p[41] = (uint8_t)c->target_system;
        p[42] = (uint8_t)c->target_component;
    }
    int n = size;
    while (n > 1 && p[n - 1] == 0) n--;
    out[0] = 0xFD; out[1] = (uint8_t)n; out[2] = 0; out[3] = 0; out[4] = (uint8_t)seq;
    out[5] = (uint8_t)sysid; out[6] = (uint8_t)compid;
    out[7] = (uint8_t)(msgid & 0xff); out[8] = (uint8_t)((msgid >> 8) & 0xff);
    out[9] = (uint8_t)(msgid >> 16);
    uint16_t crc = crc_acc(0xFFFF, out + 1, 9 + n);
    uint8_t e = (uint8_t)extra;
    crc = crc_acc(crc, &e, 1);
    out[10 + n] = (uint8_t)(crc & 0xff);
    out[11 + n] = (uint8_t)(crc >> 8);
    PyObject *bytes = PyBytes_FromStringAndSize((const char *)out, 12 + n);
    PyObject *speeds = PyList_New(4);
    PyObject *result = PyTuple_New(2);
    if (bytes == NULL || speeds == NULL || result == NULL) {
        Py_XDECREF(bytes); Py_XDECREF(speeds); Py_XDECREF(result);
        return NULL;
    }
    for (int i = 0; i < 4; i++) {
        PyObject *f = PyFloat_FromDouble(w[i]);
        if (f == NULL) { Py_DECREF(bytes); Py_DECREF(speeds); Py_DECREF(result); return NULL; }
        PyList_SET_ITEM(speeds, i, f);
    }
    PyTuple_SET_ITEM(result, 0, bytes);
    PyTuple_SET_ITEM(result, 1, speeds);
    return result;
}

#define MAX_CLIENTS 16

/* send_all(fd, data, clients) -> bool: `data` to every (host, port) of `clients` (an
   iterable), each host a dotted IPv4 address, as `MavlinkLink.send`'s loop does with
   socket.sendto (best effort: errors ignored, EINTR retried). False, and nothing sent,
   when a client is anything else or there are more than MAX_CLIENTS: the caller's
   Python loop sends then. The GIL is held: the send does not block (pymavlink's socket
   is non-blocking), and no other thread gets the interpreter between the estimate and
   the command. */
static PyObject *send_all(PyObject *mod, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3 || !PyLong_Check(args[0]) || !PyBytes_CheckExact(args[1])) {
        PyErr_SetString(PyExc_TypeError, "send_all(fd, data, clients)");
        return NULL;
    }
    int fd = (int)PyLong_AsLong(args[0]);
    if (fd < 0) { PyErr_Clear(); Py_RETURN_FALSE; }
    struct sockaddr_in to[MAX_CLIENTS];
    int count = 0;
    PyObject *it = PyObject_GetIter(args[2]);
    if (it == NULL) { PyErr_Clear(); Py_RETURN_FALSE; }
    PyObject *item;
    int ok = 1;
    while ((item = PyIter_Next(it)) != NULL) {
        long port;
        const char *host;
        if (count == MAX_CLIENTS || !PyTuple_CheckExact(item) || PyTuple_GET_SIZE(item) != 2
                || !PyUnicode_CheckExact(PyTuple_GET_ITEM(item, 0))
                || !PyLong_CheckExact(PyTuple_GET_ITEM(item, 1))
                || (host = PyUnicode_AsUTF8(PyTuple_GET_ITEM(item, 0))) == NULL
                || (port = PyLong_AsLong(PyTuple_GET_ITEM(item, 1))) < 0 || port > 65535) {
            ok = 0;
        } else {
            memset(&to[count], 0, sizeof(to[count]));
            to[count].sin_family = AF_INET;
            to[count].sin_port = htons((uint16_t)port);
            if (inet_pton(AF_INET, host, &to[count].sin_addr) != 1) ok = 0;
            count++;
        }
        Py_DECREF(item);
        if (!ok) break;
    }
    Py_DECREF(it);
    if (PyErr_Occurred()) PyErr_Clear();
    if (!ok) Py_RETURN_FALSE;
    const char *data = PyBytes_AS_STRING(args[1]);
    size_t len = (size_t)PyBytes_GET_SIZE(args[1]);
    for (int i = 0; i < count; i++) {
        while (sendto(fd, data, len, 0, (const struct sockaddr *)&to[i], sizeof(to[i])) < 0
               && errno == EINTR) {}
    }
    Py_RETURN_TRUE;
}

/* recv_into(fd, buffer) -> (n, (host, port)), or None when nothing is waiting: what
   socket.recvfrom_into does on a non-blocking IPv4 datagram socket, without raising
   BlockingIOError for "nothing waiting" (the end of every read: an exception made and
   caught, on a cold cache, each cycle). Other errors raise OSError as it does; EINTR
   runs the signal handlers and retries. MSG_DONTWAIT: it never blocks. */
static PyObject *recv_into(PyObject *mod, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2 || !PyLong_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "recv_into(fd, buffer)");
        return NULL;
    }
    int fd = (int)PyLong_AsLong(args[0]);
    if (fd == -1 && PyErr_Occurred()) return NULL;
    Py_buffer view;
    if (PyObject_GetBuffer(args[1], &view, PyBUF_WRITABLE) < 0) return NULL;
    struct sockaddr_in from;
    socklen_t from_len;
    ssize_t n;
    for (;;) {
        from_len = sizeof(from);
        memset(&from, 0, sizeof(from));
        n = recvfrom(fd, view.buf, (size_t)view.len, MSG_DONTWAIT,
                     (struct sockaddr *)&from, &from_len);
        if (n >= 0 || errno != EINTR) break;
        if (PyErr_CheckSignals() < 0) { PyBuffer_Release(&view); return NULL; }
    }
    PyBuffer_Release(&view);
    if (n < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK) Py_RETURN_NONE;
        return PyErr_SetFromErrno(PyExc_OSError);
    }
    if (from.sin_family != AF_INET || from_len < (socklen_t)sizeof(from)) {
        PyErr_SetString(PyExc_OSError, "recv_into: not an IPv4 sender");
        return NULL;
    }
    char host[INET_ADDRSTRLEN];
    if (inet_ntop(AF_INET, &from.sin_addr, host, sizeof(host)) == NULL)
        return PyErr_SetFromErrno(PyExc_OSError);
    return Py_BuildValue("(n(si))", (Py_ssize_t)n, host, (int)ntohs(from.sin_port));
}

static PyMethodDef methods[] = {
    {"recv_into", (PyCFunction)(void (*)(void))recv_into, METH_FASTCALL, "recvfrom_into"},
    {"frame", (PyCFunction)(void (*)(void))frame, METH_FASTCALL, "the actuator frame"},
    {"send_all", (PyCFunction)(void (*)(void))send_all, METH_FASTCALL, "sendto each client"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_flightctl_command_frame",
                                    NULL, -1, methods};

PyMODINIT_FUNC PyInit__flightctl_command_frame(void) { return PyModule_Create(&module); }
"""

# the layouts the C function writes, checked against pymavlink's at import
_LAYOUT = {(_HIL.id, _HIL.crc_extra, _HIL_PAYLOAD.format, _HIL_PAYLOAD.size),
           (_SET_TARGET.id, _SET_TARGET.crc_extra, _SET_TARGET_PAYLOAD.format,
            _SET_TARGET_PAYLOAD.size)}
_EXPECTED = {(93, 47, "<QQ16fB", 81), (139, 168, "<Q8fBBB", 43)}
_FLAGS = ("-O2", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared")
_CONSTS = struct.Struct("=3d4i4i")          # path_t
_MODULE = "_flightctl_command_frame"

_lock = threading.Lock()
_library: list = []          # [the module or None], filled at first use


def _compile():
    """The compiled module, or None (no compiler, FLIGHTCTL_NO_CODEGEN, a failed build,
    or a pymavlink whose layouts are not the ones written here)."""
    if _LAYOUT != _EXPECTED:
        return None
    return build_extension(_MODULE, _SOURCE, "the command path")


def build_extension(name: str, source: str, what: str):
    """The extension module `name` compiled from the C `source` with the system compiler
    (`_FLAGS`, cached by a hash of everything that goes into it in `codegen.cache_dir()`),
    or None (no compiler or headers, FLIGHTCTL_NO_CODEGEN, not CPython on a little-endian
    host, a failed build): then `what` runs in Python. `flightctl.service.handle_c` builds
    its module the same way."""
    if os.environ.get("FLIGHTCTL_NO_CODEGEN"):
        return None
    if sys.byteorder != "little" or sys.implementation.name != "cpython":
        return None
    compiler = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    include = sysconfig.get_paths().get("include")
    if compiler is None or include is None or not os.path.exists(
            os.path.join(include, "Python.h")):
        log.warning("no C compiler or no Python headers: %s runs in Python", what)
        return None
    key = (source + compiler + " ".join(_FLAGS) + include + sys.version
           + str(sysconfig.get_config_var("EXT_SUFFIX"))).encode()
    library = cache_dir() / f"{name}_{hashlib.sha256(key).hexdigest()[:16]}.so"
    if not library.exists():
        src = library.with_suffix(f".{os.getpid()}.c")
        partial = library.with_suffix(f".{os.getpid()}.tmp")
        src.write_text(source)
        try:
            subprocess.run([compiler, *_FLAGS, "-I", include, "-o", str(partial), str(src),
                            "-lm"], check=True, capture_output=True)
            os.replace(partial, library)          # atomic: a parallel process never loads half
        except (OSError, subprocess.CalledProcessError) as exc:
            log.warning("compiling %s failed (%s): it runs in Python", what, exc)
            return None
        finally:
            src.unlink(missing_ok=True)
            partial.unlink(missing_ok=True)
    loader = importlib.machinery.ExtensionFileLoader(name, str(library))
    spec = importlib.util.spec_from_file_location(name, str(library), loader=loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def library():
    """The compiled module (compiled at the first call, then cached), or None."""
    with _lock:
        if not _library:
            _library.append(_compile())
        return _library[0]


def send_all():
    """The compiled `send_all(fd, data, clients) -> bool`, or None."""
    module = library()
    return None if module is None else module.send_all


def recv_into():
    """The compiled `recv_into(fd, buffer) -> (n, address) | None`, or None."""
    module = library()
    return None if module is None else module.recv_into


_MESSAGE_FIELDS = frozenset({"controls", "mode", "flags", "group_mlx", "target_system",
                             "target_component"})


class FrameCommand:
    """An actuator command whose frame the compiled path built at encode time, for the
    sequence number and sender of `mav` then. `pack` returns those bytes when they still
    apply (nothing was sent in between), else it builds the frame again: by the same C
    call for the new sequence number, or, on a signing link, by the Python message
    (`ActuatorOutput._message`, the same fields and time)."""

    __slots__ = ("_path", "_u", "_armed", "_seq", "_sender", "_msgbuf", "time_usec")

    def __init__(self, path: CompiledCommandPath, u: list, armed: bool, time_usec: int,
                 frame: bytes, seq: int, sender: tuple):
        self._path, self._u, self._armed, self.time_usec = path, u, armed, time_usec
        self._msgbuf, self._seq, self._sender = frame, seq, sender

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        if force_mavlink1:
            raise ValueError("actuator commands are MAVLink 2 only")
        if mav.signing.sign_outgoing:
            self._msgbuf = self.python_message().pack(mav)
        elif mav.seq != self._seq or (mav.srcSystem, mav.srcComponent) != self._sender:
            self._seq, self._sender = mav.seq, (mav.srcSystem, mav.srcComponent)
            self._msgbuf = self._path.frame(self._u, self._armed, self.time_usec, mav)
        return self._msgbuf

    def python_message(self):
        """The same command as `ActuatorOutput`'s Python message (the same time)."""
        path = self._path
        controls = path.units.speeds_and_controls(self._u)[1]
        return path.actuators._message(path.actuators._channels_of(controls), self.time_usec,
                                       self._armed)

    def __getattr__(self, name: str):
        # the message's fields (`ActuatorCommand`'s: controls, mode, ...), for whoever
        # reads them instead of the bytes (tests, fakes): the Python path's, unrounded
        if name in _MESSAGE_FIELDS:
            return getattr(self.python_message(), name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def get_msgbuf(self) -> bytes:
        return self._msgbuf

    def get_type(self) -> str:
        return self._path.kind.msgname

    def get_msgId(self) -> int:  # noqa: N802  (pymavlink's name)
        return self._path.kind.id


class CompiledCommandPath:
    """u -> frame for one `RotorUnits` and one `ActuatorOutput` (its time stamps too)."""

    def __init__(self, units, actuators: ActuatorOutput, module):
        self.units, self.actuators = units, actuators
        self._frame = module.frame
        self.kind = _HIL if actuators._hil else _SET_TARGET
        self._consts = _CONSTS.pack(units.speed_min_rad_s, units.speed_max_rad_s,
                                    units.input_scale_rad2_s2, *actuators.order,
                                    1 if actuators._hil else 0, actuators.target_system,
                                    actuators.target_component, _ARMED_MODE)
        self.speeds: list[float] = [0.0] * 4      # of the last command built

    def frame(self, u: list, armed: bool, time_usec: int, mav) -> bytes | None:
        """The frame of model inputs `u` (4 floats) from `mav` now, or None (refused)."""
        built = self._frame(self._consts, u, armed, time_usec, mav.seq, mav.srcSystem,
                            mav.srcComponent)
        if built is None:
            return None
        frame, self.speeds = built
        return frame

    def encode(self, mav, u: list, armed: bool, time_usec: int) -> FrameCommand | None:
        """The command for model inputs `u` (a list of 4 floats), or None when the compiled
        path refuses it (the caller then runs the Python path, which raises)."""
        acts = self.actuators
        last = acts._last_time_usec
        if last is not None and time_usec <= last:
            time_usec = last + 1
        seq, system, component = mav.seq, mav.srcSystem, mav.srcComponent
        built = self._frame(self._consts, u, armed, time_usec, seq, system, component)
        if built is None:              # (what `frame` does, without its call)
            return None
        frame, self.speeds = built
        acts._last_time_usec = time_usec
        return FrameCommand(self, u[:], armed, time_usec, frame, seq, (system, component))


def compiled_path(units, actuators: ActuatorOutput) -> CompiledCommandPath | None:
    """The compiled command path for these units and actuators, or None (Python path)."""
    module = library()
    return None if module is None else CompiledCommandPath(units, actuators, module)
