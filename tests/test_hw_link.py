"""MavlinkLink over real loopback UDP: wire format, robustness, signing, .tlog.

Packets are built or inspected with a bare pymavlink ``MAVLink`` object or by
hand, not with the code under test, so the checks are independent of it.
"""

import json
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v10 import common as mavlink1

from hw_interface._mavlink import mavlink, mavutil
from hw_interface.link import MavlinkLink, PortInUse
from hw_interface.odometry import OdometryFilter, StateEstimate
from hw_interface.signing import (
    KeyFileError,
    SigningConfig,
    load_signing_key,
    signing_timestamp_now,
)

REPO_ROOT = Path(__file__).resolve().parents[1]
KEY = bytes(range(32))
LOOPBACK = "127.0.0.1"


# -- helpers -----------------------------------------------------------------


class FakeClock:
    def __init__(self, now_s: float = 100.0) -> None:
        self.now_s = now_s

    def __call__(self) -> float:
        return self.now_s


def _vehicle_heartbeat() -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR,
        mavlink.MAV_AUTOPILOT_PX4,
        mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
        0,
        mavlink.MAV_STATE_ACTIVE,
        3,
    )


def _packet(msg, src_system=1, src_component=1) -> bytes:
    return msg.pack(mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component))


def _raw_v2_packet(msg_id: int, payload: bytes, crc_extra: int, incompat_flags: int = 0) -> bytes:
    """Hand-built MAVLink 2 packet (no signature) with a correct CRC."""
    header = struct.pack(
        "<BBBBBBBHB",
        0xFD,
        len(payload),
        incompat_flags,
        0,
        0,
        1,
        1,
        msg_id & 0xFFFF,
        msg_id >> 16,
    )
    crc = mavlink.x25crc(header[1:] + payload)
    crc.accumulate(bytes([crc_extra]))
    return header + payload + struct.pack("<H", crc.crc)


def _poll_until(link: MavlinkLink, count: int, timeout_s: float = 2.0) -> list:
    received = []
    deadline = time.monotonic() + timeout_s
    while len(received) < count and time.monotonic() < deadline:
        received += link.poll()
        if len(received) < count:
            time.sleep(0.002)
    return received


def _settle(link: MavlinkLink, quiet_s: float = 0.05) -> list:
    """Poll until nothing has arrived for ``quiet_s``."""
    received = []
    last = time.monotonic()
    while time.monotonic() - last < quiet_s:
        new = link.poll()
        if new:
            received += new
            last = time.monotonic()
        time.sleep(0.002)
    return received


def _nonzero(counts: dict) -> dict:
    return {reason.value: n for reason, n in counts.items() if n}


@pytest.fixture
def raw_socket():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    sock.settimeout(2.0)
    yield sock
    sock.close()


@pytest.fixture
def listener():
    link = MavlinkLink(f"udpin:{LOOPBACK}:0", system_id=2, component_id=1)
    yield link
    link.close()


@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "mavlink.key"
    path.write_bytes(KEY)
    path.chmod(0o600)
    return path


def _signing(tmp_path: Path, key_path: Path, name: str, **kwargs) -> SigningConfig:
    return SigningConfig(key_path=key_path, timestamp_path=tmp_path / f"{name}.ts", **kwargs)


# -- wire format and heartbeat ---------------------------------------------------


def test_sent_bytes_are_mavlink2_with_our_identity(raw_socket):
    port = raw_socket.getsockname()[1]
    with MavlinkLink(f"udpout:{LOOPBACK}:{port}", system_id=7) as link:
        assert link.send_heartbeat_if_due(0.0)
        data, _ = raw_socket.recvfrom(1024)
    assert data[0] == 0xFD
    msg = mavlink.MAVLink(None).decode(bytearray(data))
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (7, 191)
    assert msg.get_type() == "HEARTBEAT"
    assert msg.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    assert msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID


def test_heartbeat_period_is_configurable_and_driven_by_the_caller(raw_socket):
    port = raw_socket.getsockname()[1]
    with MavlinkLink(f"udpout:{LOOPBACK}:{port}", heartbeat_period_s=0.2) as link:
        sent = [link.send_heartbeat_if_due(t) for t in (0.0, 0.1, 0.19, 0.2, 0.3, 0.45)]
    assert sent == [True, False, False, True, False, True]


def test_peer_heartbeat_tracking(raw_socket):
    clock = FakeClock()
    with MavlinkLink(f"udpin:{LOOPBACK}:0", peer_system_id=1, clock=clock) as link:
        port = link.local_address[1]
        assert not link.peer_alive(clock.now_s)
        assert link.last_peer_heartbeat_s is None
        raw_socket.sendto(_packet(_vehicle_heartbeat(), src_system=9), (LOOPBACK, port))
        raw_socket.sendto(_packet(_vehicle_heartbeat(), src_system=1), (LOOPBACK, port))
        assert len(_poll_until(link, 2)) == 2
        assert link.last_peer_heartbeat_s == clock.now_s
        assert link.peer_alive(clock.now_s + 3.0)
        assert not link.peer_alive(clock.now_s + 3.1)
        assert link.peer_alive(clock.now_s + 4.0, timeout_s=5.0)


