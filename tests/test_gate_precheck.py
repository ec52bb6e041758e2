"""`OdometryFilter.precheck` (the service's slack before a cycle) changes nothing: on random
streams of good and bad ODOMETRY, a gate that prechecks (the message it then processes, a
message it never processes, one that a newer accepted message made out of date) gives the
same outcome for every message, and the same state after it, as a gate that does not."""

import math
import random

import pytest

from hw_interface._mavlink import mavlink
from hw_interface.odometry import (
    OdometryFilter,
    OdometryMessage,
    Plausibility,
    Rejected,
    StateEstimate,
)

LIMITS = Plausibility((-60.0, -60.0, -11.0), (60.0, 60.0, 60.0), 25.0, 35.0, 0.5,
                      acceleration_max_m_s2=30.0, angular_acceleration_max_rad_s2=200.0,
                      gyroscopic_factor=0.1, position_noise_m=0.05, velocity_noise_m_s=0.2,
                      attitude_noise_rad=0.05, angular_rate_noise_rad_s=0.2)
COV = [math.nan] + [0.0] * 20


def _message(rng, t_us, pos, reset, system=1, component=1, vel=(0.0, 0.0, 0.0), **bad):
    yaw = rng.uniform(-0.05, 0.05)
    q = [math.cos(yaw), 0.0, 0.0, math.sin(yaw)]
    vel = [v + rng.gauss(0, 0.02) for v in vel]
    rates = [rng.gauss(0, 0.1) for _ in range(3)]
    if "q" in bad:
        q = bad["q"]
    if "vel" in bad:
        vel = bad["vel"]
    frame = bad.get("frame", mavlink.MAV_FRAME_LOCAL_NED)
    msg = mavlink.MAVLink_odometry_message(
        t_us, frame, mavlink.MAV_FRAME_BODY_FRD, *pos, q, *vel, *rates, COV, COV, reset,
        mavlink.MAV_ESTIMATOR_TYPE_UNKNOWN, 0)
    packet = msg.pack(mavlink.MAVLink(None, srcSystem=system, srcComponent=component))
    return OdometryMessage.from_packet(bytes(packet))


def _stream(seed, n=600):
    """(message, local read time) pairs: a stream at 200 Hz with noise and faults."""
    rng = random.Random(seed)
    t_us, now, reset = 1_000_000, 10.0, 0
    pos = [0.0, 0.0, -1.0]
    out = []
    vel = [0.0, 0.0, 0.0]
    for _ in range(n):
        t_us += 5000
        now += 0.005 + rng.uniform(-0.001, 0.003)
        vel = [0.98 * v + rng.gauss(0, 0.05) for v in vel]
        pos = [p + 0.005 * v + rng.gauss(0, 0.004) for p, v in zip(pos, vel, strict=True)]
        kind = rng.random()
        if kind < 0.70:
            m = _message(rng, t_us, pos, reset, vel=vel)
        elif kind < 0.74:
            m = _message(rng, t_us - rng.randint(0, 20000), pos, reset)   # repeated / back
        elif kind < 0.77:
            m = _message(rng, t_us + 10**rng.randint(6, 12), pos, reset)  # far future
        elif kind < 0.80:
            m = _message(rng, t_us, [pos[0] + rng.choice([0.5, 3.0, 1e3]), *pos[1:]], reset)
        elif kind < 0.805:
            reset = (reset + 1) % 256                 # estimator reset: its time restarts
            t_us = rng.randint(1000, 10**6)
            m = _message(rng, t_us, pos, reset)
        elif kind < 0.85:
            m = _message(rng, t_us, pos, reset, system=rng.choice([2, 7]))
        elif kind < 0.87:
            m = _message(rng, t_us, pos, reset, component=rng.choice([2, 3]))
        elif kind < 0.89:
            m = _message(rng, t_us, pos, reset, q=[0.5, 0.0, 0.0, 0.0])
        elif kind < 0.91:
            m = _message(rng, t_us, pos, reset, vel=[math.nan, 0.0, 0.0])
        elif kind < 0.93:
            m = _message(rng, t_us, pos, reset, frame=mavlink.MAV_FRAME_BODY_FRD)
        else:
            m = _message(rng, t_us, pos, reset, vel=[rng.choice([6.0, 40.0]), 0.0, 0.0])
        out.append((m, now))
    return out


