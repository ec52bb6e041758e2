"""ATTITUDE_QUATERNION and VFR_HUD through a real MAVLink 2 pack/parse, frames checked
against the ODOMETRY route (frames.py) and hand-computed NED values."""

import math

import numpy as np

from hw_interface._mavlink import mavlink
from hw_interface.autopilot import (
    AttitudeSample,
    HeightSample,
    decode_attitude_quaternion,
    decode_vfr_hud,
    encode_attitude_quaternion,
    encode_statustext,
    encode_vfr_hud,
    statustext_of,
)
from hw_interface.odometry import Plausibility, Rejected
from hw_interface.reject import RejectReason


def roundtrip(msg):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(mav)))


MAV = mavlink.MAVLink(None)


def test_attitude_roundtrip_and_ned_values():
    yaw = 0.7                                   # ENU yaw: from east towards north
    q = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    w = np.array([0.1, -0.2, 0.3])               # FLU
    msg = roundtrip(encode_attitude_quaternion(MAV, 12.345, q, w))
    # NED: heading measured from north towards east = pi/2 - yaw; FRD rates flip y and z
    heading = math.pi / 2 - yaw
    np.testing.assert_allclose(abs(msg.q1), math.cos(heading / 2), atol=1e-6)
    np.testing.assert_allclose([msg.rollspeed, msg.pitchspeed, msg.yawspeed], [0.1, 0.2, -0.3],
                               atol=1e-6)
    assert msg.time_boot_ms == 12345
    s = decode_attitude_quaternion(msg)
    assert isinstance(s, AttitudeSample)
    np.testing.assert_allclose(np.sign(s.q_enu_flu[0]) * s.q_enu_flu, q, atol=1e-6)
    np.testing.assert_allclose(s.omega_flu_rad_s, w, atol=1e-6)


def test_bad_attitudes_are_rejected():
    msg = roundtrip(MAV.attitude_quaternion_encode(0, 1.0, 0, 0, 0, math.nan, 0, 0))
    assert decode_attitude_quaternion(msg).reason is RejectReason.NON_FINITE
    msg = roundtrip(MAV.attitude_quaternion_encode(0, 0.5, 0, 0, 0, 0, 0, 0))
    r = decode_attitude_quaternion(msg)
    assert isinstance(r, Rejected) and r.reason is RejectReason.BAD_QUATERNION


def test_vfr_hud_height_and_climb():
    s = decode_vfr_hud(roundtrip(encode_vfr_hud(MAV, 1.25, -0.5)))
    assert isinstance(s, HeightSample) and s.height_m == 1.25 and s.climb_m_s == -0.5
    bad = roundtrip(MAV.vfr_hud_encode(0, 0, 0, 0, math.inf, 0))
    assert decode_vfr_hud(bad).reason is RejectReason.NON_FINITE


def test_statustext_is_bounded_and_decodes():
    msg = roundtrip(encode_statustext(MAV, "flightctl level: " + "x" * 80))
    assert statustext_of(msg) == ("flightctl level: " + "x" * 80)[:50]


def test_finite_but_absurd_telemetry_is_rejected_as_implausible():
    """A spoofed VFR_HUD climbing at 1e30 m/s or an ATTITUDE_QUATERNION turning at 1e6
    rad/s is finite: only the physical limits keep it out of the level-and-descend
    regulator (which would otherwise cut the thrust on it)."""
    limits = Plausibility((-60.0, -60.0, -11.0), (60.0, 60.0, 60.0), 25.0, 35.0)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for w in ([1e6, 0.0, 0.0], [0.0, 0.0, -36.0]):
        got = decode_attitude_quaternion(roundtrip(encode_attitude_quaternion(MAV, 1.0, q, w)),
                                         limits=limits)
        assert isinstance(got, Rejected) and got.reason is RejectReason.IMPLAUSIBLE, w
    ok = decode_attitude_quaternion(roundtrip(encode_attitude_quaternion(
        MAV, 1.0, q, [0.0, 0.0, 34.0])), limits=limits)
    assert isinstance(ok, AttitudeSample)
    for height, climb in ((1.0, 1e30), (1.0, -26.0), (1e30, 0.0), (-12.0, 0.0)):
        got = decode_vfr_hud(roundtrip(encode_vfr_hud(MAV, height, climb)), limits)
        assert isinstance(got, Rejected) and got.reason is RejectReason.IMPLAUSIBLE
    assert isinstance(decode_vfr_hud(roundtrip(encode_vfr_hud(MAV, -0.3, -0.5)), limits),
                      HeightSample)


