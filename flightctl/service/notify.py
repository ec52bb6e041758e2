"""systemd notification over $NOTIFY_SOCKET (sd_notify(3) protocol), no extra dependency."""

from __future__ import annotations

import logging
import os
import socket

log = logging.getLogger(__name__)


class Notifier:
    """Sends READY=1 / WATCHDOG=1 / STOPPING=1 datagrams; a no-op outside systemd."""

    def __init__(self, environ=os.environ):
        address = environ.get("NOTIFY_SOCKET", "")
        self.watchdog_usec = int(environ.get("WATCHDOG_USEC", "0") or 0)
        self._sock = None
        self._address = None
        if address:
            if address.startswith("@"):        # abstract namespace
                address = "\0" + address[1:]
            self._address = address
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.setblocking(False)
            log.info("systemd notification socket %s", environ["NOTIFY_SOCKET"])

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, state: str) -> bool:
        """Send one state string, e.g. "READY=1"; False when not under systemd or on error."""
        if self._sock is None:
            return False
        try:
            self._sock.sendto(state.encode(), self._address)
            return True
        except OSError as exc:
            log.warning("sd_notify %r failed: %s", state, exc)
            return False

    def ready(self, status: str = "") -> bool:
        return self.notify("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self) -> bool:
        return self.notify("STOPPING=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