def test_other_systems_do_not_count_as_the_peer(raw_socket):
    with MavlinkLink(f"udpin:{LOOPBACK}:0", peer_system_id=1) as link:
        raw_socket.sendto(_packet(_vehicle_heartbeat(), src_system=9), link.local_address)
        assert len(_poll_until(link, 1)) == 1
        assert link.last_peer_heartbeat_s is None


def test_udpin_replies_only_to_senders_of_valid_packets(listener, raw_socket):
    raw_socket.settimeout(0.2)
    raw_socket.sendto(b"\xfd junk", listener.local_address)
    _settle(listener)
    listener.send_heartbeat_if_due(0.0)
    with pytest.raises(TimeoutError):
        raw_socket.recvfrom(1024)

    raw_socket.sendto(_packet(_vehicle_heartbeat()), listener.local_address)
    assert len(_poll_until(listener, 1)) == 1
    listener.send_heartbeat_if_due(10.0)
    data, _ = raw_socket.recvfrom(1024)
    assert mavlink.MAVLink(None).decode(bytearray(data)).get_type() == "HEARTBEAT"


def test_udpin_send_gives_every_client_pymavlinks_bytes(tmp_path, key_file):
    """The listening link's own send path: each client that sent an accepted packet gets
    exactly the bytes pymavlink's `MAVLink.send` packs (unsigned and signed), the sequence
    number advancing by one a packet."""
    from hw_interface.actuators import encode_hil_actuator_controls
    for signing in (None, _signing(tmp_path, key_file, "srv")):
        link = MavlinkLink(f"udpin:{LOOPBACK}:0", system_id=2, component_id=191,
                           signing=signing)
        clients = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
        try:
            for c in clients:
                c.bind((LOOPBACK, 0))
                c.settimeout(2.0)
                hb = _vehicle_heartbeat()
                if signing is None:
                    c.sendto(_packet(hb), link.local_address)
                else:
                    signer = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
                    signer.signing.secret_key = KEY
                    signer.signing.sign_outgoing = True
                    signer.signing.timestamp = signing_timestamp_now()
                    c.sendto(hb.pack(signer), link.local_address)
            _poll_until(link, 2)
            reference = mavlink.MAVLink(None, srcSystem=2, srcComponent=191)
            if signing is not None:
                reference.signing.secret_key = KEY
                reference.signing.sign_outgoing = True
                reference.signing.link_id = signing.link_id
            for i in range(3):
                msgs = [encode_hil_actuator_controls(link.mav, 1000 + i, [0.1, 0.2, 0.3, 0.4],
                                                     True),
                        link.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                  mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                  mavlink.MAV_STATE_ACTIVE)]
                for msg in msgs:
                    seq = link.mav.seq
                    if signing is not None:   # ahead of the clock: the link keeps it
                        link.mav.signing.timestamp = signing_timestamp_now() + 10**6
                        reference.signing.timestamp = link.mav.signing.timestamp
                    reference.seq = seq
                    if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                        ref_msg = mavlink.MAVLink_hil_actuator_controls_message(
                            1000 + i, [0.1, 0.2, 0.3, 0.4] + [0.0] * 12, msg.mode, 0)
                    else:
                        ref_msg = mavlink.MAVLink_heartbeat_message(
                            mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                            mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3)
                    expected = ref_msg.pack(reference)
                    link.send(msg)
                    assert link.mav.seq == (seq + 1) % 256
                    for c in clients:
                        assert c.recvfrom(1024)[0] == expected
        finally:
            for c in clients:
                c.close()
            link.close()


def test_udpin_send_reaches_the_other_clients_when_one_fails(raw_socket):
    # UDP is best effort per client: a client the kernel refuses (unreachable, EPERM)
    # must not cost the others the packet (the first fast send path stopped at it)
    with MavlinkLink(f"udpin:{LOOPBACK}:0", peer_system_id=1) as link:
        raw_socket.sendto(_packet(_vehicle_heartbeat()), link.local_address)
        assert len(_poll_until(link, 1)) == 1
        conn, refused = link._conn, ("192.0.2.1", 9)
        real_port = conn.port

        class RefusingPort:
            def sendto(self, buf, address):
                if address == refused:
                    raise OSError("refused")
                return real_port.sendto(buf, address)

        conn.clients, conn.port = [refused, *conn.clients], RefusingPort()
        try:
            link.send(link.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                mavlink.MAV_STATE_ACTIVE))
        finally:
            conn.port = real_port
        raw_socket.settimeout(2.0)
        data, _ = raw_socket.recvfrom(1024)
        assert mavlink.MAVLink(None).decode(bytearray(data)).get_type() == "HEARTBEAT"


def test_udpout_survives_an_absent_peer(raw_socket):
    port = raw_socket.getsockname()[1]
    raw_socket.close()  # nobody listens there any more
    with MavlinkLink(f"udpout:{LOOPBACK}:{port}") as link:
        for t in range(3):
            link.send_heartbeat_if_due(float(t))
            assert link.poll() == []


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="udpin"):
        MavlinkLink("tcp:127.0.0.1:5760")
    with pytest.raises(ValueError, match="system_id"):
        MavlinkLink(f"udpin:{LOOPBACK}:0", system_id=0)
    with pytest.raises(ValueError, match="max_datagram_bytes"):
        MavlinkLink(f"udpin:{LOOPBACK}:0", max_datagram_bytes=100)


