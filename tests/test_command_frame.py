"""The compiled command path (`flightctl.service.command_frame`) against independent
references: pymavlink's own message classes and pack for the frame bytes, and
`RotorUnits`' numpy conversion (`speeds_from_input` is the Python-float path, so the
numpy `controls_from_speeds` and a numpy clip are the reference) for the numbers; and
against the Python path it replaces, for random and edge-case commands."""

import math
import time

import numpy as np
import pytest

from flightctl.rotors import NonFiniteCommand, RotorUnits
from flightctl.service import command_frame
from flightctl.service.output import CommandOutput
from hw_interface._mavlink import mavlink
from hw_interface.actuators import ARM_FLAG_CHANNEL, ActuatorOutput, CommandRejected

UNITS = RotorUnits(150.0, 1100.0, 1.0e5)

pytestmark = pytest.mark.skipif(command_frame.library() is None,
                                reason="no C compiler: the Python path only")


def _reference_frame(mav, kind: str, u, armed: bool, time_usec: int, order,
                     units=UNITS, target=(1, 1)) -> bytes:
    """pymavlink's frame for model inputs u: numpy conversion, pymavlink's message."""
    u = np.asarray(u, dtype=float)
    w = np.clip(np.sqrt(np.maximum(u, 0.0) * units.input_scale_rad2_s2),
                units.speed_min_rad_s, units.speed_max_rad_s)
    rotor = units.controls_from_speeds(w)
    channels = [0.0] * 4
    for i, ch in enumerate(order):
        channels[ch] = float(rotor[i])
    if kind == "hil_actuator_controls":
        controls = (channels if armed else [0.0] * 4) + [0.0] * 12
        mode = (mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                if armed else 0)
        msg = mavlink.MAVLink_hil_actuator_controls_message(time_usec, controls, mode, 0)
    else:
        controls = [0.0] * 8
        if armed:
            controls[:4] = channels
            controls[ARM_FLAG_CHANNEL] = 1.0
        msg = mavlink.MAVLink_set_actuator_control_target_message(
            time_usec, 0, target[0], target[1], controls)
    return msg.pack(mav)


def _commands(seed: int, n: int):
    rng = np.random.default_rng(seed)
    hover = 0.4
    edges = [np.zeros(4), np.full(4, -0.0), np.full(4, -1e300), np.full(4, 1e300),
             np.full(4, UNITS.input_min), np.full(4, UNITS.input_max),
             np.nextafter(np.full(4, UNITS.input_max), 0), np.full(4, 5e-324),
             np.array([hover, 0.0, UNITS.input_max * 2, -3.0])]
    yield from edges
    for _ in range(n):
        u = rng.normal(hover * 10, 12.0, 4)
        mask = rng.random(4)
        u[mask < 0.1] = 0.0
        u[mask > 0.95] = UNITS.input_max * rng.uniform(0.99, 1.01)
        yield u


@pytest.mark.parametrize("kind", ["hil_actuator_controls", "set_actuator_control_target"])
@pytest.mark.parametrize("order", [(0, 1, 2, 3), (2, 0, 3, 1)])
def test_frames_equal_pymavlink_and_python_path(kind, order):
    fast = CommandOutput(UNITS, ActuatorOutput(order=order, message=kind,
                                               target_system=7, target_component=9))
    slow = CommandOutput(UNITS, ActuatorOutput(order=order, message=kind,
                                               target_system=7, target_component=9),
                         compiled=False)
    assert fast.compiled is not None and slow.compiled is None
    mav_f, mav_s, mav_r = (mavlink.MAVLink(None, 42, 191) for _ in range(3))
    for i, u in enumerate(_commands(1, 600)):
        armed = i % 4 != 3
        t_s = 12.5 + 0.02 * i
        given = u.tolist() if i % 2 else u          # the failsafe's list, or an array
        a = fast.encode(mav_f, given, armed, t_s)
        b = slow.encode(mav_s, given, armed, t_s)
        assert isinstance(a, command_frame.FrameCommand)
        frame = a.pack(mav_f)
        assert frame == b.pack(mav_s)
        assert frame == _reference_frame(mav_r, kind, u, armed, int(t_s * 1e6), order,
                                         target=(7, 9))
        assert fast.last_speeds_rad_s == slow.last_speeds_rad_s
        for name in ("time_usec", "controls", "mode", "flags", "group_mlx", "target_system",
                     "target_component"):
            assert getattr(a, name) == getattr(b, name)
        if armed:
            ref = np.clip(np.sqrt(np.maximum(u, 0.0) * UNITS.input_scale_rad2_s2),
                          UNITS.speed_min_rad_s, UNITS.speed_max_rad_s)
            assert fast.last_speeds_rad_s == ref.tolist()
        for mav in (mav_f, mav_s, mav_r):
            mav.seq = (mav.seq + 1 + i % 3) % 256


