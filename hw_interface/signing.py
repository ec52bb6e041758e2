"""MAVLink 2 signing: key files, timestamps that survive restarts, signature check.

MAVLink 2 signatures are ``sha256(key + packet_without_signature)[:6]`` and
carry a 48-bit timestamp in units of 10 us since 2015-01-01 00:00 UTC. A
receiver drops packets whose timestamp does not increase per
``(link_id, system, component)`` stream, so a sender must never reuse a
timestamp, not even after a restart on a computer without a real-time clock.

Receiving (:class:`StreamTimestamps`, not pymavlink's check): pymavlink accepts
a stream it has not seen up to 60 s old (so a signed ARM captured a little
earlier is accepted again after a restart), forgets every stream on restart,
and raises our own send timestamp to the largest one it received (so one
correctly signed packet from a peer whose clock is an hour ahead makes us sign
an hour ahead, persists that, and every receiver rejects us). Here:

* a timestamp more than ``future_tolerance_s`` ahead of the local clock is
  rejected (FUTURE_SIGNATURE) and never stored, so nothing in the future is ever
  persisted and our own send timestamp follows only our own clock;
* the last accepted timestamp of each stream is persisted (next to the send
  timestamp, ``<timestamp_path>.streams``) and after a restart a stream must be
  newer than it (STALE_SIGNATURE);
* the first packet of a stream in a process, known before or not, must be at
  most ``new_stream_window_s`` older than the local clock (STALE_SIGNATURE): a
  packet captured earlier and replayed after a restart is refused even if the
  last save did not reach the disk.
"""

import hashlib
import json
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
    "StreamTimestamps",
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
        How often the timestamps are written while running (also on close).
    future_tolerance_s : float
        A received timestamp further ahead of the local clock is rejected.
    new_stream_window_s : float
        The first packet of a stream in this process may be at most this much older
        than the local clock.
    """

    key_path: Path
    timestamp_path: Path
    link_id: int = 0
    timestamp_save_period_s: float = 10.0
    future_tolerance_s: float = 1.0
    new_stream_window_s: float = 1.0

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
        """Timestamp to start signing from.

        Our send timestamp is ``max(last + 1, wall clock)``, so every timestamp used
        before is at most the wall clock of its time: when the clock is past the stored
        value, the clock itself is safe and keeps our stamps where receivers expect them
        (a receiver refuses stamps ahead of its clock). Only when the clock is behind the
        stored value (it went back, or no real-time clock) could stamps used after the
        last save be reused; then start one save period of ticks above the stored value
        (pymavlink adds 1 tick per packet, so that covers any rate up to 100 000
        packets/s).

        Raises
        ------
        TimestampFileError
            If the file exists but does not hold a non-negative integer.
        """
        now_ticks = signing_timestamp_now(unix_time_s)
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return now_ticks
        except (OSError, UnicodeDecodeError) as err:
            raise TimestampFileError(f"signing timestamp file {self.path}: cannot read it: "
                                     f"{getattr(err, 'strerror', None) or err}") from None
        try:
            stored = int(text.strip())
        except ValueError:
            raise TimestampFileError(f"signing timestamp file {self.path} is corrupt: "
                                     f"expected one non-negative integer, got "
                                     f"{text[:40]!r}") from None
        if stored < 0:
            raise TimestampFileError(f"signing timestamp file {self.path} holds negative "
                                     f"{stored}")
        if now_ticks > stored:
            return now_ticks
        return stored + int(self.save_period_s * TIMESTAMP_TICKS_PER_S)

    def save(self, timestamp: int, now_s: float) -> None:
        """Write ``timestamp`` atomically (a crash mid-write keeps the old value)."""
        _write_atomically(self.path, f"{timestamp}\n")
        self._last_save_s = now_s

    def save_if_due(self, timestamp: int, now_s: float) -> bool:
        """Save if ``save_period_s`` has passed since the last save; return whether it did."""
        if self._last_save_s is not None and now_s - self._last_save_s < self.save_period_s:
            return False
        self.save(timestamp, now_s)
        return True


def _write_atomically(path: Path, text: str) -> None:
    """Write `text` to `path` (mode 0600) so that a crash leaves the old or the new file."""
    directory = path.parent
    directory.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=directory, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as tmp:
            tmp.write(text)
            tmp.flush()
            os.fsync(tmp.fileno())
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise


MAX_STREAMS = 1024
"""Streams remembered; only correctly signed packets create one, so this bounds memory
against a key holder cycling through ids, not against strangers."""

StreamKey = tuple[int, int, int]   # (link_id, system, component)


class StreamTimestamps:
    """Replay and future-stamp protection for received signed packets (module docstring).

    Parameters
    ----------
    path : Path
        JSON file of the last accepted timestamp per stream.
    future_tolerance_s, new_stream_window_s, save_period_s : float
        See :class:`SigningConfig`.
    """

    def __init__(self, path: Path | str, future_tolerance_s: float,
                 new_stream_window_s: float, save_period_s: float) -> None:
        self.path = Path(path)
        self.future_ticks = int(future_tolerance_s * TIMESTAMP_TICKS_PER_S)
        self.window_ticks = int(new_stream_window_s * TIMESTAMP_TICKS_PER_S)
        self.save_period_s = save_period_s
        self._last: dict[StreamKey, int] = self._load()
        self._seen: set[StreamKey] = set()      # streams with a packet in this process
        self._dirty = False
        self._last_save_s: float | None = None

    def _load(self) -> dict[StreamKey, int]:
        try:
            data = json.loads(self.path.read_text())
            return {tuple(int(v) for v in key.split("/")): int(ts)
                    for key, ts in data.items()}
        except FileNotFoundError:
            return {}
        except (OSError, UnicodeDecodeError, ValueError, AttributeError, TypeError) as err:
            raise TimestampFileError(f"signing stream file {self.path} is corrupt or "
                                     f"unreadable ({err}); delete it to accept every "
                                     f"stream as new") from None

    def check(self, key: StreamKey, timestamp: int, now_ticks: int) -> str | None:
        """Why a correctly signed packet of stream `key` must be dropped, or None.

        Returns "future" or "stale"; changes nothing (call `accept` once it is used).
        """
        if timestamp > now_ticks + self.future_ticks:
            return "future"
        last = self._last.get(key)
        if last is not None and timestamp <= last:
            return "stale"
        if key not in self._seen and timestamp < now_ticks - self.window_ticks:
            return "stale"
        return None

    def accept(self, key: StreamKey, timestamp: int) -> None:
        if key not in self._last and len(self._last) >= MAX_STREAMS:
            del self._last[min(self._last, key=self._last.__getitem__)]
        # max: a newest-only packet (hw_interface.link.MavlinkLink.poll) is accepted after
        # later packets of its stream that were decoded at once
        self._last[key] = max(timestamp, self._last.get(key, 0))
        self._seen.add(key)
        self._dirty = True

    def save_if_due(self, now_s: float) -> None:
        if not self._dirty:
            return
        if self._last_save_s is not None and now_s - self._last_save_s < self.save_period_s:
            return
        self.save(now_s)

    def save(self, now_s: float) -> None:
        text = json.dumps({"/".join(map(str, k)): ts for k, ts in self._last.items()})
        _write_atomically(self.path, text + "\n")
        self._dirty = False
        self._last_save_s = now_s