def test_poll_returns_at_most_max_messages(listener, raw_socket):
    packet = _packet(_vehicle_heartbeat())
    for _ in range(5):
        raw_socket.sendto(packet + packet, listener.local_address)  # 2 packets per datagram
    time.sleep(0.05)
    assert len(listener.poll(max_messages=3)) == 3
    assert len(listener.poll(max_messages=3)) == 3
    assert len(_settle(listener)) == 4


# -- two processes ---------------------------------------------------------------

_SENDER_SCRIPT = r"""
import json, sys, time
import numpy as np
from hw_interface._mavlink import mavlink
from hw_interface.link import MavlinkLink, PortInUse
from hw_interface.odometry import encode_odometry

port, total = int(sys.argv[1]), int(sys.argv[2])
link = MavlinkLink(f"udpout:127.0.0.1:{port}", system_id=1, component_id=1,
                   peer_system_id=2, heartbeat_period_s=0.05)
x = np.r_[1.0, 2.0, 3.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1]
sent = {"ODOMETRY": 0, "HEARTBEAT": 0, "nan": 0, "wrong_frame": 0}
for i in range(total):
    sent["HEARTBEAT"] += link.send_heartbeat_if_due(time.monotonic())
    msg = encode_odometry(link.mav, 1.0 + 0.01 * i, x, velocity_frame="body")
    if i % 5 == 1:
        msg.vx = float("nan")
        sent["nan"] += 1
    elif i % 5 == 3:
        msg.frame_id = mavlink.MAV_FRAME_LOCAL_ENU
        sent["wrong_frame"] += 1
    link.send(msg)
    sent["ODOMETRY"] += 1
    time.sleep(0.001)
deadline = time.monotonic() + 5.0
while not link.peer_alive(time.monotonic()) and time.monotonic() < deadline:
    sent["HEARTBEAT"] += link.send_heartbeat_if_due(time.monotonic())
    link.poll()
    time.sleep(0.005)
sent["peer_alive"] = link.peer_alive(time.monotonic())
link.close()
print(json.dumps(sent))
"""