def test_the_struct_decoders_give_pymavlink_s_fields_and_the_same_samples():
    """`AttitudeQuaternionMessage` and `VfrHudMessage` (the link's decoders of the two
    messages the autopilot streams) against pymavlink's decode of the same packets, also
    for payloads whose trailing zeros MAVLink 2 dropped; the samples decoded from both
    agree to the bit."""
    from hw_interface.autopilot import AttitudeQuaternionMessage, VfrHudMessage
    rng = np.random.default_rng(11)
    sender = mavlink.MAVLink(None, srcSystem=4, srcComponent=6)
    for k in range(40):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        offset = [0.0] * 4 if k % 2 else list(rng.normal(size=4))   # tail zeros: cut
        att = mavlink.MAVLink_attitude_quaternion_message(
            int(rng.integers(0, 2**32)), *q, *rng.normal(size=3), offset)
        airspeed, groundspeed, alt, climb = rng.normal(scale=5, size=4)
        vfr = mavlink.MAVLink_vfr_hud_message(
            airspeed=airspeed, groundspeed=groundspeed, alt=alt, climb=climb,
            heading=int(rng.integers(0, 360)), throttle=0 if k % 2 else int(rng.integers(1, 100)))
        for msg, light_type, names in (
                (att, AttitudeQuaternionMessage,
                 ("time_boot_ms", "q1", "q2", "q3", "q4", "rollspeed", "pitchspeed",
                  "yawspeed", "repr_offset_q")),
                (vfr, VfrHudMessage,
                 ("airspeed", "groundspeed", "alt", "climb", "heading", "throttle"))):
            packet = bytes(msg.pack(sender))
            ref = mavlink.MAVLink(None).decode(bytearray(packet))
            light = light_type.from_packet(packet)
            assert light.get_type() == ref.get_type() and light.get_msgId() == ref.get_msgId()
            assert (light.get_srcSystem(), light.get_srcComponent()) == (4, 6)
            for name in names:
                assert getattr(light, name) == getattr(ref, name), name
        packet = bytes(att.pack(sender))
        a = decode_attitude_quaternion(mavlink.MAVLink(None).decode(bytearray(packet)))
        b = decode_attitude_quaternion(AttitudeQuaternionMessage.from_packet(packet))
        np.testing.assert_array_equal(a.q_enu_flu, b.q_enu_flu)
        np.testing.assert_array_equal(a.omega_flu_rad_s, b.omega_flu_rad_s)


def test_attitude_continuity_keeps_the_genuine_stream_and_refuses_an_interleaved_one():
    from scipy.spatial.transform import Rotation

    from hw_interface.autopilot import AttitudeContinuity

    rate_max, noise = 20.0, 0.02
    gate = AttitudeContinuity(rate_max, noise, fresh_s=0.1)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def message(t_ms, rotation):
        x, y, z, w = rotation.as_quat()                   # scipy: scalar last
        return mav.attitude_quaternion_encode(t_ms, w, x, y, z, 0.0, 0.0, 0.0)

    # the genuine stream turns at 15 rad/s about a tilted axis, every 5 ms; the spoofer
    # sends a fixed 40 deg roll after each genuine message, on its own clock or on the
    # genuine one's plus 1 ms
    axis = np.array([0.6, 0.8, 0.0])
    spoofed = Rotation.from_euler("x", 40, degrees=True)
    for i in range(200):
        t_ms, read_s = 1000 + 5 * i, 5.0 + 0.005 * i
        assert gate.accepts(message(t_ms, Rotation.from_rotvec(axis * 15.0 * t_ms * 1e-3)),
                            read_s), i
        assert not gate.accepts(message(t_ms + 1 if i % 2 else i, spoofed), read_s + 1e-4)
    # the bound, against scipy's angle: just inside and just beyond it over 5 ms
    last = Rotation.from_rotvec(axis * 15.0 * 1.995)
    bound = rate_max * (0.005 + 1e-3) + noise
    for turn, ok in ((0.99 * bound, True), (1.01 * bound, False)):
        probe = Rotation.from_rotvec([0, 0, turn]) * last
        assert math.isclose((probe * last.inv()).magnitude(), turn, rel_tol=1e-6)
        assert gate.accepts(message(2000, probe), 6.0) is ok
        gate = AttitudeContinuity(rate_max, noise, fresh_s=0.1)
        assert gate.accepts(message(1995, last), 6.0)
    # NaN or |q| far from 1 pass (the decoder refuses them) without becoming the reference
    assert gate.accepts(mav.attitude_quaternion_encode(2000, math.nan, 0, 0, 0, 0, 0, 0), 6.0)
    assert not gate.accepts(message(2005, spoofed), 6.005)
    # after a gap longer than fresh_s (an autopilot reboot: time_boot_ms from 0) anew
    assert gate.accepts(message(3, spoofed), 6.2)


def test_climb_continuity_keeps_the_genuine_stream_and_refuses_an_interleaved_one():
    from hw_interface.autopilot import ClimbContinuity

    limits = Plausibility(acceleration_max_m_s2=20.0, speed_max_m_s=10.0,
                          velocity_noise_m_s=0.2, position_noise_m=0.1)
    gate = ClimbContinuity(limits, fresh_s=0.1, jitter_s=0.02)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    # the genuine descent at 0.5 m/s from 1.5 m read every 20 ms (VFR_HUD has no stamp);
    # the spoofer's "climbing at 3 m/s" after each one, in the same poll
    for i in range(50):
        read_s = 1.0 + 0.02 * i
        genuine = mav.vfr_hud_encode(0, 0, 0, 50, 1.5 - 0.5 * 0.02 * i, -0.5)
        assert gate.accepts(genuine, read_s), i
        assert not gate.accepts(mav.vfr_hud_encode(0, 0, 0, 50, 1.5, 3.0), read_s)
    # the bound: a climb change of a_max x (dt + jitter) + noise is in, beyond it out
    last_read_s = 1.0 + 0.02 * 49
    bound = 20.0 * (0.02 + 0.02) + 0.2
    for change, ok in ((0.99 * bound, True), (1.01 * bound, False)):
        probe = ClimbContinuity(limits, fresh_s=0.1, jitter_s=0.02)
        assert probe.accepts(mav.vfr_hud_encode(0, 0, 0, 50, 1.0, -0.5), last_read_s)
        assert probe.accepts(mav.vfr_hud_encode(0, 0, 0, 50, 1.0, -0.5 + change),
                             last_read_s + 0.02) is ok
    # non-finite passes (the decoder refuses it); after a gap, anew
    assert gate.accepts(mav.vfr_hud_encode(0, 0, 0, 50, math.nan, 0.0), last_read_s + 0.02)
    assert gate.accepts(mav.vfr_hud_encode(0, 0, 0, 50, 1.5, 3.0), last_read_s + 0.2)
