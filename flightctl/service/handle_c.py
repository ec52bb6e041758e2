"""The usual received messages of a cycle handled in one compiled call (issue 10, section 6).

`Service._handle` passes each received message to its handler: a vehicle ODOMETRY through
the estimate gate (`hw_interface.odometry.OdometryFilter.process`) into the tracker
(`flightctl.service.estimate.EstimateTracker.on_odometry`) and, with a degraded mode, into
its pending inputs; ATTITUDE_QUATERNION and VFR_HUD through their continuity checks
(`hw_interface.autopilot.AttitudeContinuity`, `ClimbContinuity`) into the pending inputs.
In Python that was ~50 us of a nominal cycle on a cold cache (the loop sleeps 15 ms between
cycles), between the estimate and the command: a dozen Python calls and their frames for
a few float comparisons. Here `handle(ctx, msgs, start, read_s, read_perf_s)` does the
usual case of those three on the same Python objects, in C, with the same arithmetic
(IEEE double, no fused multiply-add: `command_frame._FLAGS`), the same order of checks and
the same state written (the same objects: the gate's and the tracker's attributes, the
streams' `_last` tuples, the pending inputs' log entries). It stops, having changed
nothing for that message, at the first message it does not handle: the caller hands
that one to the Python handler (`Service._handle_one`) and calls it again for the rest.
So every check stays where it was, in Python, for everything but the usual case:

* ODOMETRY: handled only if it is the very message the slack's `OdometryFilter.precheck`
  checked (decoded, plausible, step from the last accepted estimate checked and passed)
  with the gate unchanged since, from the vehicle's system with the accepted reset counter,
  its time after the last accepted one and not ahead of the local clock beyond the
  tolerance, and no reset stream being confirmed. Anything else (every rejection, a reset,
  a re-anchoring, a first estimate, no precheck) goes to the Python gate, which counts it
  by its reason.
* ATTITUDE_QUATERNION, VFR_HUD (`hw_interface.autopilot`'s struct messages): of another
  system skipped, as in Python; accepted by the continuity check: logged into the pending
  inputs; refused: handed to Python, which refuses it again and counts it.

`tests/test_handle_c.py` runs the same random and hostile message sequences (decoded by
pymavlink and by the link's struct decoders; NaN, inf, float32 extremes, truncated
payloads) through a service with and without this path and compares every state and
count. No compiler, or FLIGHTCTL_NO_CODEGEN set: `compiled_handler` returns None and the
Python handler runs alone.
"""

from __future__ import annotations

import threading

from flightctl.service.command_frame import build_extension