def test_odometry_and_heartbeats_between_two_processes(listener):
    total = 50
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    child = subprocess.Popen(
        [sys.executable, "-c", _SENDER_SCRIPT, str(listener.local_address[1]), str(total)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        text=True,
    )
    gate = OdometryFilter(vehicle_system_id=1)
    received = {"ODOMETRY": 0, "HEARTBEAT": 0}
    states = []
    deadline = time.monotonic() + 15.0
    try:
        while child.poll() is None and time.monotonic() < deadline:
            for msg in listener.poll():
                received[msg.get_type()] = received.get(msg.get_type(), 0) + 1
                if msg.get_type() == "ODOMETRY":
                    result = gate.process(msg)
                    if isinstance(result, StateEstimate):
                        states.append(result)
            if received["HEARTBEAT"]:
                # udpin learns the child's address from its first datagram.
                listener.send_heartbeat_if_due(time.monotonic())
            time.sleep(0.002)
        for msg in _settle(listener):
            received[msg.get_type()] = received.get(msg.get_type(), 0) + 1
            if msg.get_type() == "ODOMETRY":
                gate.process(msg)
        stdout, stderr = child.communicate(timeout=5.0)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == 0, stderr
    sent = json.loads(stdout)

    assert sent["peer_alive"] is True
    assert listener.peer_alive(time.monotonic())
    assert received == {"ODOMETRY": sent["ODOMETRY"], "HEARTBEAT": sent["HEARTBEAT"]}
    assert gate.accepted_count == total - sent["nan"] - sent["wrong_frame"]
    assert _nonzero(gate.reject_counts) == {
        "non_finite": sent["nan"],
        "wrong_frame": sent["wrong_frame"],
    }
    assert _nonzero(listener.drop_counts) == {}
    np.testing.assert_allclose(states[0].x[0:3], [1.0, 2.0, 3.0], atol=1e-6)
    np.testing.assert_allclose(states[0].x[3:6], [0.5, 0.0, 0.0], atol=1e-6)


# -- malformed input -------------------------------------------------------------


def test_malformed_datagrams_are_counted_and_dropped(listener, raw_socket):
    rng = np.random.default_rng(6)
    good = _packet(_vehicle_heartbeat())
    heartbeat_payload = good[10:-2]
    hb_crc_extra = mavlink.MAVLink_heartbeat_message.crc_extra
    garbage = bytes([0x55]) + rng.integers(0, 256, 200, dtype=np.uint8).tobytes()
    bad_crc = bytearray(good)
    bad_crc[12] ^= 0xFF
    cases = {
        "bad_prefix": garbage,
        "truncated": good[:-4],
        "oversized_datagram": good * 400,  # 8400 bytes
        "bad_crc": bytes(bad_crc),
        "mavlink1": mavlink1.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(
            mavlink1.MAVLink(None, srcSystem=1, srcComponent=1)
        ),
        "bad_header": _raw_v2_packet(0, heartbeat_payload, hb_crc_extra, incompat_flags=0x02),
        "unknown_message": _raw_v2_packet(60_000, b"\x01\x02\x03", 0),
        "payload_too_long": _raw_v2_packet(0, heartbeat_payload + b"\x07" * 20, hb_crc_extra),
    }
    assert cases["mavlink1"][0] == 0xFE
    for datagram in cases.values():
        raw_socket.sendto(datagram, listener.local_address)
        raw_socket.sendto(good, listener.local_address)
    # A good packet followed by junk in one datagram: the packet still counts.
    raw_socket.sendto(good + b"\x00junk", listener.local_address)

    received = _settle(listener, quiet_s=0.1)
    assert len(received) == len(cases) + 1
    assert all(msg.get_type() == "HEARTBEAT" for msg in received)
    expected = dict.fromkeys(cases, 1)
    expected["bad_prefix"] += 1
    assert _nonzero(listener.drop_counts) == expected


def test_random_datagrams_never_yield_a_message(listener, raw_socket):
    rng = np.random.default_rng(7)
    for size in rng.integers(1, 600, 100):
        datagram = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
        raw_socket.sendto(b"\xfd" + datagram, listener.local_address)
    raw_socket.sendto(_packet(_vehicle_heartbeat()), listener.local_address)
    received = _settle(listener, quiet_s=0.1)
    assert [msg.get_type() for msg in received] == ["HEARTBEAT"]
    # Each datagram is counted at least once (a packet-level drop can precede a
    # framing error in the same datagram).
    assert sum(listener.drop_counts.values()) >= 100


# -- signing -----------------------------------------------------------------------


def test_key_file_readable_by_others_is_refused(key_file):
    key_file.chmod(0o644)
    with pytest.raises(KeyFileError, match=str(key_file)):
        load_signing_key(key_file)
    with pytest.raises(KeyFileError, match="0644"):
        MavlinkLink(f"udpin:{LOOPBACK}:0", signing=SigningConfig(key_file, key_file.parent / "t"))


def test_key_file_formats(tmp_path, key_file):
    assert load_signing_key(key_file) == KEY
    hex_file = tmp_path / "hex.key"
    hex_file.write_text(KEY.hex() + "\n")
    hex_file.chmod(0o600)
    assert load_signing_key(hex_file) == KEY
    short = tmp_path / "short.key"
    short.write_bytes(KEY[:31])
    short.chmod(0o600)
    with pytest.raises(KeyFileError, match="32 raw bytes"):
        load_signing_key(short)
    with pytest.raises(KeyFileError, match="cannot read"):
        load_signing_key(tmp_path / "missing.key")


@pytest.fixture
def signed_pair(tmp_path, key_file):
    receiver = MavlinkLink(
        f"udpin:{LOOPBACK}:0", system_id=2, signing=_signing(tmp_path, key_file, "rx")
    )
    sender = MavlinkLink(
        f"udpout:{LOOPBACK}:{receiver.local_address[1]}",
        system_id=1,
        component_id=1,
        signing=_signing(tmp_path, key_file, "tx", link_id=3),
    )
    yield sender, receiver
    sender.close()
    receiver.close()


def test_signed_messages_pass_and_are_signed_on_the_wire(signed_pair):
    sender, receiver = signed_pair
    sender.send(_vehicle_heartbeat())
    (msg,) = _poll_until(receiver, 1)
    assert msg.get_signed()
    assert msg.get_link_id() == 3
    assert msg.get_msgbuf()[2] & mavlink.MAVLINK_IFLAG_SIGNED


def test_unsigned_and_wrongly_signed_packets_are_dropped(signed_pair, raw_socket):
    sender, receiver = signed_pair
    raw_socket.sendto(_packet(_vehicle_heartbeat()), receiver.local_address)
    wrong_key = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    wrong_key.signing.secret_key = bytes(32)
    wrong_key.signing.sign_outgoing = True
    wrong_key.signing.timestamp = signing_timestamp_now()
    raw_socket.sendto(_vehicle_heartbeat().pack(wrong_key), receiver.local_address)
    sender.send(_vehicle_heartbeat())
    received = _settle(receiver)
    assert len(received) == 1 and received[0].get_signed()
    assert _nonzero(receiver.drop_counts) == {"unsigned": 1, "bad_signature": 1}


def test_replayed_packet_is_dropped(signed_pair, raw_socket):
    sender, receiver = signed_pair
    msg = _vehicle_heartbeat()
    sender.send(msg)
    assert len(_poll_until(receiver, 1)) == 1
    raw_socket.sendto(msg.get_msgbuf(), receiver.local_address)
    assert _settle(receiver) == []
    assert _nonzero(receiver.drop_counts) == {"stale_signature": 1}


def test_forged_future_timestamp_does_not_lock_out_the_sender(signed_pair, raw_socket):
    sender, receiver = signed_pair
    genuine_first = _vehicle_heartbeat()
    sender.send(genuine_first)
    # Same stream (link id, system, component) as the sender, far-future timestamp,
    # correct CRC, wrong key: everything an attacker without the key can do.
    forger = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    forger.signing.secret_key = b"\xaa" * 32
    forger.signing.sign_outgoing = True
    forger.signing.link_id = 3
    forger.signing.timestamp = sender.mav.signing.timestamp + 10**12
    forged = _vehicle_heartbeat().pack(forger)
    raw_socket.sendto(forged, receiver.local_address)
    time.sleep(0.02)
    genuine_second = _vehicle_heartbeat()
    sender.send(genuine_second)

    received = _settle(receiver)
    assert len(received) == 2
    assert _nonzero(receiver.drop_counts) == {"bad_signature": 1}

    # Plain pymavlink, fed the same three packets, is locked out: this is the
    # hole the link guards against.
    plain = mavlink.MAVLink(None)
    plain.signing.secret_key = KEY
    plain.decode(bytearray(genuine_first.get_msgbuf()))
    for packet in (forged, genuine_second.get_msgbuf()):
        with pytest.raises(mavlink.MAVError, match="signature"):
            plain.decode(bytearray(packet))


def test_signing_timestamp_follows_the_wall_clock(tmp_path, key_file, raw_socket):
    port = raw_socket.getsockname()[1]
    config = _signing(tmp_path, key_file, "tx")
    with MavlinkLink(f"udpout:{LOOPBACK}:{port}", signing=config) as link:
        link.mav.signing.timestamp = 1  # as if the clock was wrong at start
        before = signing_timestamp_now()
        link.send(_vehicle_heartbeat())
        data, _ = raw_socket.recvfrom(1024)
    tlow, thigh = struct.unpack("<IH", data[-12:-6])
    assert tlow + (thigh << 32) >= before


def test_signing_timestamp_persists_across_restarts(tmp_path, key_file, raw_socket):
    port = raw_socket.getsockname()[1]
    clock = FakeClock()
    config = _signing(tmp_path, key_file, "tx", timestamp_save_period_s=5.0)
    # Stored value far ahead of the wall clock, as after running with a clock
    # that later jumped back: the next run must continue above it.
    future = signing_timestamp_now() + 10**10
    config.timestamp_path.write_text(f"{future}\n")

    with MavlinkLink(f"udpout:{LOOPBACK}:{port}", signing=config, clock=clock) as link:
        start = link.mav.signing.timestamp
        assert start >= future + 5 * 100_000
        assert int(config.timestamp_path.read_text()) == start  # claimed at once
        link.send(_vehicle_heartbeat())
        assert int(config.timestamp_path.read_text()) == start  # not due yet
        clock.now_s += 5.0
        link.send(_vehicle_heartbeat())
        assert int(config.timestamp_path.read_text()) == start + 2  # periodic save
        link.send(_vehicle_heartbeat())
    assert int(config.timestamp_path.read_text()) == start + 3  # saved on close
    assert oct(config.timestamp_path.stat().st_mode & 0o777) == oct(0o600)

    with MavlinkLink(f"udpout:{LOOPBACK}:{port}", signing=config) as link:
        assert link.mav.signing.timestamp > start + 3


def test_corrupt_timestamp_file_is_reported(tmp_path, key_file):
    config = _signing(tmp_path, key_file, "tx")
    config.timestamp_path.write_text("not a number")
    with pytest.raises(ValueError, match=str(config.timestamp_path)):
        MavlinkLink(f"udpin:{LOOPBACK}:0", signing=config)


def _signed_by_key_holder(msg, timestamp, link_id=3, src_system=1, src_component=1):
    """A packet correctly signed with KEY at `timestamp`: a peer with the key and a wrong
    clock, or a capture of a genuine packet."""
    mav = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    mav.signing.secret_key = KEY
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp
    return msg.pack(mav)


def _arm_command():
    return mavlink.MAVLink_command_long_message(2, 191, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                                0, 1, 0, 0, 0, 0, 0, 0)


def _restart(link, tmp_path, key_file):
    link.close()
    return MavlinkLink(f"udpin:{LOOPBACK}:0", system_id=2,
                       signing=_signing(tmp_path, key_file, "rx"))


def test_a_future_signed_stamp_is_refused_and_never_persisted(signed_pair, raw_socket,
                                                               tmp_path, key_file):
    # probe 5: one correctly signed packet stamped 1 h ahead locked the genuine stream out,
    # also after a restart (pymavlink raised and persisted the timestamp)
    sender, receiver = signed_pair
    sender.send(_vehicle_heartbeat())
    assert len(_poll_until(receiver, 1)) == 1
    hour_ahead = signing_timestamp_now() + 3600 * 100_000
    raw_socket.sendto(_signed_by_key_holder(_vehicle_heartbeat(), hour_ahead),
                      receiver.local_address)
    time.sleep(0.02)
    sender.send(_vehicle_heartbeat())
    assert len(_settle(receiver)) == 1                        # the genuine one
    assert _nonzero(receiver.drop_counts) == {"future_signature": 1}
    assert receiver.mav.signing.timestamp < signing_timestamp_now() + 100_000
    receiver = _restart(receiver, tmp_path, key_file)
    try:
        stored = json.loads((tmp_path / "rx.ts.streams").read_text())
        assert max(stored.values()) < signing_timestamp_now() + 100_000
        assert int((tmp_path / "rx.ts").read_text()) < signing_timestamp_now() + 100_000
        sender._conn.port.close()                              # send to the new receiver
        with MavlinkLink(f"udpout:{LOOPBACK}:{receiver.local_address[1]}", system_id=1,
                         component_id=1,
                         signing=_signing(tmp_path, key_file, "tx", link_id=3)) as again:
            again.send(_vehicle_heartbeat())
            assert len(_poll_until(receiver, 1)) == 1
    finally:
        receiver.close()


def test_a_captured_signed_arm_is_refused_after_a_restart(signed_pair, raw_socket, tmp_path,
                                                          key_file):
    # probe 6: a signed ARM captured 2 s earlier, replayed after a restart, armed the service
    sender, receiver = signed_pair
    arm = _arm_command()
    sender.send(arm)
    captured = arm.get_msgbuf()
    assert [m.get_type() for m in _poll_until(receiver, 1)] == ["COMMAND_LONG"]
    receiver = _restart(receiver, tmp_path, key_file)        # persisted on close
    try:
        raw_socket.sendto(bytes(captured), receiver.local_address)
        assert _settle(receiver) == []
        assert _nonzero(receiver.drop_counts) == {"stale_signature": 1}
    finally:
        receiver.close()
    # after a crash (nothing persisted) the new-stream window still refuses a packet stamped
    # 2 s ago, and accepts one within the window (1 s by default)
    (tmp_path / "rx.ts.streams").unlink()
    receiver = MavlinkLink(f"udpin:{LOOPBACK}:0", system_id=2,
                           signing=_signing(tmp_path, key_file, "rx"))
    try:
        now = signing_timestamp_now()
        raw_socket.sendto(_signed_by_key_holder(_arm_command(), now - 200_000),
                          receiver.local_address)
        assert _settle(receiver) == []
        raw_socket.sendto(_signed_by_key_holder(_arm_command(), now - 20_000),
                          receiver.local_address)
        assert [m.get_type() for m in _settle(receiver)] == ["COMMAND_LONG"]
        assert _nonzero(receiver.drop_counts) == {"stale_signature": 1}
    finally:
        receiver.close()


def test_a_udp_port_in_use_is_refused(listener):
    # probe 7: a second service on the same port started silently and took the odometry
    address = f"udpin:{LOOPBACK}:{listener.local_address[1]}"
    with pytest.raises(PortInUse, match="already in use"):
        MavlinkLink(address)
    # nor can a plain pymavlink endpoint (SO_REUSEADDR) share it while we hold it
    with pytest.raises(OSError):
        mavutil.mavlink_connection(address)


def test_only_the_newest_odometry_per_sender_is_decoded(listener, raw_socket):
    from flightctl.model import hover_state
    from hw_interface.odometry import encode_odometry

    x = hover_state([0.0, 0.0, 1.0])

    def odometry(t_s, system):
        return _packet(encode_odometry(mavlink.MAVLink(None), t_s, x), src_system=system)

    for i in range(5):
        raw_socket.sendto(odometry(1.0 + 0.01 * i, 1), listener.local_address)
    raw_socket.sendto(odometry(7.0, 7) + odometry(7.5, 7), listener.local_address)
    raw_socket.sendto(_packet(_vehicle_heartbeat()), listener.local_address)
    time.sleep(0.1)                                   # all of it waiting in the socket
    got = listener.poll(64, newest_only=frozenset({mavlink.MAVLINK_MSG_ID_ODOMETRY}))
    odo = {m.get_srcSystem(): m.time_usec for m in got if m.get_type() == "ODOMETRY"}
    assert odo == {1: 1_040_000, 7: 7_500_000}
    assert [m.get_type() for m in got].count("HEARTBEAT") == 1
    assert listener.superseded_count == 5
    assert listener.peer_alive(listener._clock(), 1.0)


def test_a_second_reset_counter_of_one_sender_is_not_hidden_by_newer_packets(listener,
                                                                              raw_socket):
    """A spoofer with the vehicle's own (system, component) sends a new reset counter
    after each genuine ODOMETRY: newest-only would hand the gate the spoofed packets alone,
    and the "reset" would look as if the old stream had stopped. The newest packet of the
    other counter is delivered before the newest one; one counter alone stays one."""
    from flightctl.model import hover_state
    from hw_interface.odometry import encode_odometry

    x = hover_state([0.0, 0.0, 1.0])
    newest_only = frozenset({mavlink.MAVLINK_MSG_ID_ODOMETRY})

    def odometry(t_s, reset_counter):
        return _packet(encode_odometry(mavlink.MAVLink(None), t_s, x,
                                       reset_counter=reset_counter))

    for i in range(3):
        raw_socket.sendto(odometry(10.0 + 0.01 * i, 4), listener.local_address)   # genuine
        raw_socket.sendto(odometry(0.001 * (i + 1), 5), listener.local_address)   # spoofed
    time.sleep(0.1)
    got = listener.poll(64, newest_only)
    assert [(m.reset_counter, m.time_usec) for m in got] == [(4, 10_020_000), (5, 3000)]
    assert listener.superseded_count == 4
    # counter 0 travels as a dropped trailing zero: read as 0, the same stream as 0
    for i in range(3):
        raw_socket.sendto(odometry(11.0 + 0.01 * i, 0), listener.local_address)
    time.sleep(0.1)
    assert [m.time_usec for m in listener.poll(64, newest_only)] == [11_020_000]
    assert listener.superseded_count == 6


def test_a_bad_newest_odometry_falls_back_to_the_newest_valid_one(listener, raw_socket):
    """Only the newest valid one of a kind is decoded: garbage sent after the vehicle's
    stream (a corrupted CRC, a spoofed header) cannot take its estimate away; each
    failure is counted by its reason, the older valid ones as superseded."""
    from flightctl.model import hover_state
    from hw_interface.odometry import encode_odometry
    from hw_interface.reject import RejectReason

    x = hover_state([0.0, 0.0, 1.0])
    packets = [bytearray(_packet(encode_odometry(mavlink.MAVLink(None), 1.0 + 0.01 * i, x)))
               for i in range(4)]
    packets[3][-1] ^= 0xFF                            # the newest: bad CRC
    packets[2][20] ^= 0x01                            # the one before: bad CRC too
    for p in packets:
        raw_socket.sendto(bytes(p), listener.local_address)
    time.sleep(0.1)
    got = listener.poll(64, newest_only=frozenset({mavlink.MAVLINK_MSG_ID_ODOMETRY}))
    assert [m.time_usec for m in got] == [1_010_000]
    assert listener.drop_counts[RejectReason.BAD_CRC] == 2
    assert listener.superseded_count == 1
    assert listener.peer_alive(listener._clock(), 1.0) is False   # no heartbeat came


def test_a_prefetch_then_a_poll_returns_what_one_poll_would(listener, raw_socket):
    """The loop reads in its slack (`prefetch`) and the cycle's poll starts from it: the
    same messages as one poll of everything (the newest ODOMETRY of each sender decoded,
    the rest in arrival order), each bad packet counted once."""
    from flightctl.model import hover_state
    from hw_interface.odometry import encode_odometry
    from hw_interface.reject import RejectReason

    x = hover_state([0.0, 0.0, 1.0])
    newest_only = frozenset({mavlink.MAVLINK_MSG_ID_ODOMETRY})

    def odometry(t_s):
        return _packet(encode_odometry(mavlink.MAVLink(None), t_s, x))

    for i in range(3):
        raw_socket.sendto(odometry(1.0 + 0.01 * i), listener.local_address)
    raw_socket.sendto(b"junk", listener.local_address)
    time.sleep(0.1)
    listener.prefetch(64, newest_only)
    assert listener.drop_counts[RejectReason.BAD_PREFIX] == 1   # read and checked already
    raw_socket.sendto(_packet(_vehicle_heartbeat()), listener.local_address)
    raw_socket.sendto(odometry(1.05), listener.local_address)
    time.sleep(0.1)
    got = listener.poll(64, newest_only)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "ODOMETRY"]
    assert got[1].time_usec == 1_050_000
    assert listener.superseded_count == 3
    assert listener.drop_counts[RejectReason.BAD_PREFIX] == 1
    assert listener.poll(64, newest_only) == []


