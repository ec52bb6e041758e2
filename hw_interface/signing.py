"""MAVLink 2 signing: key files, timestamps that survive restarts, signature check.

MAVLink 2 signatures are ``sha256(key + packet_without_signature)[:6]`` and
carry a 48-bit timestamp in units of 10 us since 2015-01-01 00:00 UTC. A
receiver drops packets whose timestamp does not increase per
``(link_id, system, component)`` stream, so a sender must never reuse a
timestamp, not even after a restart on a computer without a real-time clock.
"""

import hashlib
import os
import stat
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "KeyFileError",
    "TimestampFileError",
    "SigningConfig",
    "TimestampStore",
    "load_signing_key",
    "signature_matches",
    "signing_timestamp_now",
]

SIGNING_EPOCH_UNIX_S = 1_420_070_400
"""2015-01-01 00:00:00 UTC, the zero of MAVLink signing timestamps."""
TIMESTAMP_TICKS_PER_S = 100_000
"""Signing timestamps count 10 us ticks."""
KEY_LEN_BYTES = 32
_SIGNATURE_LEN_BYTES = 6


class KeyFileError(ValueError):
    """The signing key file is missing, unsafe or malformed."""


class TimestampFileError(ValueError):
    """The persisted signing timestamp file cannot be read or is corrupt."""


@dataclass(frozen=True)
class SigningConfig:
    """How a :class:`hw_interface.link.MavlinkLink` signs and verifies packets.

    Parameters
    ----------
    key_path : Path
        File holding the 32-byte secret key, raw or as 64 hex characters; must
        not be readable or writable by group or others.
    timestamp_path : Path
        Where the last used signing timestamp is kept between runs.
    link_id : int
        MAVLink link id (0..255) written into our signatures.
    timestamp_save_period_s : float
        How often the timestamp is written while running (also on close).
    """

    key_path: Path
    timestamp_path: Path
    link_id: int = 0
    timestamp_save_period_s: float = 10.0

    def __post_init__(self) -> None:
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"link_id must be in 0..255, got {self.link_id}")
        if not self.timestamp_save_period_s > 0:
            raise ValueError(
                f"timestamp_save_period_s must be > 0, got {self.timestamp_save_period_s}"
            )


def load_signing_key(path: Path | str) -> bytes:
    """Read a 32-byte signing key from a private file.

    Parameters
    ----------
    path : Path or str
        Exactly 32 raw bytes, or 64 hexadecimal characters (surrounding
        whitespace ignored).

    Returns
    -------
    bytes
        The 32-byte key.

    Raises
    ------
    KeyFileError
        If the file is missing, not a regular file, accessible by group or
        others (``mode & 0o077``), or not in one of the two formats.
    """
    path = Path(path)
    try:
        info = path.stat()
    except OSError as err:
        raise KeyFileError(f"cannot read signing key file {path}: {err}") from err
    if not stat.S_ISREG(info.st_mode):
        raise KeyFileError(f"signing key file {path} is not a regular file")
    mode = stat.S_IMODE(info.st_mode)
    if mode & 0o077:
        raise KeyFileError(
            f"signing key file {path} has mode {mode:04o}: group/other may access it; "
            f"run 'chmod 600 {path}'"
        )
    data = path.read_bytes()
    if len(data) == KEY_LEN_BYTES:
        return data
    text = data.strip()
    if len(text) == 2 * KEY_LEN_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise KeyFileError(
        f"signing key file {path} must hold {KEY_LEN_BYTES} raw bytes or "
        f"{2 * KEY_LEN_BYTES} hex characters, found {len(data)} bytes"
    )


def signing_timestamp_now(unix_time_s: float | None = None) -> int:
    """Signing timestamp for a wall-clock time.

    Parameters
    ----------
    unix_time_s : float, optional
        Defaults to ``time.time()``.

    Returns
    -------
    int
        10 us ticks since 2015-01-01 (0 for earlier times, e.g. an unset clock).
    """
    now_s = time.time() if unix_time_s is None else unix_time_s
    return max(0, int((now_s - SIGNING_EPOCH_UNIX_S) * TIMESTAMP_TICKS_PER_S))


def signature_matches(key: bytes, packet: bytes) -> bool:
    """Whether a signed MAVLink 2 packet's signature was made with ``key``.

    Checks only the hash, not the timestamp, and changes no state; that is the
    point, see :class:`hw_interface.link.MavlinkLink`.

    Parameters
    ----------
    key : bytes
        32-byte secret key.
    packet : bytes
        A complete signed packet (header .. signature).
    """
    digest = hashlib.sha256(key + packet[:-_SIGNATURE_LEN_BYTES]).digest()
    return digest[:_SIGNATURE_LEN_BYTES] == packet[-_SIGNATURE_LEN_BYTES:]


class TimestampStore:
    """Keeps the last signing timestamp in a file so restarts never reuse one.

    Parameters
    ----------
    path : Path
        Timestamp file (decimal ticks); written atomically with mode 0600.
    save_period_s : float
        Minimum interval between periodic saves.
    """

    def __init__(self, path: Path | str, save_period_s: float) -> None:
        self.path = Path(path)
        self.save_period_s = save_period_s
        self._last_save_s: float | None = None

    def initial_timestamp(self, unix_time_s: float | None = None) -> int:
        """Timestamp to start signing from: ``max(stored + margin, now)``.

        Between two periodic saves the live timestamp may have advanced past
        the stored one without being written (crash). pymavlink adds 1 tick per
        packet, so a margin of one save period of ticks covers any rate up to
        100 000 packets/s even when the wall clock is wrong.

        Raises
        ------
        ValueError
            If the file exists but does not hold a non-negative integer.
        """
        now_ticks = signing_timestamp_now(unix_time_s)
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return now_ticks
        try:
            stored = int(text.strip())
        except ValueError as err:
            raise ValueError(f"signing timestamp file {self.path} is corrupt: {text!r}") from err
        if stored < 0:
            raise ValueError(f"signing timestamp file {self.path} holds negative {stored}")
        margin = int(self.save_period_s * TIMESTAMP_TICKS_PER_S)
        return max(stored + margin, now_ticks)

    def save(self, timestamp: int, now_s: float) -> None:
        """Write ``timestamp`` atomically (a crash mid-write keeps the old value)."""
        directory = self.path.parent
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(dir=directory, prefix=self.path.name, suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as tmp:
                tmp.write(f"{timestamp}\n")
                tmp.flush()
                os.fsync(tmp.fileno())
            os.replace(tmp_name, self.path)
        except BaseException:
            Path(tmp_name).unlink(missing_ok=True)
            raise
        self._last_save_s = now_s

    def save_if_due(self, timestamp: int, now_s: float) -> bool:
        """Save if ``save_period_s`` has passed since the last save; return whether it did."""
        if self._last_save_s is not None and now_s - self._last_save_s < self.save_period_s:
            return False
        self.save(timestamp, now_s)
        return True
