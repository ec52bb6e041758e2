"""The compiled message handling (`flightctl.service.handle_c`) against the Python handler.

Two hosts of `Service._handle` with their own estimate gate, tracker, telemetry continuity
checks and degraded-mode inputs, one with the compiled path and one without (the Python
handler, `Service._handle_one`, which the compiled path stands for), get the same
messages cycle by cycle: random ODOMETRY streams with faults (time backwards, far future,
jumps, resets, other systems and components, bad quaternions, NaN, wrong frames, absurd
speeds), ATTITUDE_QUATERNION and VFR_HUD (valid, NaN, inf, float32 extremes, zero and
huge quaternions, time backwards, attitude and climb jumps, other systems), heartbeats;
each message decoded as the link decodes it (its struct decoders, from MAVLink 2 packets
whose trailing zero bytes are dropped, some cut shorter still) or by pymavlink, with the
newest ODOMETRY prechecked as the loop's slack does (sometimes one that is not delivered,
sometimes none). After every cycle the two hosts' states must be equal: what `_handle`
returned, every field of the gate and the tracker, every reject count, the continuity
checks' references and refusal counts, the degraded mode's pending inputs.
"""

import math
import random
import struct

import pytest

from flightctl import load_scenario
from flightctl.service import handle_c
from flightctl.service.clearance import Clearance
from flightctl.service.degraded import DegradedMode, PendingInputs
from flightctl.service.estimate import EstimateTracker
from flightctl.service.loop import Service
from hw_interface._mavlink import mavlink
from hw_interface.autopilot import (
    AttitudeContinuity,
    AttitudeQuaternionMessage,
    ClimbContinuity,
    VfrHudMessage,
)
from hw_interface.odometry import OdometryFilter, OdometryMessage, Plausibility

pytestmark = pytest.mark.skipif(handle_c.library() is None,
                                reason="no C compiler: the compiled handling is not built")

SCENARIO = load_scenario("track-A")
PERIOD_S = 0.02
LIMITS = Plausibility((-60.0, -60.0, -11.0), (60.0, 60.0, 60.0), 25.0, 35.0, 0.5,
                      acceleration_max_m_s2=30.0, angular_acceleration_max_rad_s2=200.0,
                      gyroscopic_factor=0.1, position_noise_m=0.05, velocity_noise_m_s=0.2,
                      attitude_noise_rad=0.05, angular_rate_noise_rad_s=0.2)
COV = [math.nan] + [0.0] * 20
F32_MAX = struct.unpack("<f", struct.pack("<I", 0x7F7FFFFF))[0]
HOSTILE = [math.nan, math.inf, -math.inf, F32_MAX, -F32_MAX, 1e30, 0.0, -0.0, 1e-45]


class _Link:
    vehicle_system_id = 1
    vehicle_component_id = 1


class _Cfg:
    link = _Link()


class Host:
    """What `Service._handle` reads and writes, nothing else."""

    _handle = Service._handle
    _handle_one = Service._handle_one

    def __init__(self, compiled: bool):
        self.cfg = _Cfg()
        self.tracker = EstimateTracker(OdometryFilter(1, plausibility=LIMITS), 0.05,
                                       lambda: 0.0)
        mode = DegradedMode(SCENARIO.vehicle, PERIOD_S, 0.05, 0.3, 1.0,
                            clearance=Clearance.of_scenario(SCENARIO, 0.2))
        self._for_degraded = PendingInputs(mode)
        limits, state = mode.limits, mode.state
        self._telemetry_streams = {
            "ATTITUDE_QUATERNION": AttitudeContinuity(
                limits.angular_rate_max_rad_s, limits.attitude_noise_rad, state.fresh_s),
            "VFR_HUD": ClimbContinuity(limits, state.height_fresh_s, PERIOD_S)}
        self.telemetry_discontinuous = dict.fromkeys(self._telemetry_streams, 0)
        self._vehicle_disarmed = self._vehicle_failsafe = False
        self._fast_handle = None
        if compiled:
            self._fast_handle = handle_c.compiled_handler(
                self.tracker, self._for_degraded,
                self._telemetry_streams["ATTITUDE_QUATERNION"],
                self._telemetry_streams["VFR_HUD"], 1)
            assert self._fast_handle is not None
        self.python_calls = 0
        self._handle_one_py = Service._handle_one.__get__(self)

    def _handle_one(self, *args):          # noqa: F811  (counted)
        self.python_calls += 1
        return self._handle_one_py(*args)

    def state(self):
        t, g = self.tracker, self.tracker.gate
        est = t.estimate
        return {
            "gate": (g.accepted_count, g.new_time_bases, g.prechecks_used,
                     g.interleaved_resets, g.reject_counts, g._last_time_usec,
                     g._max_offset_s, g._reset_counter, g._last_x, g._candidate,
                     g._reset_candidate, g._pre is None),
            "tracker": (None if est is None else (est.time_s, est.values, est.x.tolist(),
                                                  est.reset_counter, est.new_time_base),
                        t.read_s, t.read_perf_s, t.new, t.reinitialise, t._vehicle_ok,
                        t._component, t.last_reject, t._repeats, t._conflict_read_s),
            "streams": {k: _plain(s._last) for k, s in self._telemetry_streams.items()},
            "refused": dict(self.telemetry_discontinuous),
            "pending": [(kind, _plain(value), read_s, ok)
                        for kind, value, read_s, ok in self._for_degraded._log],
            "superseded": self._for_degraded.superseded,
            "vehicle": (self._vehicle_disarmed, self._vehicle_failsafe),
        }