@pytest.mark.parametrize("newer_after_prefetch", [False, True])
def test_a_prefetch_then_a_poll_equals_one_poll_with_interleaved_streams(
        raw_socket, newer_after_prefetch):
    """The prefetch also works out what the poll does with each sender's held packets
    (`_newest_plan`); against a second link that only polls, fed the same datagrams: the
    same messages (two ODOMETRY streams of one sender interleaved: the other stream's
    newest is delivered too; a bad CRC among them), the same superseded and drop counts,
    whether or not more came between the prefetch and the poll."""
    from flightctl.model import hover_state
    from hw_interface.odometry import encode_odometry
    from hw_interface.reject import RejectReason

    x = hover_state([0.0, 0.0, 1.0])
    newest_only = frozenset({mavlink.MAVLINK_MSG_ID_ODOMETRY,
                             mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION})

    def odometry(t_s, counter, component=1):
        return _packet(encode_odometry(mavlink.MAVLink(None), t_s, x, reset_counter=counter),
                       src_component=component)

    bad = bytearray(odometry(1.035, 0))
    bad[-1] ^= 0xFF                                     # its CRC
    first = [odometry(1.0, 0), odometry(1.01, 1), odometry(1.02, 0), odometry(1.03, 0),
             bytes(bad), odometry(1.0, 0, component=2), odometry(1.01, 0, component=2)]
    second = [odometry(1.04, 1), odometry(1.05, 0)] if newer_after_prefetch else []
    links = [MavlinkLink(f"udpin:{LOOPBACK}:0", system_id=2, component_id=1)
             for _ in range(2)]
    try:
        prefetching, polling = links
        for p in first:
            for link in links:
                raw_socket.sendto(p, link.local_address)
        time.sleep(0.1)
        early = prefetching.prefetch(64, newest_only)
        assert len(early) == 2                          # the newest of each sender
        for p in second:
            for link in links:
                raw_socket.sendto(p, link.local_address)
        time.sleep(0.1)
        got = [prefetching.poll(64, newest_only), polling.poll(64, newest_only)]
        assert [_odometry_fields(m) for m in got[0]] == [_odometry_fields(m) for m in got[1]]
        assert len(got[0]) == 3                         # component 1's two streams, then 2's
        # the other stream's newest, then the newest
        assert [(m.reset_counter, m.time_usec) for m in got[0][:2]] == (
            [(1, 1_040_000), (0, 1_050_000)] if second else [(1, 1_010_000), (0, 1_030_000)])
        assert prefetching.superseded_count == polling.superseded_count
        assert prefetching.drop_counts == polling.drop_counts
        assert prefetching.drop_counts[RejectReason.BAD_CRC] == 1
        assert prefetching.poll(64, newest_only) == polling.poll(64, newest_only) == []
    finally:
        for link in links:
            link.close()


