"""MAVLink 2 UDP link: framing checks, heartbeats, optional signing and .tlog.

:class:`MavlinkLink` wraps a ``pymavlink.mavutil`` UDP connection but frames
each datagram itself instead of feeding pymavlink's byte-stream parser:

* A UDP datagram holds whole packets. pymavlink's stream parser keeps the tail
  of a truncated packet and glues it to the next datagram, so one bad datagram
  could corrupt the next good one. Here a framing error drops only the rest of
  its own datagram.
* Signed packets are checked here, not by pymavlink: the hash first
  (``MAVLink.check_signature`` stores the packet's timestamp as the stream's
  latest *before* comparing the hash, so a forged packet would make every later
  genuine packet look like a replay), then the timestamp against the local clock
  and the persisted per-stream timestamps
  (:class:`hw_interface.signing.StreamTimestamps`). pymavlink only decodes, with
  a protocol object that has no key, so it never raises our send timestamp to a
  received one.
* Unknown message ids are dropped: pymavlink returns them without checking
  their CRC or signature.
* A ``udpin`` link replies to every address pymavlink has heard from. We read
  the socket ourselves and register a sender as a reply address only once one
  of its datagrams held an accepted packet, so garbage or unsigned traffic
  cannot make us stream telemetry to a stranger.
* pymavlink binds ``udpin`` sockets with SO_REUSEADDR, so a second process on the
  same port starts silently and the kernel hands it the datagrams. We bind the
  listening socket ourselves, without SO_REUSEADDR, before anything else: a
  taken port raises :class:`PortInUse`, and while we hold it nobody else can
  bind it.
"""

import errno
import socket
import struct
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from hw_interface._mavlink import frame_crc, mavlink, mavutil
from hw_interface.autopilot import AttitudeQuaternionMessage, VfrHudMessage
from hw_interface.odometry import OdometryMessage, packet_reset_counter
from hw_interface.reject import RejectReason
from hw_interface.signing import (
    SigningConfig,
    StreamTimestamps,
    TimestampStore,
    load_signing_key,
    signature_matches,
    signing_timestamp_now,
)

__all__ = ["DEFAULT_COMPONENT_ID", "LINK_REJECT_REASONS", "MavlinkLink", "PortInUse",
           "parse_udp_device"]

DEFAULT_COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
DEFAULT_MAX_DATAGRAM_BYTES = 4096
"""Several packets may share a datagram (autopilots batch up to one MTU);
anything far beyond that is not MAVLink and is dropped unparsed."""

UDP_MAX_DATAGRAM_BYTES = 65_535

LINK_REJECT_REASONS = (
    RejectReason.OVERSIZED_DATAGRAM,
    RejectReason.BAD_PREFIX,
    RejectReason.MAVLINK1,
    RejectReason.BAD_HEADER,
    RejectReason.TRUNCATED,
    RejectReason.UNKNOWN_MESSAGE,
    RejectReason.PAYLOAD_TOO_LONG,
    RejectReason.BAD_CRC,
    RejectReason.UNSIGNED,
    RejectReason.BAD_SIGNATURE,
    RejectReason.STALE_SIGNATURE,
    RejectReason.FUTURE_SIGNATURE,
    RejectReason.MALFORMED,
)

_STX_V2 = mavlink.PROTOCOL_MARKER_V2
_STX_V1 = mavlink.PROTOCOL_MARKER_V1
_HEADER_LEN = mavlink.HEADER_LEN_V2
_CRC_LEN = 2
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIGNATURE_BLOCK_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_MAX_PACKET_LEN = _HEADER_LEN + 255 + _CRC_LEN + _SIGNATURE_BLOCK_LEN
_MIN_PACKET_LEN = _HEADER_LEN + _CRC_LEN
_CRC_FORMAT = struct.Struct("<H")
_TLOG_TIME_FORMAT = struct.Struct(">Q")
_SIGNATURE_TIME_FORMAT = struct.Struct("<IH")
_STRUCT_DECODERS = {mavlink.MAVLINK_MSG_ID_ODOMETRY: OdometryMessage.from_packet,
                    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
                        AttitudeQuaternionMessage.from_packet,
                    mavlink.MAVLINK_MSG_ID_VFR_HUD: VfrHudMessage.from_packet}