def _outcome(r):
    if isinstance(r, Rejected):
        return ("rejected", r.reason, r.detail)
    assert isinstance(r, StateEstimate)
    return ("accepted", r.time_s, r.values, r.reset_counter, r.new_time_base, r.x.tolist())


def _state(g: OdometryFilter):
    return (g.accepted_count, g.new_time_bases, g.reject_counts, g._last_time_usec,
            g._max_offset_s, g._reset_counter, g._last_x, g._candidate, g._reset_candidate)


@pytest.mark.parametrize("seed", range(10))
def test_a_prechecking_gate_gives_what_a_plain_one_gives(seed):
    rng = random.Random(1000 + seed)
    plain = OdometryFilter(1, plausibility=LIMITS)
    pre = OdometryFilter(1, plausibility=LIMITS)
    stream = _stream(seed)
    used = 0
    for i, (msg, now) in enumerate(stream):
        way = rng.random()
        if way < 0.6:
            pre.precheck(msg)                      # the usual: the message it gets
            used += 1
        elif way < 0.7 and i + 1 < len(stream):
            pre.precheck(stream[i + 1][0])         # one it does not get (superseded)
        elif way < 0.8 and i + 1 < len(stream):
            pre.precheck(stream[i + 1][0])         # made before this one moves the gate
            nxt, nxt_now = stream[i + 1]
            assert _outcome(pre.process(msg, now)) == _outcome(plain.process(msg, now))
            assert _state(pre) == _state(plain)
            msg, now = nxt, nxt_now
            stream[i + 1] = (msg, math.nan)        # processed here, skipped below
        if math.isnan(now):
            continue
        assert _outcome(pre.process(msg, now)) == _outcome(plain.process(msg, now)), i
        assert _state(pre) == _state(plain), i
    assert used > 300
    assert plain.accepted_count > 200 and sum(plain.reject_counts.values()) > 100
    assert plain.new_time_bases > 0


def test_a_precheck_made_out_of_date_by_an_accepted_estimate_is_not_used():
    """The step check of a precheck is against the last accepted estimate then: B moved
    0.33 m in 10 ms from A (more than 25 m/s x 10 ms + 0.05 m) but 0.155 m in 5 ms from C
    (less than 0.175 m). Prechecked after A, processed after C: accepted, as by a gate
    that never prechecks."""
    rng = random.Random(3)
    a = _message(rng, 1_000_000, [0.0, 0.0, -1.0], 0)
    c = _message(rng, 1_005_000, [0.175, 0.0, -1.0], 0)
    b = _message(rng, 1_010_000, [0.33, 0.0, -1.0], 0)
    for msg in (a, c, b):
        msg.q = (1.0, 0.0, 0.0, 0.0)
        msg.vx = msg.vy = msg.vz = 0.0
    gate, plain = OdometryFilter(1, plausibility=LIMITS), OdometryFilter(1, plausibility=LIMITS)
    for g in (gate, plain):
        assert isinstance(g.process(a, 10.0), StateEstimate)
    gate.precheck(b)
    assert isinstance(gate._pre[3], str)                       # against A: too far
    for g in (gate, plain):
        assert isinstance(g.process(c, 10.005), StateEstimate)
    assert _outcome(gate.process(b, 10.010)) == _outcome(plain.process(b, 10.010))
    assert isinstance(plain.process(b, 10.011), Rejected)      # (now a repeat: backwards)
    assert _state(gate)[0] == 3