def test_rejections_as_the_python_path():
    fast = CommandOutput(UNITS, ActuatorOutput())
    mav = mavlink.MAVLink(None, 1, 1)
    for bad in ([math.nan, 0.1, 0.1, 0.1], [0.1, math.inf, 0.1, 0.1], [0.1, 0.1, 0.1, -math.inf]):
        with pytest.raises(NonFiniteCommand):
            fast.encode(mav, np.array(bad), True, 1.0)
        with pytest.raises(NonFiniteCommand):
            fast.encode(mav, np.array(bad), False, 1.0)
        with pytest.raises(NonFiniteCommand):
            fast.encode(mav, bad, True, 1.0)                 # the failsafe's list
    with pytest.raises(NonFiniteCommand):
        fast.encode(mav, np.zeros(3), True, 1.0)             # not a 4-vector: Python path
    with pytest.raises(NonFiniteCommand):
        fast.encode(mav, [0.1] * 5, True, 1.0)
    # a speed range that puts a control outside [0, 1] on the wire (not a number): the
    # wire check refuses
    odd = CommandOutput(RotorUnits(math.nan, 1100.0, 1.0e5), ActuatorOutput())
    with pytest.raises(CommandRejected):
        odd.encode(mav, np.full(4, 1.0), True, 1.0)
    # nothing built, no time consumed
    assert fast.actuators._last_time_usec is None and odd.actuators._last_time_usec is None


def test_time_stamps_strictly_increasing_shared_with_python_path():
    out = CommandOutput(UNITS, ActuatorOutput())
    mav = mavlink.MAVLink(None, 1, 1)
    u = np.full(4, 3.0)
    a = out.encode(mav, u, True, 1.0)
    b = out.encode(mav, [3, 3, 3, 3], True, 1.0)            # ints: the Python path
    assert not isinstance(b, command_frame.FrameCommand)
    c = out.encode(mav, u, True, 0.5)
    assert (a.time_usec, b.time_usec, c.time_usec) == (1_000_000, 1_000_001, 1_000_002)


def test_pack_follows_sequence_number_and_signing():
    out = CommandOutput(UNITS, ActuatorOutput())
    ref = CommandOutput(UNITS, ActuatorOutput(), compiled=False)
    mav, mav_r = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None, 1, 1)
    u = np.array([1.0, 2.0, 3.0, 4.0])
    a = out.encode(mav, u, True, 2.0)
    b = ref.encode(mav_r, u, True, 2.0)
    mav.seq = mav_r.seq = 77                       # something was sent in between
    assert a.pack(mav) == b.pack(mav_r)
    key = bytes(range(32))
    for m in (mav, mav_r):
        m.signing.secret_key = key
        m.signing.sign_outgoing = True
        m.signing.timestamp = 123456
        m.signing.link_id = 3
    a = out.encode(mav, u, True, 3.0)
    b = ref.encode(mav_r, u, True, 3.0)
    assert a.pack(mav) == b.pack(mav_r)
    assert len(a.get_msgbuf()) > 12 + 13                 # signed
    assert a.get_type() == "HIL_ACTUATOR_CONTROLS" and a.get_msgId() == 93


def test_no_compiler_falls_back(monkeypatch):
    monkeypatch.setenv("FLIGHTCTL_NO_CODEGEN", "1")
    assert command_frame._compile() is None


def test_send_all_reaches_every_client_as_socket_sendto():
    import socket

    send_all = command_frame.send_all()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.setblocking(False)
    rx = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3)]
    try:
        for r in rx:
            r.bind(("127.0.0.1", 0))
            r.settimeout(2.0)
        clients = {r.getsockname() for r in rx}
        data = bytes(range(40))
        assert send_all(tx.fileno(), data, clients) is True
        for r in rx:
            got, sender = r.recvfrom(100)
            assert got == data and sender[1] == tx.getsockname()[1]
        # anything but dotted IPv4 (str, int) pairs: nothing sent, the Python loop's turn
        for odd in ({("localhost", 5)}, {("::1", 5)}, {("127.0.0.1", 70000)},
                    {(b"127.0.0.1", 5)}, {("127.0.0.1", 5, 0)},
                    {("127.0.0.1", p) for p in range(1, 18)}):
            assert send_all(tx.fileno(), data, odd | clients) is False
        for r in rx:
            r.setblocking(False)
            with pytest.raises(BlockingIOError):
                r.recv(100)
        assert send_all(tx.fileno(), data, set()) is True
        assert send_all(-1, data, clients) is False
    finally:
        tx.close()
        for r in rx:
            r.close()