# -- telemetry log ---------------------------------------------------------------------


def test_tlog_is_readable_by_pymavlink(tmp_path, raw_socket):
    tlog = tmp_path / "flight.tlog"
    with MavlinkLink(f"udpin:{LOOPBACK}:0", system_id=5, tlog_path=tlog) as link:
        raw_socket.sendto(_packet(_vehicle_heartbeat(), src_system=1), link.local_address)
        raw_socket.sendto(b"junk", link.local_address)
        assert len(_poll_until(link, 1)) == 1
        link.send_heartbeat_if_due(0.0)  # goes back to the raw socket

    reader = mavutil.mavlink_connection(str(tlog))
    logged = []
    while (msg := reader.recv_match()) is not None:
        logged.append((msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent()))
    assert logged == [("HEARTBEAT", 1, 1), ("HEARTBEAT", 5, 191)]
    assert reader._timestamp == pytest.approx(time.time(), abs=60)

    mavlogdump = Path(sys.executable).parent / "mavlogdump.py"
    if not mavlogdump.exists():
        pytest.skip("mavlogdump.py not installed")
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}
    result = subprocess.run(
        [sys.executable, str(mavlogdump), "--types", "HEARTBEAT", str(tlog)],
        capture_output=True,
        text=True,
        timeout=30,
        env=env,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("HEARTBEAT") == 2


def _odometry_fields(m):
    return (m.get_srcSystem(), m.get_srcComponent(), m.time_usec, m.x, m.y, m.z, list(m.q),
            m.vx, m.vy, m.vz, m.rollspeed, m.pitchspeed, m.yawspeed, m.frame_id,
            m.child_frame_id, m.reset_counter, m.estimator_type, m.quality)


def test_a_prefetch_decodes_the_newest_early_and_the_poll_returns_that_very_message(
        listener, raw_socket):
    """Nothing newer after the prefetch: the poll returns the message the prefetch decoded
    (its fields those of pymavlink's decode of the same bytes), with the counts one poll
    of everything gives; something newer: the newer one, decoded by the poll."""
    from flightctl.model import hover_state
    from hw_interface.odometry import encode_odometry
    x = hover_state([0.0, 0.0, 1.0])
    newest_only = frozenset({mavlink.MAVLINK_MSG_ID_ODOMETRY})
    packets = [_packet(encode_odometry(mavlink.MAVLink(None), 1.0 + 0.01 * i, x), src_system=1,
                       src_component=1 + i % 2) for i in range(4)]
    for p in packets:
        raw_socket.sendto(p, listener.local_address)
    time.sleep(0.1)
    early = listener.prefetch(64, newest_only)
    assert sorted(m.time_usec for m in early) == [1_020_000, 1_030_000]
    got = listener.poll(64, newest_only)
    assert [id(m) for m in got] == [id(m) for m in early]      # no decode in the poll
    reference = {m.get_srcComponent(): m for m in
                 (mavlink.MAVLink(None).decode(bytearray(p)) for p in packets[2:])}
    assert [_odometry_fields(m) for m in got] == [
        _odometry_fields(reference[m.get_srcComponent()]) for m in got]
    assert listener.superseded_count == 2
    # a newer one after the prefetch: the poll decodes it, the early one is superseded
    raw_socket.sendto(packets[0], listener.local_address)
    time.sleep(0.05)
    (early,) = listener.prefetch(64, newest_only)
    raw_socket.sendto(_packet(encode_odometry(mavlink.MAVLink(None), 2.0, x)),
                      listener.local_address)
    time.sleep(0.05)
    (msg,) = listener.poll(64, newest_only)
    assert msg is not early and msg.time_usec == 2_000_000
    assert listener.superseded_count == 3
    assert not any(listener.drop_counts.values())


def test_a_signed_links_early_decode_accepts_its_stream_at_the_poll(signed_pair):
    """Signed: the prefetch's early decode leaves the stream's timestamp to the poll; the
    message is then signed, and a replay of it is stale, as without a prefetch."""
    from flightctl.model import hover_state
    from hw_interface.odometry import encode_odometry
    from hw_interface.reject import RejectReason

    sender, receiver = signed_pair
    newest_only = frozenset({mavlink.MAVLINK_MSG_ID_ODOMETRY})
    msg = encode_odometry(sender.mav, 1.0, hover_state([0.0, 0.0, 1.0]))
    sender.send(msg)
    time.sleep(0.05)
    (early,) = receiver.prefetch(64, newest_only)
    assert early._signed is False                            # not accepted yet
    (got,) = receiver.poll(64, newest_only)
    assert got is early and got._signed and got._link_id == 3
    sender.send_raw(msg.get_msgbuf())                        # a replay of the same packet
    time.sleep(0.05)
    assert receiver.prefetch(64, newest_only) == []
    assert receiver.poll(64, newest_only) == []
    assert receiver.drop_counts[RejectReason.STALE_SIGNATURE] == 1
