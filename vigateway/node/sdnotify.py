"""systemd's notify protocol, without a dependency: datagrams to ``$NOTIFY_SOCKET``.

``READY=1`` when the gateway is up, ``STATUS=...`` with a short state line, ``WATCHDOG=1`` for
``WatchdogSec=`` (at half of ``$WATCHDOG_USEC``), ``STOPPING=1`` on an orderly stop. Without
``$NOTIFY_SOCKET`` (not started by systemd) every call does nothing.
"""

from __future__ import annotations

import os
import socket


class SdNotify:
    """A connection to the service manager's notify socket, if there is one."""

    def __init__(self, environ: dict[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        self._address = env.get("NOTIFY_SOCKET") or None
        if self._address and self._address.startswith("@"):
            self._address = "\0" + self._address[1:]  # the abstract namespace
        usec = env.get("WATCHDOG_USEC")
        pid = env.get("WATCHDOG_PID")
        mine = pid is None or pid == str(os.getpid())
        self.watchdog_interval_s: float | None = (
            int(usec) / 2e6 if usec and usec.isdigit() and int(usec) > 0 and mine else None
        )
        self._socket: socket.socket | None = None
        self.sent: int = 0
        self.failed: int = 0

    @property
    def enabled(self) -> bool:
        """Whether there is a service manager to tell."""
        return self._address is not None

    def notify(self, *lines: str) -> None:
        """Send ``KEY=value`` lines in one datagram (errors are counted, never raised)."""
        if self._address is None:
            return
        try:
            if self._socket is None:
                self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
                # Never block the TX cycle on a slow reader: a full queue drops the message.
                self._socket.setblocking(False)  # noqa: FBT003 (the socket API)
            self._socket.sendto("\n".join(lines).encode(), self._address)
            self.sent += 1
        except OSError:
            self.failed += 1

    def ready(self, status: str) -> None:
        """The service is up."""
        self.notify("READY=1", f"STATUS={status}")

    def status(self, status: str) -> None:
        """A short state line for ``systemctl status``."""
        self.notify(f"STATUS={status}")

    def watchdog(self) -> None:
        """Keep-alive for ``WatchdogSec=``."""
        self.notify("WATCHDOG=1")

    def stopping(self) -> None:
        """An orderly stop has begun."""
        self.notify("STOPPING=1", "STATUS=stopping")

    def close(self) -> None:
        """Close the socket."""
        if self._socket is not None:
            self._socket.close()
            self._socket = None