_SOURCE = r"""
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

/* the context tuple's layout (`compiled_handler`) */
enum { C_TRACKER, C_GATE, C_PENDING, C_ATT, C_VFR, C_VEHICLE, C_FIX, C_MESSAGE,
       C_COMPACT_LEN, C_ODOM_T, C_ATT_T, C_VFR_T, C_ESTIMATE_T, C_LEN };

static PyObject *s_pre, *s_accepted_count, *s_plausibility, *s_quaternion_tolerance,
    *s_last_time_usec, *s_reset_counter, *s_time_usec, *s_max_offset_s,
    *s_time_jump_tolerance_s, *s_reset_candidate, *s_candidate, *s_new_time_base,
    *s_prechecks_used, *s_last_x, *s_values, *s_estimate, *s_repeats, *s_read_s,
    *s_read_perf_s, *s_new, *s_vehicle_ok, *s_component, *s_src_system, *s_src_component,
    *s_x, *s_log, *s_compact, *s_last, *s_fresh_s, *s_q1, *s_q2, *s_q3, *s_q4,
    *s_time_boot_ms, *s_rate_max_rad_s, *s_noise_rad, *s_alt, *s_climb, *s_limits,
    *s_jitter_s, *s_acceleration_max_m_s2, *s_velocity_noise_m_s, *s_speed_max_m_s,
    *s_position_noise_m, *s_msg_reset_counter;

/* a number as Python's float arithmetic sees it: a float, or an int exactly a double */
static int num(PyObject *o, double *v) {
    if (PyFloat_CheckExact(o)) { *v = PyFloat_AS_DOUBLE(o); return 1; }
    if (PyLong_CheckExact(o)) {
        int overflow;
        long long i = PyLong_AsLongLongAndOverflow(o, &overflow);
        if (overflow || (i == -1 && PyErr_Occurred())) { PyErr_Clear(); return 0; }
        if (i > (1LL << 53) || i < -(1LL << 53)) return 0;
        *v = (double)i;
        return 1;
    }
    return 0;
}

static int num_attr(PyObject *o, PyObject *name, double *v) {
    PyObject *a = PyObject_GetAttr(o, name);
    if (a == NULL) { PyErr_Clear(); return 0; }
    int ok = num(a, v);
    Py_DECREF(a);
    return ok;
}

/* an int attribute as a C long long (0: not an exact int of that range) */
static int int_attr(PyObject *o, PyObject *name, long long *v) {
    PyObject *a = PyObject_GetAttr(o, name);
    if (a == NULL) { PyErr_Clear(); return 0; }
    int ok = 0;
    if (PyLong_CheckExact(a)) {
        int overflow;
        *v = PyLong_AsLongLongAndOverflow(a, &overflow);
        ok = !overflow && !(*v == -1 && PyErr_Occurred());
        if (!ok) PyErr_Clear();
    }
    Py_DECREF(a);
    return ok;
}

/* a new reference to the attribute, or NULL with no error set */
static PyObject *attr(PyObject *o, PyObject *name) {
    PyObject *a = PyObject_GetAttr(o, name);
    if (a == NULL) PyErr_Clear();
    return a;
}

static int set_int(PyObject *o, PyObject *name, long long v) {
    PyObject *i = PyLong_FromLongLong(v);
    if (i == NULL) return -1;
    int r = PyObject_SetAttr(o, name, i);
    Py_DECREF(i);
    return r;
}

/* `PendingInputs` `fix` / `message`: (kind, value, read_s, True) onto its log, then
   `_compact()` at its length */
static int pend(PyObject *ctx, PyObject *kind, PyObject *value, PyObject *read_s) {
    PyObject *pending = PyTuple_GET_ITEM(ctx, C_PENDING);
    PyObject *log = PyObject_GetAttr(pending, s_log);
    if (log == NULL) return -1;
    if (!PyList_CheckExact(log)) {
        Py_DECREF(log);
        PyErr_SetString(PyExc_TypeError, "PendingInputs._log is not a list");
        return -1;
    }
    PyObject *item = PyTuple_Pack(4, kind, value, read_s, Py_True);
    if (item == NULL || PyList_Append(log, item) < 0) {
        Py_XDECREF(item); Py_DECREF(log);
        return -1;
    }
    Py_DECREF(item);
    Py_ssize_t n = PyList_GET_SIZE(log);
    Py_DECREF(log);
    if (n >= PyLong_AsSsize_t(PyTuple_GET_ITEM(ctx, C_COMPACT_LEN))) {
        PyObject *r = PyObject_CallMethodNoArgs(pending, s_compact);
        if (r == NULL) return -1;
        Py_DECREF(r);
    }
    return 0;
}

/* ODOMETRY: 1 handled, 0 for Python (nothing changed), -1 error */
static int odometry(PyObject *ctx, PyObject *msg, PyObject *read_s_o, double read_s,
                    PyObject *read_perf_o) {
    PyObject *tracker = PyTuple_GET_ITEM(ctx, C_TRACKER);
    PyObject *gate = PyTuple_GET_ITEM(ctx, C_GATE);
    int result = 0;
    PyObject *pre = NULL, *accepted = NULL, *plaus = NULL, *qtol = NULL, *last = NULL,
             *grc = NULL, *rc = NULL, *tu = NULL, *maxoff = NULL, *rcand = NULL,
             *ntb = NULL, *values = NULL, *est = NULL, *offset_o = NULL, *x = NULL;
    long long src;
    /* the sender (`_static`'s first check: the precheck's result says the same) */
    if (!int_attr(msg, s_src_system, &src)
            || src != PyLong_AsLongLong(PyTuple_GET_ITEM(ctx, C_VEHICLE))) goto done;
    /* `_check`: the precheck of this very message, the gate unchanged since */
    if ((pre = attr(gate, s_pre)) == NULL || !PyTuple_CheckExact(pre)
            || PyTuple_GET_SIZE(pre) != 6 || PyTuple_GET_ITEM(pre, 0) != msg) goto done;
    if ((accepted = attr(gate, s_accepted_count)) == NULL || !PyLong_CheckExact(accepted))
        goto done;
    int eq = PyObject_RichCompareBool(PyTuple_GET_ITEM(pre, 1), accepted, Py_EQ);
    if (eq < 0) { PyErr_Clear(); goto done; }
    if (!eq) goto done;
    if ((plaus = attr(gate, s_plausibility)) == NULL || PyTuple_GET_ITEM(pre, 4) != plaus)
        goto done;
    if ((qtol = attr(gate, s_quaternion_tolerance)) == NULL) goto done;
    eq = PyObject_RichCompareBool(PyTuple_GET_ITEM(pre, 5), qtol, Py_EQ);
    if (eq < 0) { PyErr_Clear(); goto done; }
    if (!eq) goto done;
    PyObject *decoded = PyTuple_GET_ITEM(pre, 2);
    if (Py_TYPE(decoded) != (PyTypeObject *)PyTuple_GET_ITEM(ctx, C_ESTIMATE_T)) goto done;
    if (PyTuple_GET_ITEM(pre, 3) != Py_None) goto done;   /* step: passed (not unchecked) */
    if ((ntb = attr(decoded, s_new_time_base)) == NULL || ntb != Py_False) goto done;
    /* a first estimate, a reset: Python */
    if ((last = attr(gate, s_last_time_usec)) == NULL || !PyLong_CheckExact(last)) goto done;
    if ((grc = attr(gate, s_reset_counter)) == NULL
            || (rc = attr(msg, s_msg_reset_counter)) == NULL) goto done;
    int ne = PyObject_RichCompareBool(rc, grc, Py_NE);
    if (ne < 0) { PyErr_Clear(); goto done; }
    if (ne) goto done;
    /* `_time_rejection`: strictly later, not ahead beyond the tolerance */
    if ((tu = attr(msg, s_time_usec)) == NULL || !PyLong_CheckExact(tu)) goto done;
    int le = PyObject_RichCompareBool(tu, last, Py_LE);
    if (le < 0) { PyErr_Clear(); goto done; }
    if (le) goto done;
    long long tu_i;
    {
        int overflow;
        tu_i = PyLong_AsLongLongAndOverflow(tu, &overflow);
        if (overflow || tu_i < 0 || tu_i > (1LL << 53)) { PyErr_Clear(); goto done; }
    }
    double t_s = (double)tu_i * 1e-6;
    if ((maxoff = attr(gate, s_max_offset_s)) == NULL) goto done;
    double maxoff_d = 0.0;
    if (maxoff != Py_None) {
        double tol;
        if (!PyFloat_CheckExact(maxoff)) goto done;
        maxoff_d = PyFloat_AS_DOUBLE(maxoff);
        if (!num_attr(plaus, s_time_jump_tolerance_s, &tol)) goto done;
        double ahead_s = t_s - read_s - maxoff_d;
        if (ahead_s > tol) goto done;
    }
    /* `_accept` would count an interleaved reset (and the tracker warn): Python */
    if ((rcand = attr(gate, s_reset_candidate)) == NULL || rcand != Py_None) goto done;
    if ((values = attr(decoded, s_values)) == NULL) goto done;
    if ((est = attr(tracker, s_estimate)) == NULL) goto done;
    long long accepted_i, used_i, repeats_i;
    if (!int_attr(gate, s_accepted_count, &accepted_i)
            || !int_attr(gate, s_prechecks_used, &used_i)
            || !int_attr(tracker, s_repeats, &repeats_i)) goto done;
    /* the tracker's repeat check first (it cannot fail half way through the writes) */
    int repeated = 0;
    if (est != Py_None) {
        PyObject *ev = attr(est, s_values);
        if (ev == NULL) goto done;
        PyObject *cmp = PyObject_RichCompare(values, ev, Py_EQ);
        Py_DECREF(ev);
        if (cmp == NULL) { PyErr_Clear(); goto done; }
        repeated = PyObject_IsTrue(cmp);
        Py_DECREF(cmp);
        if (repeated < 0) { PyErr_Clear(); goto done; }
    }
    /* every check passed: the writes of `_check`, `_accept`, `process`, `on_odometry` */
    result = -1;
    double offset_s = t_s - read_s;
    if (maxoff == Py_None || offset_s > maxoff_d) {
        if ((offset_o = PyFloat_FromDouble(offset_s)) == NULL) goto done;
    } else {
        offset_o = maxoff; Py_INCREF(offset_o);         /* max(a, b) is a unless b > a */
    }
    if (PyObject_SetAttr(gate, s_pre, Py_None) < 0
            || set_int(gate, s_prechecks_used, used_i + 1) < 0
            || PyObject_SetAttr(gate, s_reset_counter, rc) < 0
            || PyObject_SetAttr(gate, s_last_time_usec, tu) < 0
            || PyObject_SetAttr(gate, s_last_x, values) < 0
            || PyObject_SetAttr(gate, s_max_offset_s, offset_o) < 0
            || PyObject_SetAttr(gate, s_candidate, Py_None) < 0
            || PyObject_SetAttr(gate, s_reset_candidate, Py_None) < 0
            || set_int(gate, s_accepted_count, accepted_i + 1) < 0
            || set_int(tracker, s_repeats, repeated ? repeats_i + 1 : 0) < 0
            || PyObject_SetAttr(tracker, s_estimate, decoded) < 0
            || PyObject_SetAttr(tracker, s_read_s, read_s_o) < 0
            || PyObject_SetAttr(tracker, s_read_perf_s, read_perf_o) < 0
            || PyObject_SetAttr(tracker, s_new, Py_True) < 0
            || PyObject_SetAttr(tracker, s_vehicle_ok, Py_True) < 0)
        goto done;
    {
        PyObject *comp = PyObject_GetAttr(msg, s_src_component);
        if (comp == NULL) goto done;
        int r = PyObject_SetAttr(tracker, s_component, comp);
        Py_DECREF(comp);
        if (r < 0) goto done;
    }
    /* `_handle`: a new fix for the degraded mode unless it repeats the one before */
    if (PyTuple_GET_ITEM(ctx, C_PENDING) != Py_None && !repeated) {
        if ((x = PyObject_GetAttr(decoded, s_x)) == NULL) goto done;
        if (pend(ctx, PyTuple_GET_ITEM(ctx, C_FIX), x, read_s_o) < 0) goto done;
    }
    result = 1;
done:
    Py_XDECREF(pre); Py_XDECREF(accepted); Py_XDECREF(plaus); Py_XDECREF(qtol);
    Py_XDECREF(last); Py_XDECREF(grc); Py_XDECREF(rc); Py_XDECREF(tu); Py_XDECREF(maxoff);
    Py_XDECREF(rcand); Py_XDECREF(ntb); Py_XDECREF(values); Py_XDECREF(est);
    Py_XDECREF(offset_o); Py_XDECREF(x);
    return result;
}

/* `AttitudeContinuity.accepts`: 1 accepted (its `_last` moved on), 0 refused or not
   decidable here (nothing changed), -1 error */
static int attitude_accepts(PyObject *stream, PyObject *msg, PyObject *read_s_o,
                            double read_s) {
    PyObject *q[4];
    double v[4];
    PyObject *names[4] = {s_q1, s_q2, s_q3, s_q4};
    int n = 0, result = 0;
    PyObject *tb = NULL, *last = NULL, *qt = NULL, *newlast = NULL;
    for (; n < 4; n++) {
        if ((q[n] = attr(msg, names[n])) == NULL) goto done;
        if (!PyFloat_CheckExact(q[n])) { n++; goto done; }
        v[n] = PyFloat_AS_DOUBLE(q[n]);
    }
    double norm2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3];
    if (!(isfinite(norm2) && norm2 > 0.25)) { result = 1; goto done; }  /* passes, no state */
    long long tb_i;
    if ((tb = attr(msg, s_time_boot_ms)) == NULL || !PyLong_CheckExact(tb)) goto done;
    {
        int overflow;
        tb_i = PyLong_AsLongLongAndOverflow(tb, &overflow);
        if (overflow || tb_i < 0 || tb_i > (1LL << 40)) { PyErr_Clear(); goto done; }
    }
    if ((last = attr(stream, s_last)) == NULL) goto done;
    if (last != Py_None) {
        double last_read, fresh;
        if (!PyTuple_CheckExact(last) || PyTuple_GET_SIZE(last) != 3
                || !num(PyTuple_GET_ITEM(last, 2), &last_read)
                || !num_attr(stream, s_fresh_s, &fresh)) goto done;
        if (read_s - last_read <= fresh) {
            long long last_tb;
            PyObject *lt = PyTuple_GET_ITEM(last, 0), *p = PyTuple_GET_ITEM(last, 1);
            if (!PyLong_CheckExact(lt)) goto done;
            {
                int overflow;
                last_tb = PyLong_AsLongLongAndOverflow(lt, &overflow);
                if (overflow || last_tb < 0 || last_tb > (1LL << 40)) { PyErr_Clear(); goto done; }
            }
            double dt_s = (double)(tb_i - last_tb) * 1e-3;
            if (dt_s <= 0.0) goto done;                       /* refused: Python counts it */
            double pv[4], rate, noise;
            if (!PyTuple_CheckExact(p) || PyTuple_GET_SIZE(p) != 4) goto done;
            for (int i = 0; i < 4; i++)
                if (!num(PyTuple_GET_ITEM(p, i), &pv[i])) goto done;
            if (!num_attr(stream, s_rate_max_rad_s, &rate)
                    || !num_attr(stream, s_noise_rad, &noise)) goto done;
            double cos_half = fabs(v[0] * pv[0] + v[1] * pv[1] + v[2] * pv[2] + v[3] * pv[3])
                / sqrt(norm2 * (pv[0] * pv[0] + pv[1] * pv[1] + pv[2] * pv[2] + pv[3] * pv[3]));
            double c = (cos_half < 1.0) ? cos_half : 1.0;     /* min(1.0, cos_half) */
            double turned = 2.0 * acos(c);
            if (turned > rate * (dt_s + 1e-3) + noise) goto done;   /* refused */
        }
    }
    result = -1;
    if ((qt = PyTuple_Pack(4, q[0], q[1], q[2], q[3])) == NULL) goto done;
    if ((newlast = PyTuple_Pack(3, tb, qt, read_s_o)) == NULL) goto done;
    if (PyObject_SetAttr(stream, s_last, newlast) < 0) goto done;
    result = 1;
done:
    for (int i = 0; i < n; i++) Py_XDECREF(q[i]);
    Py_XDECREF(tb); Py_XDECREF(last); Py_XDECREF(qt); Py_XDECREF(newlast);
    return result;
}

/* `ClimbContinuity.accepts`, likewise */
static int climb_accepts(PyObject *stream, PyObject *msg, PyObject *read_s_o, double read_s) {
    int result = 0;
    PyObject *alt = NULL, *climb = NULL, *last = NULL, *lim = NULL, *newlast = NULL;
    if ((alt = attr(msg, s_alt)) == NULL || !PyFloat_CheckExact(alt)) goto done;
    if ((climb = attr(msg, s_climb)) == NULL || !PyFloat_CheckExact(climb)) goto done;
    double a = PyFloat_AS_DOUBLE(alt), c = PyFloat_AS_DOUBLE(climb);
    if (!(isfinite(a) && isfinite(c))) { result = 1; goto done; }   /* passes, no state */
    if ((last = attr(stream, s_last)) == NULL) goto done;
    if (last != Py_None) {
        double la, lc, lr, fresh;
        if (!PyTuple_CheckExact(last) || PyTuple_GET_SIZE(last) != 3
                || !num(PyTuple_GET_ITEM(last, 0), &la) || !num(PyTuple_GET_ITEM(last, 1), &lc)
                || !num(PyTuple_GET_ITEM(last, 2), &lr)
                || !num_attr(stream, s_fresh_s, &fresh)) goto done;
        if (read_s - lr <= fresh) {
            double jitter, acc, vn, sp, pn;
            if (!num_attr(stream, s_jitter_s, &jitter) || (lim = attr(stream, s_limits)) == NULL
                    || !num_attr(lim, s_acceleration_max_m_s2, &acc)
                    || !num_attr(lim, s_velocity_noise_m_s, &vn)
                    || !num_attr(lim, s_speed_max_m_s, &sp)
                    || !num_attr(lim, s_position_noise_m, &pn)) goto done;
            double dt_s = read_s - lr + jitter;
            if (fabs(c - lc) > acc * dt_s + vn || fabs(a - la) > sp * dt_s + pn) goto done;
        }
    }
    result = -1;
    if ((newlast = PyTuple_Pack(3, alt, climb, read_s_o)) == NULL) goto done;
    if (PyObject_SetAttr(stream, s_last, newlast) < 0) goto done;
    result = 1;
done:
    Py_XDECREF(alt); Py_XDECREF(climb); Py_XDECREF(last); Py_XDECREF(lim);
    Py_XDECREF(newlast);
    return result;
}

/* telemetry (ATTITUDE_QUATERNION, VFR_HUD): 1 handled, 0 Python, -1 error */
static int telemetry(PyObject *ctx, PyObject *msg, PyObject *stream, int attitude,
                     PyObject *read_s_o, double read_s) {
    long long src;
    if (!int_attr(msg, s_src_system, &src)) return 0;
    if (src != PyLong_AsLongLong(PyTuple_GET_ITEM(ctx, C_VEHICLE))) return 1;  /* skipped */
    if (PyTuple_GET_ITEM(ctx, C_PENDING) == Py_None) return 1;       /* nothing to feed */
    if (stream != Py_None) {
        int r = attitude ? attitude_accepts(stream, msg, read_s_o, read_s)
                         : climb_accepts(stream, msg, read_s_o, read_s);
        if (r <= 0) return r;
    }
    return pend(ctx, PyTuple_GET_ITEM(ctx, C_MESSAGE), msg, read_s_o) < 0 ? -1 : 1;
}

/* handle(ctx, msgs, start, read_s, read_perf_s) -> 2 * stop + got_odometry: msgs[start:stop]
   handled (stop: the first one left to Python, or len(msgs)); got_odometry: a vehicle
   ODOMETRY among them */
static PyObject *handle(PyObject *mod, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 5 || !PyTuple_CheckExact(args[0]) || PyTuple_GET_SIZE(args[0]) != C_LEN
            || !PyList_CheckExact(args[1]) || !PyLong_CheckExact(args[2])
            || !PyFloat_CheckExact(args[3])) {
        PyErr_SetString(PyExc_TypeError, "handle(ctx, msgs, start, read_s, read_perf_s)");
        return NULL;
    }
    PyObject *ctx = args[0], *msgs = args[1], *read_s_o = args[3], *read_perf_o = args[4];
    double read_s = PyFloat_AS_DOUBLE(read_s_o);
    Py_ssize_t i = PyLong_AsSsize_t(args[2]);
    if (i < 0) { PyErr_Clear(); i = 0; }
    int got = 0;
    PyTypeObject *odom_t = (PyTypeObject *)PyTuple_GET_ITEM(ctx, C_ODOM_T);
    PyTypeObject *att_t = (PyTypeObject *)PyTuple_GET_ITEM(ctx, C_ATT_T);
    PyTypeObject *vfr_t = (PyTypeObject *)PyTuple_GET_ITEM(ctx, C_VFR_T);
    for (; i < PyList_GET_SIZE(msgs); i++) {
        PyObject *msg = PyList_GET_ITEM(msgs, i);
        PyTypeObject *t = Py_TYPE(msg);
        int r;
        Py_INCREF(msg);
        if (t == odom_t) {
            r = odometry(ctx, msg, read_s_o, read_s, read_perf_o);
            if (r > 0) got = 1;
        } else if (t == att_t) {
            r = telemetry(ctx, msg, PyTuple_GET_ITEM(ctx, C_ATT), 1, read_s_o, read_s);
        } else if (t == vfr_t) {
            r = telemetry(ctx, msg, PyTuple_GET_ITEM(ctx, C_VFR), 0, read_s_o, read_s);
        } else {
            r = 0;
        }
        Py_DECREF(msg);
        if (r < 0) return NULL;
        if (r == 0) break;
    }
    return PyLong_FromSsize_t(2 * i + got);
}

static PyMethodDef methods[] = {
    {"handle", (PyCFunction)(void (*)(void))handle, METH_FASTCALL, "the usual messages"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_flightctl_handle", NULL, -1,
                                    methods};

#define INTERN(v, s) if ((v = PyUnicode_InternFromString(s)) == NULL) return NULL

PyMODINIT_FUNC PyInit__flightctl_handle(void) {
    INTERN(s_pre, "_pre"); INTERN(s_accepted_count, "accepted_count");
    INTERN(s_plausibility, "plausibility"); INTERN(s_quaternion_tolerance, "quaternion_tolerance");
    INTERN(s_last_time_usec, "_last_time_usec"); INTERN(s_reset_counter, "_reset_counter");
    INTERN(s_time_usec, "time_usec"); INTERN(s_max_offset_s, "_max_offset_s");
    INTERN(s_time_jump_tolerance_s, "time_jump_tolerance_s");
    INTERN(s_reset_candidate, "_reset_candidate"); INTERN(s_candidate, "_candidate");
    INTERN(s_new_time_base, "new_time_base"); INTERN(s_prechecks_used, "prechecks_used");
    INTERN(s_last_x, "_last_x"); INTERN(s_values, "values"); INTERN(s_estimate, "estimate");
    INTERN(s_repeats, "_repeats"); INTERN(s_read_s, "read_s"); INTERN(s_read_perf_s, "read_perf_s");
    INTERN(s_new, "new"); INTERN(s_vehicle_ok, "_vehicle_ok"); INTERN(s_component, "_component");
    INTERN(s_src_system, "_src_system"); INTERN(s_src_component, "_src_component");
    INTERN(s_x, "x"); INTERN(s_log, "_log"); INTERN(s_compact, "_compact");
    INTERN(s_last, "_last"); INTERN(s_fresh_s, "fresh_s");
    INTERN(s_q1, "q1"); INTERN(s_q2, "q2"); INTERN(s_q3, "q3"); INTERN(s_q4, "q4");
    INTERN(s_time_boot_ms, "time_boot_ms"); INTERN(s_rate_max_rad_s, "rate_max_rad_s");
    INTERN(s_noise_rad, "noise_rad"); INTERN(s_alt, "alt"); INTERN(s_climb, "climb");
    INTERN(s_limits, "limits"); INTERN(s_jitter_s, "jitter_s");
    INTERN(s_acceleration_max_m_s2, "acceleration_max_m_s2");
    INTERN(s_velocity_noise_m_s, "velocity_noise_m_s"); INTERN(s_speed_max_m_s, "speed_max_m_s");
    INTERN(s_position_noise_m, "position_noise_m");
    INTERN(s_msg_reset_counter, "reset_counter");
    return PyModule_Create(&module);
}
"""

