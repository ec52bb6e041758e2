"""Why an incoming MAVLink packet or message was dropped.

One enum for the link layer (:mod:`hw_interface.link`) and the ODOMETRY
checks (:mod:`hw_interface.odometry`) so counters from both can be logged and
summed under one set of names. Values are the names used in logs.
"""

from enum import Enum


class RejectReason(Enum):
    """Reason an incoming packet or message was not passed to the controller."""

    # ODOMETRY content checks (hw_interface.odometry)
    WRONG_FRAME = "wrong_frame"
    """frame_id / child_frame_id combination not supported."""
    NON_FINITE = "non_finite"
    """NaN or inf in position, attitude, velocity or angular rate."""
    BAD_QUATERNION = "bad_quaternion"
    """Quaternion norm differs from 1 by more than the tolerance."""
    IMPLAUSIBLE = "implausible"
    """Finite but outside the physical limits: position outside the flight volume and its
    margin, speed or angular rate beyond what the vehicle can do."""
    TIME_BACKWARDS = "time_backwards"
    """time_usec not strictly greater than the last accepted one."""
    TIME_JUMP = "time_jump"
    """time_usec ahead of the last accepted one by more than the local time elapsed since
    plus a tolerance (a spoofed or corrupt far-future stamp)."""
    RESET_UNCONFIRMED = "reset_unconfirmed"
    """A new reset_counter whose stream has not yet run alone for long enough to be taken
    for an estimator reset (hw_interface.odometry.RESET_CONFIRM_S)."""
    WRONG_SYSTEM = "wrong_system"
    """Sender system id is not the configured vehicle."""

    # Link-level checks (hw_interface.link)
    BAD_PREFIX = "bad_prefix"
    """Bytes that do not start a MAVLink 2 packet (garbage)."""
    MAVLINK1 = "mavlink1"
    """A MAVLink 1 packet; this service speaks MAVLink 2 only."""
    BAD_HEADER = "bad_header"
    """Unknown incompatibility flags in the MAVLink 2 header."""
    TRUNCATED = "truncated"
    """Datagram ends before the packet its header announces."""
    OVERSIZED_DATAGRAM = "oversized_datagram"
    """Datagram larger than the configured limit; dropped unparsed."""
    PAYLOAD_TOO_LONG = "payload_too_long"
    """Payload longer than the message definition allows."""
    UNKNOWN_MESSAGE = "unknown_message"
    """Message id not in the common dialect (its CRC cannot be checked)."""
    BAD_CRC = "bad_crc"
    """Checksum mismatch."""
    UNSIGNED = "unsigned"
    """Unsigned packet while signing is required."""
    BAD_SIGNATURE = "bad_signature"
    """Signature does not match the shared key."""
    STALE_SIGNATURE = "stale_signature"
    """Correctly signed but with a timestamp already seen (replay), not newer than the
    stream's persisted one, or, for a stream's first packet, too old."""
    FUTURE_SIGNATURE = "future_signature"
    """Correctly signed but stamped further ahead of the local clock than the tolerance
    (never stored, so it cannot lock out the genuine sender)."""
    MALFORMED = "malformed"
    """pymavlink could not decode an otherwise well-framed packet."""