def _plain(v):
    """Comparable: messages by their fields, arrays as lists, NaN as a string."""
    if v is None or isinstance(v, bool | int | str):
        return v
    if isinstance(v, float):
        return "nan" if math.isnan(v) else v
    if isinstance(v, tuple | list):
        return [_plain(c) for c in v]
    if hasattr(v, "tolist"):
        return _plain(v.tolist())
    if hasattr(v, "get_type"):
        fields = getattr(v, "__slots__", None) or v.fieldnames
        return (v.get_type(), v.get_srcSystem(), [_plain(getattr(v, f)) for f in fields])
    raise TypeError(type(v))


def _packet(msg, system=1, component=1, cut=0) -> bytes:
    """MAVLink 2 bytes of `msg` (trailing zeros of the payload dropped by the encoder);
    `cut` more payload bytes dropped, the length and CRC made to match (what a sender
    that drops more than zeros would send: the decoders fill zeros)."""
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    packet = bytearray(msg.pack(mav))
    if cut:
        n = max(1, packet[1] - cut)
        body = packet[:10 + n]
        body[1] = n
        from hw_interface._mavlink import frame_crc
        crc = frame_crc(bytes(body), len(body), msg.crc_extra)
        packet = body + struct.pack("<H", crc)
    return bytes(packet)


def _decoded(msg, rng, decoder, system=1, component=1, pymavlink=0.2):
    """The message as the link hands it over: by its struct decoder (usually) or by
    pymavlink, from its packet (sometimes cut short)."""
    cut = rng.choice([0, 0, 0, 0, 1, 3, 8]) if pymavlink else 0   # (a clean stream: none)
    packet = _packet(msg, system, component, cut)
    if rng.random() < pymavlink:
        return mavlink.MAVLink(None).decode(bytearray(packet))
    return decoder(packet)


def _odometry(rng, t_us, pos, vel, reset, system=1, component=1, q=None, frame=None,
              pymavlink=0.2):
    yaw = rng.uniform(-0.05, 0.05)
    q = q or [math.cos(yaw), 0.0, 0.0, math.sin(yaw)]
    rates = [rng.gauss(0, 0.1) for _ in range(3)]
    msg = mavlink.MAVLink_odometry_message(
        t_us, frame or mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, *pos, q,
        *vel, *rates, COV, COV, reset, mavlink.MAV_ESTIMATOR_TYPE_UNKNOWN, 0)
    return _decoded(msg, rng, OdometryMessage.from_packet, system, component, pymavlink)


