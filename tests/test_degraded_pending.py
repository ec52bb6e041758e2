"""`PendingInputs` leaves the degraded mode as applying each input when it came does.

The reference is the degraded mode fed directly, input by input (what the service did
before the inputs were kept until read); the two are compared field by field at random
reads on random sequences of fixes, ATTITUDE_QUATERNION / VFR_HUD (valid and not,
pymavlink-encoded messages), commands and gaps, with the service's fresh times.
"""

import copy
import math

import numpy as np
import pytest

from flightctl import load_scenario
from flightctl.model import hover_state
from flightctl.service.clearance import Clearance
from flightctl.service.degraded import DegradedMode, PendingInputs
from hw_interface._mavlink import mavlink
from hw_interface.autopilot import encode_attitude_quaternion, encode_vfr_hud

SCENARIO = load_scenario("track-A")
PERIOD_S = 0.02


def make_mode() -> DegradedMode:
    return DegradedMode(SCENARIO.vehicle, PERIOD_S, 0.05, 0.3, 1.0,
                        clearance=Clearance.of_scenario(SCENARIO, 0.2))


def snapshot(mode: DegradedMode) -> dict:
    """Everything a later read can see (the `rejected` count is not compared: inputs the
    pending log drops are counted as superseded instead)."""
    s, dr, g = mode.state, mode.state.velocity, mode.guide

    def arr(v):
        return None if v is None else np.asarray(v, dtype=float).tolist()

    def stamped(v):
        if v is None:
            return None
        value = v.value
        if isinstance(value, tuple):
            value = [arr(c) if isinstance(c, np.ndarray) else c for c in value]
        else:
            value = arr(value)
        return (value, v.read_s)
    return {"odometry": stamped(s.odometry), "attitude": stamped(s.attitude),
            "height": stamped(s.height), "u_acting": arr(s._u_acting),
            "dr": (arr(dr.velocity_enu), arr(dr.position_enu), arr(dr.hold_enu), dr._t,
                   dr._measured_t, arr(dr._axis), dr._axis_z, dr.known),
            "guide": (g.height_m, g.climb_m_s, g._height_t, g.braking,
                      None if g.plan is None else repr(g.plan))}


def decoded(msg):
    """The message as the link hands it over (pymavlink's decode of its packet)."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return mav.decode(bytearray(msg.pack(mav)))


def random_x(rng):
    x = hover_state([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.5, 2)])
    x[3:6] = rng.normal(0, 0.5, 3)
    q = rng.normal(0, 0.1, 4)
    q[0] += 1
    x[6:10] = q / np.linalg.norm(q)
    x[10:13] = rng.normal(0, 0.3, 3)
    return x


def random_message(rng, t):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    if rng.random() < 0.6:
        x = random_x(rng)
        q, w = x[6:10], x[10:13]
        if rng.random() < 0.2:
            q = q * 1.5                                   # bad quaternion: rejected
        if rng.random() < 0.05:
            w = np.array([math.nan, 0.0, 0.0])            # non-finite: rejected
        return decoded(encode_attitude_quaternion(mav, t, q, w))
    alt = rng.uniform(0.2, 2.5) if rng.random() > 0.2 else math.inf
    return decoded(encode_vfr_hud(mav, alt, rng.normal(0, 0.3)))


@pytest.mark.parametrize("seed", range(12))
def test_pending_inputs_give_the_state_of_inputs_applied_as_they_came(seed):
    rng = np.random.default_rng(seed)
    eager, lazy_mode = make_mode(), make_mode()
    pending = PendingInputs(lazy_mode)
    t = 0.0
    reads = 0
    for _ in range(600):
        t += PERIOD_S * rng.choice([1, 1, 1, 2, 5])
        r = rng.random()
        est_ok = rng.random() > 0.1
        if r < 0.55:                                      # a nominal cycle
            for _ in range(int(rng.integers(0, 3))):
                m = random_message(rng, t)
                eager.on_message(m, t)
                pending.message(m, t)
            if rng.random() < 0.85:
                x = random_x(rng)
                eager.odometry_valid(x, t)
                pending.fix(x, t)
            u = rng.uniform(0.3, 0.9, 4)
            eager.sent(t, u, est_ok)
            pending.sent(t, u, est_ok)
        elif r < 0.75:                                    # messages only (disarmed, ...)
            m = random_message(rng, t)
            eager.on_message(m, t)
            pending.message(m, t)
        elif r < 0.85:                                    # a cycle that reads: attitude
            mode = pending.settle()
            assert mode.attitude_ok(t, est_ok) == eager.attitude_ok(t, est_ok)
            reads += 1
        elif r < 0.9:                                     # ... and regulates
            mode = pending.settle()
            if eager.attitude_ok(t, est_ok):
                a = eager.take_over(t, est_ok)
                b = mode.take_over(t, est_ok)
                assert repr(a) == repr(b)
                ua, ub = eager.command(t, -0.3, est_ok), mode.command(t, -0.3, est_ok)
                assert (ua is None) == (ub is None)
                if ua is not None:
                    assert ua.tolist() == ub.tolist()
                    eager.sent(t, ua, est_ok)
                    pending.sent(t, ub, est_ok)
            reads += 1
        else:                                             # a gap: nothing at all
            continue
        if rng.random() < 0.05:
            assert snapshot(pending.settle()) == snapshot(eager)
    assert snapshot(pending.settle()) == snapshot(eager)
    assert reads > 20


def test_nominal_flight_keeps_the_log_bounded_and_decodes_little():
    """A long nominal flight with nothing reading the state: the log stays bounded, and of
    the two messages a cycle fewer than one in five is decoded (the newest valid of each
    kind when the log is compacted)."""
    rng = np.random.default_rng(0)
    eager, lazy_mode = make_mode(), make_mode()
    pending = PendingInputs(lazy_mode)
    decodes = []
    on_message = lazy_mode.on_message

    def counted(msg, read_s):
        decodes.append(msg.get_type())
        return on_message(msg, read_s)
    lazy_mode.on_message = counted
    t = 0.0
    for _ in range(2000):
        t += PERIOD_S
        for m in (random_message(rng, t), random_message(rng, t)):
            eager.on_message(m, t)
            pending.message(m, t)
        x = random_x(rng)
        eager.odometry_valid(x, t)
        pending.fix(x, t)
        u = rng.uniform(0.3, 0.9, 4)
        eager.sent(t, u, True)
        pending.sent(t, u, True)
        assert len(pending._log) < 4 * PendingInputs.COMPACT_AT
    assert len(decodes) < 0.2 * 2 * 2000          # eager: every one
    assert snapshot(pending.settle()) == snapshot(eager)
    assert pending.superseded > 2000 * 3


def test_a_newest_invalid_attitude_leaves_the_older_valid_one():
    """A valid ATTITUDE_QUATERNION then a refused one, both before the read: the read uses
    the valid one, as when each was applied as it came."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    x = hover_state([0, 0, 1])
    good = decoded(encode_attitude_quaternion(mav, 0.0, x[6:10], x[10:13]))
    bad = decoded(encode_attitude_quaternion(mav, 0.01, 2 * x[6:10], x[10:13]))
    eager, lazy_mode = make_mode(), make_mode()
    pending = PendingInputs(lazy_mode)
    for m, t in ((good, 0.0), (bad, 0.01)):
        eager.on_message(m, t)
        pending.message(m, t)
    mode = pending.settle()
    assert mode.attitude_ok(0.03, False) and eager.attitude_ok(0.03, False)
    assert snapshot(mode) == snapshot(eager)
    assert snapshot(copy.deepcopy(mode)) == snapshot(eager)