# Of the newest-only kinds, the field whose change between one sender's packets the
# receiver must see even among superseded ones (`_take_newest`): an estimator reset is
# confirmed only if the old stream has stopped, and a spoofer using the vehicle's own
# (system, component) would otherwise hide the genuine stream behind its newer packets.
_STREAM_FIELDS = {mavlink.MAVLINK_MSG_ID_ODOMETRY: packet_reset_counter}


class PortInUse(OSError):
    """The UDP address of a ``udpin`` device is already bound by another socket."""


def parse_udp_device(device: str) -> tuple[str, str, int]:
    """``"udpin:HOST:PORT"`` / ``"udpout:HOST:PORT"`` -> (mode, host, port).

    Raises ValueError naming what was expected (UDP only: the bad-input guards work per
    datagram; bridge a serial or TCP autopilot with mavlink-router).
    """
    mode, _, rest = device.partition(":")
    host, _, port = rest.rpartition(":")
    expected = (f"expected udpin:HOST:PORT or udpout:HOST:PORT with PORT 0..65535 (UDP "
                f"only; bridge serial/TCP with mavlink-router), got {device!r}")
    if mode not in ("udpin", "udpout") or not host or not port.isdigit():
        raise ValueError(expected)
    if not 0 <= int(port) <= 65535 or (mode == "udpout" and int(port) == 0):
        raise ValueError(expected)
    return mode, host, int(port)


def _bind_exclusive(device: str) -> socket.socket:
    """A non-blocking UDP socket bound to ``udpin:HOST:PORT`` without SO_REUSEADDR."""
    _, host, port = parse_udp_device(device)
    address = (host, port)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(address)
    except OSError as err:
        sock.close()
        if err.errno == errno.EADDRINUSE:
            raise PortInUse(err.errno, f"UDP {host}:{port} is already in use by another "
                            f"process (a second flightctl serve?)") from None
        raise
    sock.setblocking(False)
    return sock