_MODULE = "_flightctl_handle"
_lock = threading.Lock()
_library: list = []          # [the module or None], filled at first use


def library():
    """The compiled module (compiled at the first call, then cached), or None."""
    with _lock:
        if not _library:
            _library.append(build_extension(_MODULE, _SOURCE, "the message handling"))
        return _library[0]


def compiled_handler(tracker, pending, attitude_stream, climb_stream, vehicle_system_id: int):
    """`(handle, ctx)` for these parts (`handle(ctx, msgs, start, read_s, read_perf_s)`, see
    the module docstring), or None: no compiled module, or parts of other classes than the
    ones whose attributes the C code reads and writes (a test's fakes), or any of their
    methods that the C code stands for replaced on the instance."""
    from flightctl.service.degraded import _FIX, _MESSAGE, PendingInputs
    from flightctl.service.estimate import EstimateTracker
    from hw_interface.autopilot import (
        AttitudeContinuity,
        AttitudeQuaternionMessage,
        ClimbContinuity,
        VfrHudMessage,
    )
    from hw_interface.odometry import OdometryFilter, OdometryMessage, StateEstimate

    module = library()
    if module is None:
        return None
    gate = tracker.gate
    if (type(tracker) is not EstimateTracker or type(gate) is not OdometryFilter
            or type(gate.plausibility).__name__ != "Plausibility"
            or (pending is not None and type(pending) is not PendingInputs)
            or (attitude_stream is not None and type(attitude_stream) is not AttitudeContinuity)
            or (climb_stream is not None and type(climb_stream) is not ClimbContinuity)):
        return None
    for obj, names in ((tracker, ("on_odometry",)), (gate, ("process", "_check", "_accept")),
                       (pending, ("fix", "message", "_compact")),
                       (attitude_stream, ("accepts",)), (climb_stream, ("accepts",))):
        if obj is not None and any(n in getattr(obj, "__dict__", {}) for n in names):
            return None
    ctx = (tracker, gate, pending, attitude_stream, climb_stream, int(vehicle_system_id),
           _FIX, _MESSAGE, 4 * (pending.COMPACT_AT if pending is not None else 0), OdometryMessage,
           AttitudeQuaternionMessage, VfrHudMessage, StateEstimate)
    return module.handle, ctx


__all__ = ["compiled_handler", "library"]