def _cycles(seed, n=300, clean=False):
    """Per cycle: (messages in arrival order, the message prechecked or None, read_s).
    `clean`: a nominal flight's (one valid ODOMETRY, prechecked, one ATTITUDE_QUATERNION
    and one VFR_HUD per cycle, struct-decoded)."""
    rng = random.Random(seed)
    t_us, now, reset, boot_ms = 1_000_000, 10.0, 0, 5000
    pos, vel = [0.0, 0.0, -1.0], [0.0, 0.0, 0.0]
    att_q, alt, climb = [1.0, 0.0, 0.0, 0.0], 1.0, 0.0
    out = []
    for _ in range(n):
        now += PERIOD_S + rng.uniform(-0.002, 0.01) + (0.2 if rng.random() < 0.03 else 0.0)
        msgs = []
        for _ in range(1 if clean else rng.choice([0, 1, 1, 1, 2, 4])):
            t_us += 5000
            vel = [0.98 * v + rng.gauss(0, 0.05) for v in vel]
            pos = [p + 0.005 * v + rng.gauss(0, 0.004) for p, v in zip(pos, vel, strict=True)]
            k = 0.0 if clean else rng.random()
            if k < 0.65:
                m = _odometry(rng, t_us, pos, vel, reset, pymavlink=0.0 if clean else 0.2)
            elif k < 0.69:
                m = _odometry(rng, t_us - rng.randint(0, 20000), pos, vel, reset)
            elif k < 0.72:
                m = _odometry(rng, t_us + 10**rng.randint(6, 12), pos, vel, reset)
            elif k < 0.75:
                m = _odometry(rng, t_us, [pos[0] + rng.choice([0.5, 3.0, 1e3]), *pos[1:]],
                              vel, reset)
            elif k < 0.76:
                reset = (reset + 1) % 256
                t_us = rng.randint(1000, 10**6)
                m = _odometry(rng, t_us, pos, vel, reset)
            elif k < 0.80:
                m = _odometry(rng, t_us, pos, vel, reset, system=rng.choice([2, 7]))
            elif k < 0.82:
                m = _odometry(rng, t_us, pos, vel, reset, component=rng.choice([2, 3]))
            elif k < 0.85:
                m = _odometry(rng, t_us, pos, [rng.choice(HOSTILE), 0.0, 0.0], reset)
            elif k < 0.87:
                m = _odometry(rng, t_us, pos, vel, reset, q=[rng.choice(HOSTILE), 0, 0, 0])
            elif k < 0.88:
                m = _odometry(rng, t_us, pos, vel, reset, frame=mavlink.MAV_FRAME_BODY_FRD)
            else:
                m = _odometry(rng, t_us, [rng.choice(HOSTILE), *pos[1:]], vel, reset)
            msgs.append(m)
        for _ in range(1 if clean else rng.choice([0, 1, 1, 2])):   # ATTITUDE_QUATERNION
            boot_ms += 20 if clean else rng.choice([5, 5, 5, 0, -3, 20])
            att_q = [a + rng.gauss(0, 0.01) for a in att_q]
            q = list(att_q)
            k = 1.0 if clean else rng.random()
            if k < 0.15:
                q[rng.randrange(4)] = rng.choice(HOSTILE)
            elif k < 0.2:
                q = [0.0, 0.0, 0.0, 0.0]
            elif k < 0.25:
                q = [0.7, 0.7, 0.0, 0.0]                   # a jump of the attitude
            system = 2 if not clean and rng.random() < 0.1 else 1
            msg = mavlink.MAVLink_attitude_quaternion_message(
                max(0, boot_ms), *q, 0.0, 0.0, 0.0, [0.0, 0.0, 0.0, 0.0])
            msgs.append(_decoded(msg, rng, AttitudeQuaternionMessage.from_packet, system,
                                 pymavlink=0.0 if clean else 0.2))
        for _ in range(1 if clean else rng.choice([0, 1, 1])):      # VFR_HUD
            climb += rng.gauss(0, 0.05)
            alt += climb * PERIOD_S
            a, c = alt, climb
            k = 1.0 if clean else rng.random()
            if k < 0.15:
                a = rng.choice(HOSTILE)
            elif k < 0.3:
                c = rng.choice(HOSTILE + [3.0, -3.0])
            system = 2 if not clean and rng.random() < 0.1 else 1
            msg = mavlink.MAVLink_vfr_hud_message(0.0, 0.0, 90, 50, a, c)
            msgs.append(_decoded(msg, rng, VfrHudMessage.from_packet, system,
                                 pymavlink=0.0 if clean else 0.2))
        if not clean and rng.random() < 0.1:
            hb = mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                rng.choice([0, mavlink.MAV_MODE_FLAG_SAFETY_ARMED]), 0,
                rng.choice([mavlink.MAV_STATE_ACTIVE, mavlink.MAV_STATE_CRITICAL]), 3)
            msgs.insert(rng.randrange(len(msgs) + 1),
                        mavlink.MAVLink(None).decode(bytearray(_packet(hb))))
        if not clean and rng.random() < 0.2:
            rng.shuffle(msgs)
        odometry = [m for m in msgs if m.get_type() == "ODOMETRY"]
        k = 0.0 if clean else rng.random()
        pre = (odometry[-1] if odometry and k < 0.8 else
               odometry[0] if odometry and k < 0.85 else None)
        out.append((msgs, pre, now))
    return out


def _compare(cycles):
    """Both hosts through `cycles`; the share of the messages the compiled path did."""
    compiled, python = Host(True), Host(False)
    assert compiled.state() == python.state()
    handled = total = 0
    for msgs, pre, now in cycles:
        for host in (compiled, python):
            if pre is not None:
                host.tracker.precheck([pre])
        before = compiled.python_calls
        got = [host._handle(list(msgs), now, now + 0.25) for host in (compiled, python)]
        assert got[0] == got[1]
        assert compiled.state() == python.state()
        handled += len(msgs) - (compiled.python_calls - before)
        total += len(msgs)
    return handled / total, python


@pytest.mark.parametrize("seed", range(12))
def test_the_compiled_handling_leaves_what_the_python_handler_leaves(seed):
    share, python = _compare(_cycles(seed))
    assert share > 0.3                 # the compiled path did its part, not only hand over
    assert python.tracker.gate.accepted_count > 50
    assert sum(python.tracker.gate.reject_counts.values()) > 20
    assert sum(python.telemetry_discontinuous.values()) > 5


@pytest.mark.parametrize("seed", range(3))
def test_a_nominal_flights_messages_are_all_handled_compiled_and_alike(seed):
    share, python = _compare(_cycles(seed, clean=True))
    assert python.tracker.gate.accepted_count == 300
    assert share > 0.99                # the first estimate goes to the Python gate


def test_parts_of_other_classes_get_the_python_handler():
    class Fake(EstimateTracker):
        pass

    tracker = Fake(OdometryFilter(1, plausibility=LIMITS), 0.05, lambda: 0.0)
    assert handle_c.compiled_handler(tracker, None, None, None, 1) is None
    tracker = EstimateTracker(OdometryFilter(1, plausibility=LIMITS), 0.05, lambda: 0.0)
    tracker.on_odometry = lambda *a: True
    assert handle_c.compiled_handler(tracker, None, None, None, 1) is None