class MavlinkLink:
    """One MAVLink 2 UDP endpoint of the flight-controller service.

    Parameters
    ----------
    device : str
        ``"udpin:HOST:PORT"`` to listen (replies go to every address that sent
        us an accepted packet) or
        ``"udpout:HOST:PORT"`` to send to a fixed address (replies arrive on
        our ephemeral port). Port 0 with ``udpin`` binds a free port, see
        :attr:`local_address`.
    system_id : int
        Our MAVLink system id.
    component_id : int
        Our component id, MAV_COMP_ID_ONBOARD_COMPUTER (191) by default.
    peer_system_id : int, optional
        System whose HEARTBEAT :meth:`peer_alive` tracks; any other system when None.
    heartbeat_period_s : float
        Interval of :meth:`send_heartbeat_if_due`.
    signing : SigningConfig, optional
        Sign everything we send and accept only correctly signed packets.
    tlog_path : Path, optional
        Log every packet sent and every packet accepted, in pymavlink's .tlog
        format (8-byte big-endian Unix time in us, then the raw packet).
    max_datagram_bytes : int
        Larger datagrams are dropped unparsed (OVERSIZED_DATAGRAM).
    clock : callable
        Monotonic seconds; stamps received heartbeats. Pass the same clock's
        readings as ``now_s`` to the methods below.

    Raises
    ------
    ValueError
        On a non-UDP device or out-of-range ids.
    hw_interface.signing.KeyFileError
        If signing is configured and the key file is unusable.
    """

    def __init__(
        self,
        device: str,
        *,
        system_id: int = 1,
        component_id: int = DEFAULT_COMPONENT_ID,
        peer_system_id: int | None = None,
        heartbeat_period_s: float = 1.0,
        signing: SigningConfig | None = None,
        tlog_path: Path | str | None = None,
        max_datagram_bytes: int = DEFAULT_MAX_DATAGRAM_BYTES,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        parse_udp_device(device)
        for name, value in (("system_id", system_id), ("component_id", component_id)):
            if not 1 <= value <= 255:
                raise ValueError(f"{name} must be in 1..255, got {value}")
        if peer_system_id is not None and not 1 <= peer_system_id <= 255:
            raise ValueError(f"peer_system_id must be in 1..255, got {peer_system_id}")
        if not heartbeat_period_s > 0:
            raise ValueError(f"heartbeat_period_s must be > 0, got {heartbeat_period_s}")
        if max_datagram_bytes < _MAX_PACKET_LEN:
            raise ValueError(
                f"max_datagram_bytes must be >= {_MAX_PACKET_LEN} (one maximal packet), "
                f"got {max_datagram_bytes}"
            )

        self.system_id = system_id
        self.component_id = component_id
        self.peer_system_id = peer_system_id
        self.heartbeat_period_s = heartbeat_period_s
        self.max_datagram_bytes = max_datagram_bytes
        self._clock = clock
        self._drop_counts = dict.fromkeys(LINK_REJECT_REASONS, 0)
        self._pending: deque[mavlink.MAVLink_message] = deque()
        self._last_heartbeat_sent_s: float | None = None
        self._last_peer_heartbeat_s: float | None = None
        self._superseded: dict[int, int] = {}   # per message id
        # newest-only packets checked but not decoded yet, per (id, system, component),
        # oldest first, with their checks' result; senders of accepted packets since the
        # last poll (registered as reply addresses by the poll)
        self._held: dict[tuple[int, int, int], list] = {}
        # of those, the newest one's message decoded by a prefetch (pure: the struct decode
        # of its bytes), per key: (how many were held then, the message or why it is none)
        self._early: dict[tuple[int, int, int], tuple] = {}
        # and what the poll does with them (`_newest_plan`), per key: (how many were held
        # then, the plan)
        self._plans: dict[tuple[int, int, int], tuple] = {}
        self._heard: set = set()
        # one receive buffer for the link's life: recvfrom(65535) allocated 64 kB a datagram
        self._rx = bytearray(UDP_MAX_DATAGRAM_BYTES)
        self._rx_view = memoryview(self._rx)

        # Load the key first so a bad key file fails before a socket exists.
        self._signing_key: bytes | None = None
        self._timestamp_store: TimestampStore | None = None
        self._streams: StreamTimestamps | None = None
        if signing is not None:
            self._signing_key = load_signing_key(signing.key_path)
            self._timestamp_store = TimestampStore(
                signing.timestamp_path, signing.timestamp_save_period_s
            )
            initial_timestamp = self._timestamp_store.initial_timestamp()
            self._streams = StreamTimestamps(
                Path(f"{signing.timestamp_path}.streams"), signing.future_tolerance_s,
                signing.new_stream_window_s, signing.timestamp_save_period_s)
        # decodes only: no key, so pymavlink neither checks nor learns timestamps
        self._decoder = mavlink.MAVLink(None)

        if device.startswith("udpin:"):
            # bind first and exclusively; pymavlink's own socket (SO_REUSEADDR, on an
            # ephemeral port) is replaced by it at once
            exclusive = _bind_exclusive(device)
            self._conn = mavutil.mavlink_connection(
                "udpin:" + exclusive.getsockname()[0] + ":0", source_system=system_id,
                source_component=component_id, dialect="common")
            self._conn.port.close()
            self._conn.port = exclusive
            self._conn.fd = exclusive.fileno()
        else:
            self._conn = mavutil.mavlink_connection(
                device, source_system=system_id, source_component=component_id,
                dialect="common")
        if signing is not None:
            self._conn.setup_signing(
                self._signing_key,
                sign_outgoing=True,
                allow_unsigned_callback=None,
                initial_timestamp=initial_timestamp,
                link_id=signing.link_id,
            )
            # Claim the start value at once: a crash before the first periodic
            # save must not let the next run start below it.
            self._timestamp_store.save(self._conn.mav.signing.timestamp, clock())
        self._tlog: BinaryIO | None = open(tlog_path, "wb") if tlog_path is not None else None
        # `send_all(fd, data, clients) -> bool`: the loop over a listening link's clients
        # in one compiled call (`flightctl.service.command_frame.send_all`, set by the
        # service's factory), False when it leaves the clients to the Python loop
        self.send_all: Callable[[int, bytes, object], bool] | None = None
        # `recv_into(fd, buffer) -> (n, address) | None`: recvfrom_into without an
        # exception when nothing is waiting (`command_frame.recv_into`, set likewise)
        self.recv_into: Callable[[int, bytearray], tuple | None] | None = None

    # -- properties ---------------------------------------------------------

    @property
    def mav(self) -> mavlink.MAVLink:
        """pymavlink protocol object, for the ``encode_*`` helpers."""
        return self._conn.mav

    @property
    def local_address(self) -> tuple[str, int]:
        """(host, port) our UDP socket is bound to."""
        return self._conn.port.getsockname()

    def fileno(self) -> int:
        """File descriptor of the UDP socket, for ``select``/``poll`` before :meth:`poll`."""
        return self._conn.port.fileno()

    @property
    def drop_counts(self) -> dict[RejectReason, int]:
        """Dropped packets/datagrams per link-level reason (a copy)."""
        return dict(self._drop_counts)

    @property
    def last_peer_heartbeat_s(self) -> float | None:
        """Clock time of the last peer HEARTBEAT, None if none yet."""
        return self._last_peer_heartbeat_s

    # -- sending ------------------------------------------------------------

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Pack (and sign) ``msg`` and send it.

        Best effort, like UDP itself: pymavlink swallows socket errors, and a
        ``udpin`` link sends nothing until some peer has sent it a datagram
        (that is how it learns where to send).
        """
        conn = self._conn
        mav = conn.mav
        if self._signing_key is not None:
            # pymavlink only adds 1 tick per packet; without following the wall
            # clock our timestamps fall behind real time, and a receiver that
            # restarts rejects any new stream more than a minute behind its own.
            mav.signing.timestamp = max(mav.signing.timestamp, signing_timestamp_now())
        if conn.udp_server and conn.timeout <= 0 and mav.send_callback is None:
            # what `MAVLink.send` and `mavudp.write` do for a listening link without a
            # client timeout (ours: `mavlink_connection` passes none), without their
            # per-packet clock read and set arithmetic: every client gets the packet
            buf = msg.pack(mav)
            send_all = self.send_all
            if send_all is None or not send_all(conn.fd, buf, conn.clients):
                sendto = conn.port.sendto
                for address in conn.clients:
                    try:
                        sendto(buf, address)
                    except OSError:
                        pass      # as pymavlink: best effort, and the other clients still get it
            mav.seq = (mav.seq + 1) % 256
            mav.total_packets_sent += 1
            mav.total_bytes_sent += len(buf)
        else:
            mav.send(msg)
            buf = msg.get_msgbuf()
        if self._tlog is not None:
            self._log(buf)
        if self._timestamp_store is not None:
            now_s = self._clock()
            self._timestamp_store.save_if_due(mav.signing.timestamp, now_s)
            self._streams.save_if_due(now_s)

    def send_raw(self, data: bytes) -> None:
        """Send bytes as one datagram, unchecked and unlogged (fault injection in SITL)."""
        self._conn.write(data)

    def send_heartbeat_if_due(self, now_s: float,
                              system_status: int = mavlink.MAV_STATE_ACTIVE,
                              base_mode: int = 0, force: bool = False,
                              custom_mode: int = 0) -> bool:
        """Send our HEARTBEAT if ``heartbeat_period_s`` has passed since the last.

        Call it from the control loop, so that a stalled loop stops the
        heartbeat and the vehicle notices.

        Parameters
        ----------
        now_s : float
            Current time on the link's clock [s].
        system_status : int
            MAV_STATE of the sender (the service's failsafe mode).
        base_mode : int
            MAV_MODE_FLAG bits (SAFETY_ARMED while armed).
        force : bool
            Send now (a change of state), whatever the period.
        custom_mode : int
            The sender's own mode number (the service's flight phase).

        Returns
        -------
        bool
            Whether a heartbeat was sent.
        """
        last = self._last_heartbeat_sent_s
        if not force and last is not None and now_s - last < self.heartbeat_period_s:
            return False
        self.send(
            self._conn.mav.heartbeat_encode(
                type=mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                autopilot=mavlink.MAV_AUTOPILOT_INVALID,
                base_mode=base_mode,
                custom_mode=custom_mode,
                system_status=system_status,
            )
        )
        self._last_heartbeat_sent_s = now_s
        return True

    # -- receiving ----------------------------------------------------------

    def peer_alive(self, now_s: float, timeout_s: float = 3.0) -> bool:
        """Whether a peer HEARTBEAT arrived within the last ``timeout_s`` seconds."""
        last = self._last_peer_heartbeat_s
        return last is not None and now_s - last <= timeout_s

    @property
    def superseded_count(self) -> int:
        """Checked packets not decoded because a newer one of the same kind and sender
        arrived in the same poll (see ``newest_only``)."""
        return sum(self._superseded.values())

    def superseded(self, msg_id: int) -> int:
        """:attr:`superseded_count` of one message id."""
        return self._superseded.get(msg_id, 0)

    def poll(self, max_messages: int = 64,
             newest_only: frozenset[int] = frozenset()) -> list[mavlink.MAVLink_message]:
        """Read what has arrived, without blocking.

        Reads at most ``max_messages`` datagrams, so a flood of garbage cannot
        stall the control loop; messages beyond ``max_messages`` wait for the
        next call.

        Parameters
        ----------
        max_messages : int
            Upper bound on returned messages (and datagrams read).
        newest_only : frozenset of int
            Message ids of which only the newest valid one per sender (system,
            component) since the last poll is decoded and returned. All are checked
            (CRC, signature; a failure is dropped and counted by its reason, as any
            other); the older valid ones are not decoded and are counted in
            :attr:`superseded_count`. Decoding is most of the receive cost; a controller
            needs only the newest state estimate.

        Returns
        -------
        list of MAVLink_message
            Messages that passed every link check, in arrival order (the newest-only
            ones after the others).
        """
        self._read(max_messages, newest_only)
        held = self._held
        if held:
            self._held = {}
            early, self._early = self._early, {}
            plans, self._plans = self._plans, {}
            for key, candidates in held.items():
                plan = plans.get(key)
                if plan is None or plan[0] != len(candidates):   # more came since
                    plan = (0, self._newest_plan(candidates, early.get(key)))
                self._apply_plan(plan[1])
        if self._heard:
            self._register_heard()
        pending = self._pending
        if len(pending) <= max_messages:
            got = list(pending)
            pending.clear()
            return got
        return [pending.popleft() for _ in range(max_messages)]

    def prefetch(self, max_messages: int = 64,
                 newest_only: frozenset[int] = frozenset()) -> list:
        """Read what has arrived, without blocking and without returning it: the next
        :meth:`poll` starts from it. The loop calls it in its slack shortly before a
        cycle, so that the cycle's own read finds little left to do (the datagrams came
        before the cycle either way). Packets are checked and decoded as by
        :meth:`poll`; of the ``newest_only`` kinds with a struct decoder (ODOMETRY,
        ATTITUDE_QUATERNION) the newest held one per sender is decoded now, as the poll
        would decode it (a pure function of its bytes): the poll returns that very
        message if nothing newer of its kind and sender came since, and decodes the newer
        one otherwise (what it returns, and every count, is the same either way; the
        signing stream's timestamp is still accepted by the poll only). What the poll
        would then do with each such sender's held packets is worked out too
        (`_newest_plan`, pure) and done by the poll if nothing of that kind and sender
        came since (the same steps in the same order as working it out there).

        Returns those early messages (for checks of their own in the slack, e.g.
        `OdometryFilter.precheck`); nothing is delivered before the poll (the senders of
        accepted packets become reply addresses here already)."""
        self._read(max_messages, newest_only)
        if self._heard:
            self._register_heard()
        early, plans = self._early, self._plans
        got = []
        for key, candidates in self._held.items():
            n = len(candidates)
            e = early.get(key)
            if e is not None and e[0] == n:
                msg = e[1]
            else:
                struct_decode = _STRUCT_DECODERS.get(key[0])
                if struct_decode is None:
                    continue
                msg = self._decode_struct(struct_decode, candidates[-1][0])
                early[key] = e = (n, msg)
            plan = plans.get(key)
            if plan is None or plan[0] != n:
                plans[key] = (n, self._newest_plan(candidates, e))
            if msg.__class__ is not RejectReason:
                got.append(msg)
        return got

    def _read(self, max_messages: int, newest_only: frozenset[int]) -> None:
        """Read up to ``max_messages`` datagrams into the pending messages (checked and
        decoded) and, of the newest-only kinds, into `_held` (checked)."""
        if max_messages < 1:
            raise ValueError(f"max_messages must be >= 1, got {max_messages}")
        heard = self._heard
        pending, conn, rx, view = self._pending, self._conn, self._rx, self._rx_view
        # our own read (mavudp.recv would register every sender as a reply address) into
        # the one receive buffer; a view of it is valid until the next read
        receive_into = conn.port.recvfrom_into
        fast = self.recv_into
        fd = conn.fd if fast is not None and conn.port.gettimeout() == 0.0 else None
        limit = self.max_datagram_bytes
        for _ in range(max_messages):
            if len(pending) >= max_messages:
                break
            if fd is not None:
                got = fast(fd, rx)               # None: nothing waiting (no exception)
                if got is None:
                    break
                n, sender_address = got
            else:
                try:
                    n, sender_address = receive_into(rx)
                except BlockingIOError:
                    # Linux reports ICMP port-unreachable only on connected sockets, and
                    # mavutil connects none of the udpin/udpout sockets, so "nothing
                    # waiting" is the only expected error.
                    break
            if n <= limit and n >= _MIN_PACKET_LEN and rx[0] == _STX_V2:
                # the usual datagram, one whole packet of a newest-only kind: checked and
                # held without the general framing path (`_parse_datagram` does the same)
                flags = rx[2]
                msg_id = rx[7] | rx[8] << 8 | rx[9] << 16
                if (msg_id in newest_only and not flags & ~_SIGNED
                        and n == _MIN_PACKET_LEN + rx[1] + (_SIGNATURE_BLOCK_LEN
                                                            if flags else 0)):
                    self._hold(bytes(view[:n]), msg_id, sender_address)
                    continue
            if self._parse_datagram(view[:n], newest_only, sender_address):
                heard.add(sender_address)

    def _register_heard(self) -> None:
        """Senders of accepted packets become reply addresses (a listening link)."""
        heard, conn = self._heard, self._conn
        if conn.udp_server:
            heard_s = time.time()
            for sender_address in heard:
                conn.clients.add(sender_address)
                conn.clients_last_alive[sender_address] = heard_s
        heard.clear()

    def _hold(self, packet: bytes, msg_id: int, sender_address) -> None:
        """A packet of a newest-only kind: checked now (every bad packet is counted by its
        reason), decoded only if it is still the newest of its kind and sender at the
        poll (`_take_newest`)."""
        verified = self._verify(packet)
        if verified.__class__ is RejectReason:
            self._drop(verified)
            return
        self._heard.add(sender_address)
        key = (msg_id, packet[5], packet[6])
        # its stream field (`_STREAM_FIELDS`) read now, mostly in a prefetch's slack: the
        # poll compares the held packets' fields without reading each again
        stream_field = _STREAM_FIELDS.get(msg_id)
        held = (packet, verified, None if stream_field is None else stream_field(packet))
        candidates = self._held.get(key)
        if candidates is None:
            self._held[key] = [held]
        else:
            candidates.append(held)

    def _take_newest(self, candidates: list, early: tuple | None = None) -> None:
        """Of one kind and sender's checked packets since the last poll (oldest first),
        decode the newest into the pending messages (the one before it if it does not
        decode); the older ones are counted as superseded. Of a kind with a stream field
        (`_STREAM_FIELDS`: ODOMETRY's reset counter), the newest packet whose field
        differs from that newest one's is delivered too, before it: the receiver sees
        that two streams were interleaved. `early`: (count, message) of a prefetch's
        decode of candidate count - 1 (`prefetch`), used as its decode."""
        self._apply_plan(self._newest_plan(candidates, early))

    def _newest_plan(self, candidates: list, early: tuple | None = None) -> tuple:
        """What `_take_newest` does, as data and without doing it (a pure function of the
        candidates: decodes only): (the drops' reasons, the decoded messages whose signing
        stream is then accepted, with their checks' result, in order, the (packet,
        message) pairs delivered, in order, the message id, how many are superseded)."""
        drops: list = []
        accepts: list = []
        newest = len(candidates) - 1
        for i in range(newest, -1, -1):
            packet, verified, own_stream = candidates[i]
            if early is not None and i == newest and early[0] == newest + 1:
                msg = early[1]
            else:
                msg = self._decode_message(packet)
            if msg.__class__ is RejectReason:
                drops.append(msg)
                continue
            if verified[0] is not None:
                accepts.append((msg, verified))
            msg_id = packet[7] | packet[8] << 8 | packet[9] << 16
            superseded = i
            out = []
            if i and own_stream is not None:       # a kind with a stream field
                # the newest of candidates[:i] whose stream field (read at `_hold`)
                # differs from this one's
                for j in range(i - 1, -1, -1):
                    other_packet, other_verified, stream = candidates[j]
                    if stream != own_stream:
                        superseded -= 1
                        other = self._decode_message(other_packet)
                        if other.__class__ is RejectReason:
                            drops.append(other)
                            continue
                        if other_verified[0] is not None:
                            accepts.append((other, other_verified))
                        out.append((other_packet, other))
                        break
            out.append((packet, msg))
            return drops, accepts, out, msg_id, superseded
        return drops, accepts, (), 0, 0

    def _apply_plan(self, plan: tuple) -> None:
        """Do what `_newest_plan` worked out: count the drops and the superseded, accept
        the signing streams, log and deliver."""
        drops, accepts, out, msg_id, superseded = plan
        for reason in drops:
            self._drop_counts[reason] += 1
        for msg, verified in accepts:
            self._accept_stream(msg, *verified)
        if superseded:
            self._superseded[msg_id] = self._superseded.get(msg_id, 0) + superseded
        pending = self._pending
        for packet, msg in out:
            if self._tlog is not None:
                self._log(packet)
            pending.append(msg)

    def _drop(self, reason: RejectReason) -> None:
        self._drop_counts[reason] += 1

    def _parse_datagram(self, datagram, newest_only: frozenset[int] = frozenset(),
                        sender_address=None) -> bool:
        """Check and decode the datagram's packets into the pending messages; newest-only
        kinds are checked and held (see :meth:`poll`). Whether any other packet of it was
        accepted."""
        size = len(datagram)
        if size > self.max_datagram_bytes:
            self._drop(RejectReason.OVERSIZED_DATAGRAM)
            return False
        any_valid = False
        offset = 0
        while offset < size:
            packet_len = self._frame_length(datagram, offset)
            if packet_len.__class__ is RejectReason:
                # Packet boundaries are lost; the rest of the datagram goes too.
                self._drop(packet_len)
                break
            packet = bytes(datagram[offset : offset + packet_len])   # the buffer is reused
            offset += packet_len
            msg_id = packet[7] | packet[8] << 8 | packet[9] << 16
            if msg_id in newest_only:
                self._hold(packet, msg_id, sender_address)
                continue
            verified = self._verify(packet)
            msg = verified if verified.__class__ is RejectReason else self._decode(
                packet, *verified)
            if msg.__class__ is RejectReason:
                self._drop(msg)
                continue
            any_valid = True
            self._log(packet)
            self._note_heartbeat(msg)
            self._pending.append(msg)
        return any_valid

    @staticmethod
    def _frame_length(datagram: bytes, offset: int) -> int | RejectReason:
        """Length of the MAVLink 2 packet starting at ``offset``, or why there is none."""
        remaining = len(datagram) - offset
        marker = datagram[offset]
        if marker == _STX_V1:
            return RejectReason.MAVLINK1
        if marker != _STX_V2:
            return RejectReason.BAD_PREFIX
        if remaining < _HEADER_LEN + _CRC_LEN:
            return RejectReason.TRUNCATED
        payload_len, incompat_flags = datagram[offset + 1], datagram[offset + 2]
        if incompat_flags & ~_SIGNED:
            return RejectReason.BAD_HEADER
        packet_len = _HEADER_LEN + payload_len + _CRC_LEN
        if incompat_flags & _SIGNED:
            packet_len += _SIGNATURE_BLOCK_LEN
        if remaining < packet_len:
            return RejectReason.TRUNCATED
        return packet_len

    def _check_packet(self, packet: bytes) -> mavlink.MAVLink_message | RejectReason:
        verified = self._verify(packet)
        if isinstance(verified, RejectReason):
            return verified
        return self._decode(packet, *verified)

    def _verify(self, packet: bytes) -> tuple | RejectReason:
        """Every check short of decoding: (signing stream, timestamp), None for unsigned
        links, or why the packet is dropped."""
        payload_len = packet[1]
        signed = bool(packet[2] & _SIGNED)
        msg_id = packet[7] | packet[8] << 8 | packet[9] << 16
        msg_type = mavlink.mavlink_map.get(msg_id)
        if msg_type is None:
            return RejectReason.UNKNOWN_MESSAGE
        if payload_len > msg_type.unpacker.size:
            # pymavlink would silently cut the payload to size and accept it.
            return RejectReason.PAYLOAD_TOO_LONG
        crc_end = _HEADER_LEN + payload_len
        if frame_crc(packet, crc_end, msg_type.crc_extra) != _CRC_FORMAT.unpack_from(
                packet, crc_end)[0]:
            return RejectReason.BAD_CRC
        if self._signing_key is None:
            return None, 0
        if not signed:
            return RejectReason.UNSIGNED
        if not signature_matches(self._signing_key, packet):
            return RejectReason.BAD_SIGNATURE
        low, high = _SIGNATURE_TIME_FORMAT.unpack_from(packet, len(packet) - 12)
        timestamp = low + (high << 32)
        stream = (packet[-13], packet[5], packet[6])      # link id, system, component
        verdict = self._streams.check(stream, timestamp, signing_timestamp_now())
        if verdict == "future":
            return RejectReason.FUTURE_SIGNATURE
        if verdict == "stale":
            return RejectReason.STALE_SIGNATURE
        return stream, timestamp

    def _decode(self, packet: bytes, stream, timestamp: int
                ) -> mavlink.MAVLink_message | OdometryMessage | RejectReason:
        """The message of a checked packet: those the autopilot streams (ODOMETRY,
        ATTITUDE_QUATERNION, VFR_HUD) by one struct unpack each (`_STRUCT_DECODERS`), the
        rest by pymavlink."""
        msg = self._decode_message(packet)
        if msg.__class__ is not RejectReason:
            self._accept_stream(msg, stream, timestamp)
        return msg

    def _decode_message(self, packet: bytes
                        ) -> mavlink.MAVLink_message | OdometryMessage | RejectReason:
        """`_decode` without accepting the signing stream (nothing but the decode)."""
        struct_decode = _STRUCT_DECODERS.get(packet[7] | packet[8] << 8 | packet[9] << 16)
        if struct_decode is not None:
            return self._decode_struct(struct_decode, packet)
        try:
            return self._decoder.decode(bytearray(packet))
        except (mavlink.MAVError, struct.error):
            return RejectReason.MALFORMED

    @staticmethod
    def _decode_struct(struct_decode, packet: bytes):
        """A struct decoder's message of a checked packet, or MALFORMED: a pure function
        of the packet's bytes (a prefetch may do it early, `prefetch`)."""
        try:
            return struct_decode(packet)
        except (mavlink.MAVError, struct.error):
            return RejectReason.MALFORMED

    def _accept_stream(self, msg, stream, timestamp: int) -> None:
        """A decoded message of a signed link is accepted: its stream's timestamp moves
        on (`StreamTimestamps.accept`) and the message says it was signed."""
        if stream is not None:
            self._streams.accept(stream, timestamp)
            msg._signed, msg._link_id = True, stream[0]   # verified here, not by pymavlink

    def _note_heartbeat(self, msg: mavlink.MAVLink_message) -> None:
        if msg.get_type() != "HEARTBEAT":
            return
        src_system = msg.get_srcSystem()
        expected = self.peer_system_id
        if (expected is None and src_system != self.system_id) or src_system == expected:
            self._last_peer_heartbeat_s = self._clock()

    # -- logging and shutdown -------------------------------------------------

    def _log(self, packet: bytes) -> None:
        if self._tlog is None:
            return
        # Same layout as mavutil's setup_logfile, so mavlogdump.py reads it.
        usec = int(time.time() * 1e6)
        self._tlog.write(_TLOG_TIME_FORMAT.pack(usec) + packet)

    def close(self) -> None:
        """Persist the signing timestamps, close the .tlog and the socket."""
        if self._timestamp_store is not None:
            now_s = self._clock()
            self._timestamp_store.save(self._conn.mav.signing.timestamp, now_s)
            self._streams.save(now_s)
            self._timestamp_store = None
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        self._conn.close()

    def __enter__(self) -> "MavlinkLink":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
