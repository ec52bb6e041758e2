"""Single place that selects pymavlink's MAVLink 2 ``common`` dialect.

pymavlink picks the wire protocol from the ``MAVLINK20`` environment variable
when ``mavutil`` is imported and when :func:`mavutil.set_dialect` runs: without
it, ``mavutil`` loads the ``dialects.v10`` package and every packet starts with
0xFE (MAVLink 1). Everything in :mod:`hw_interface` imports ``mavlink`` and
``mavutil`` from here so the choice is made once, before any connection exists,
regardless of who imported pymavlink first.
"""

import hashlib
import os
import struct

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402  (must follow the environment variable)
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

mavutil.set_dialect("common")

if mavutil.mavlink is not mavlink or mavlink.WIRE_PROTOCOL_VERSION != "2.0":
    raise ImportError("pymavlink did not select the MAVLink 2 'common' dialect")

_MCRF4XX = getattr(mavlink, "mcrf4xx", None)   # pymavlink's C routine (fastcrc), if any
_EXTRA_BYTE = [bytes([i]) for i in range(256)]
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIGNATURE_LINK_TIME = struct.Struct("<BQ")


def frame_crc(frame, crc_end: int, crc_extra: int) -> int:
    """MAVLink's X.25 CRC of ``frame[1:crc_end]`` (header after the marker, payload) and
    the message's CRC_EXTRA: by pymavlink's C routine when it has one, without building
    its ``x25crc`` object per packet, else by that object."""
    if _MCRF4XX is None:
        crc = mavlink.x25crc(frame[1:crc_end])
        crc.accumulate(_EXTRA_BYTE[crc_extra])
        return crc.crc
    return _MCRF4XX(_EXTRA_BYTE[crc_extra], _MCRF4XX(frame[1:crc_end], 0xFFFF))


def pack_frame(mav: mavlink.MAVLink, msg_id: int, crc_extra: int, payload: bytes) -> bytes:
    """A MAVLink 2 packet of `payload` from `mav`'s system, component and sequence number,
    signed as `mav` signs (the bytes pymavlink's ``MAVLink_message.pack`` makes: trailing
    zeros of the payload dropped, the signing timestamp advanced by one). Like pymavlink's
    pack it does not advance ``mav.seq``: ``mav.send`` does."""
    signing = mav.signing
    signed = signing.sign_outgoing
    if not signed and _MCRF4XX is not None:
        # the usual case in fewer steps (the same bytes): the CRC accumulated over the
        # header after its marker, then the payload, then CRC_EXTRA
        body = payload.rstrip(b"\0") or payload[:1]
        header = _HEADER.pack(mavlink.PROTOCOL_MARKER_V2, len(body), 0, 0, mav.seq,
                              mav.srcSystem, mav.srcComponent, msg_id & 0xFFFF, msg_id >> 16)
        crc = _MCRF4XX(_EXTRA_BYTE[crc_extra],
                       _MCRF4XX(body, _MCRF4XX(header[1:], 0xFFFF)))
        return header + body + _CRC.pack(crc)
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:
        n -= 1
    frame = bytearray(_HEADER.pack(mavlink.PROTOCOL_MARKER_V2, n,
                                   mavlink.MAVLINK_IFLAG_SIGNED if signed else 0, 0,
                                   mav.seq, mav.srcSystem, mav.srcComponent,
                                   msg_id & 0xFFFF, msg_id >> 16))
    frame += payload[:n]
    frame += _CRC.pack(frame_crc(frame, len(frame), crc_extra))
    if signed:
        frame += _SIGNATURE_LINK_TIME.pack(signing.link_id, signing.timestamp)[:7]
        frame += hashlib.sha256(signing.secret_key + frame).digest()[:6]
        signing.timestamp += 1
    return bytes(frame)


class StructMessage:
    """Base of the messages decoded straight from a checked packet's payload with one
    `struct.unpack_from` instead of pymavlink's message objects (`hw_interface.odometry
    .OdometryMessage`, `hw_interface.autopilot`'s ATTITUDE_QUATERNION and VFR_HUD; the
    autopilot streams them at up to 200 Hz, pymavlink's decode cost ~20 us a message):
    pymavlink's accessors that the service uses. A subclass sets NAME, id and _PAYLOAD
    (its payload's `struct.Struct`) and fills its fields in `from_packet`, which trusts
    the framing, CRC and signature (`MavlinkLink` checks them first)."""

    __slots__ = ("_src_system", "_src_component", "_signed", "_link_id")
    NAME = ""
    id = -1
    _PAYLOAD: struct.Struct

    @classmethod
    def _unpack(cls, packet: bytes):
        """A new message with the packet's sender, and its payload's fields."""
        payload_len = packet[1]
        payload = packet[mavlink.HEADER_LEN_V2:mavlink.HEADER_LEN_V2 + payload_len]
        if payload_len < cls._PAYLOAD.size:      # MAVLink 2 drops trailing zero bytes
            payload = payload + bytes(cls._PAYLOAD.size - payload_len)
        m = cls.__new__(cls)
        m._src_system, m._src_component = packet[5], packet[6]
        m._signed, m._link_id = False, 0
        return m, cls._PAYLOAD.unpack_from(payload)

    def get_type(self) -> str:
        return self.NAME

    def get_msgId(self) -> int:  # noqa: N802  (pymavlink's name)
        return self.id

    def get_srcSystem(self) -> int:  # noqa: N802
        return self._src_system

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._src_component


__all__ = ["StructMessage", "frame_crc", "mavlink", "mavutil", "pack_frame"]