def test_link_sends_the_same_bytes_with_and_without_send_all():
    import socket

    from hw_interface.link import MavlinkLink

    frames = []
    for compiled in (True, False):
        link = MavlinkLink("udpin:127.0.0.1:0", system_id=1, component_id=191)
        peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        peer.settimeout(2.0)
        try:
            link.send_all = command_frame.send_all() if compiled else None
            peer.bind(("127.0.0.1", 0))
            link._conn.clients.add(peer.getsockname())
            out = CommandOutput(UNITS, ActuatorOutput(), compiled=compiled)
            for i, u in enumerate(_commands(3, 20)):
                link.send(out.encode(link.mav, u, True, 1.0 + 0.02 * i))
            frames.append([peer.recvfrom(200)[0] for _ in range(29)])
        finally:
            link.close()
            peer.close()
    assert frames[0] == frames[1]
    assert {f[4] for f in frames[0]} == set(range(29))       # sequence numbers advanced



def test_recv_into_as_socket_recvfrom_into():
    import socket

    recv_into = command_frame.recv_into()
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        rx.setblocking(False)
        tx.bind(("127.0.0.1", 0))
        buf = bytearray(2048)
        assert recv_into(rx.fileno(), buf) is None             # nothing waiting
        with pytest.raises(BlockingIOError):
            rx.recvfrom_into(buf)
        for size in (1, 17, 280, 2000):
            data = bytes(i % 251 for i in range(size))
            tx.sendto(data, rx.getsockname())
            tx.sendto(data, rx.getsockname())
            got = recv_into(rx.fileno(), buf)
            assert got == (size, tx.getsockname()) and bytes(buf[:size]) == data
            assert rx.recvfrom_into(buf) == got
        tx.sendto(bytes(3000), rx.getsockname())
        small = bytearray(100)                                   # truncated, as recvfrom
        assert recv_into(rx.fileno(), small) == (100, tx.getsockname())
        with pytest.raises(OSError):
            recv_into(12345, buf)                                # not a descriptor
        with pytest.raises(BufferError):
            recv_into(rx.fileno(), b"read-only")
    finally:
        rx.close()
        tx.close()


def test_link_receives_the_same_with_and_without_recv_into():
    import socket

    from hw_interface.link import MavlinkLink

    sender = mavlink.MAVLink(None, 1, 1)
    rng = np.random.default_rng(5)
    datagrams = []
    for i in range(60):
        if i % 3 == 0:
            msg = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)
        else:
            msg = mavlink.MAVLink_attitude_quaternion_message(
                i, *rng.normal(size=7).tolist(), [0.0, 0.0, 0.0, 0.0])
        frame = bytearray(msg.pack(sender))
        sender.seq = (sender.seq + 1) % 256
        if i % 11 == 5:
            frame[-1] ^= 0xFF                                    # a bad CRC
        datagrams.append(bytes(frame))
    results = []
    for compiled in (True, False):
        link = MavlinkLink("udpin:127.0.0.1:0", system_id=1, component_id=191)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.bind(("127.0.0.1", 0))
        try:
            link.recv_into = command_frame.recv_into() if compiled else None
            got = []
            for start in range(0, 60, 20):
                for d in datagrams[start:start + 20]:
                    tx.sendto(d, link.local_address)
                time.sleep(0.05)
                got += [_seen(m) for m in link.poll(8)]
                got += [_seen(m) for m in link.poll(64)]
            results.append((got, dict(link.drop_counts),
                            sorted(link._conn.clients) == [tx.getsockname()]))
        finally:
            link.close()
            tx.close()
    assert results[0] == results[1]
    assert len(results[0][0]) > 40 and results[0][2]


def _seen(m) -> tuple:
    return (m.get_type(), m.get_srcSystem(), m.get_srcComponent(),
            getattr(m, "time_boot_ms", None), getattr(m, "q1", None),
            getattr(m, "system_status", None))
