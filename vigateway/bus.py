"""python-can at the edge: open a bus, send with retries, read it, reopen it.

Everything that touches a python-can bus goes through here, so that no ``can.CanError`` or
``OSError`` reaches the runtime untranslated: they become :class:`~vigateway.errors.BusError`.

- :class:`ManagedBus` sends with a bounded retry (a full TX queue, ``ENOBUFS``, a controller
  that refused once) and counts every retry and failure; an interface that went away
  (``ENETDOWN``, ``ENODEV``, ...) marks the bus *gone*, and :meth:`ManagedBus.reopen` opens it
  afresh.
- :class:`BusReader` hands received frames to a callback on the event loop: through the loop's
  reader where the bus has a file descriptor (SocketCAN), else from a thread. Written here, not
  taken from ``can.Notifier``, because the Notifier's file-descriptor path passes a receive
  error to the loop's exception handler only (the listener never hears of it, the reader stays
  registered); a gateway must know its bus failed.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import re
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can

from vigateway.errors import BusError

GONE_ERRNOS = frozenset({errno.ENETDOWN, errno.ENODEV, errno.ENXIO, errno.EBADF, errno.ENETUNREACH})
"""The interface is down or gone: sending again will not help, reopening may."""

_DRAIN = 64  # frames taken per wake of the loop's reader


@dataclass(frozen=True, slots=True)
class BusSettings:
    """Which bus to open: a python-can interface (``socketcan``, ``virtual``, ...) and channel."""

    interface: str = "virtual"
    channel: str = "vigateway"
    bitrate: int | None = None
    fd: bool = False
    data_bitrate: int | None = None
    timing: can.BitTiming | can.BitTimingFd | None = None
    kwargs: tuple[tuple[str, object], ...] = ()
    """More keyword arguments for the interface's bus class (python-can's ``--bus-kwargs``)."""


def open_bus(settings: BusSettings) -> can.BusABC:
    """Open the bus, or raise BusError saying which and why."""
    kwargs: dict[str, object] = {"fd": settings.fd, **dict(settings.kwargs)}
    for name in ("bitrate", "data_bitrate", "timing"):
        value = getattr(settings, name)
        if value is not None:
            kwargs[name] = value
    try:
        return can.Bus(settings.channel, settings.interface, **kwargs)  # type: ignore[arg-type]
    except (can.CanError, OSError, ValueError, TypeError, ImportError) as err:
        msg = f"cannot open {settings.interface} bus {settings.channel!r}: {err}"
        raise BusError(msg) from err


_IFF_UP = 0x1
_SYSFS_NET = Path("/sys/class/net")
_IFNAME = re.compile(r"[A-Za-z0-9_.:-]{1,15}")  # the kernel's names: at most 15 characters


def interface_down(settings: BusSettings, sysfs: Path = _SYSFS_NET) -> str | None:
    """Why a SocketCAN interface cannot carry frames now (it is down), or None.

    A raw CAN socket binds to a down interface without complaint and fails only when it sends
    or receives: a reopen checks this first, so that a down interface is not "reopened" in a
    loop. None where it cannot tell (another interface type, no such file): the bus says.
    """
    if settings.interface != "socketcan" or not _IFNAME.fullmatch(settings.channel):
        return None
    try:
        flags = int((sysfs / settings.channel / "flags").read_text().strip(), 16)
    except (OSError, ValueError):
        return None
    return None if flags & _IFF_UP else f"interface {settings.channel} is down"


def error_number(err: BaseException) -> int | None:
    """The OS error number behind a python-can or OS error, if there is one."""
    if isinstance(err, can.CanError) and err.error_code is not None:
        return err.error_code
    if isinstance(err, OSError):
        return err.errno
    cause = err.__cause__
    return error_number(cause) if cause is not None else None


class ManagedBus:
    """A bus that sends with retries and can be reopened after its interface went away.

    Call it with a frame to send it (it is a platform's frame sender).
    """

    def __init__(
        self,
        opener: Callable[[], can.BusABC],
        *,
        retries: int = 3,
        retry_delay_s: float = 0.00025,
        down: Callable[[], str | None] = lambda: None,
    ) -> None:
        """``down`` says why a reopen would not carry frames yet (:func:`interface_down`)."""
        self._opener = opener
        self._down = down
        self.retries = retries
        self.retry_delay_s = retry_delay_s
        self.counts: Counter[str] = Counter()
        self.gone = False
        """The interface went away: reopen before sending or receiving again."""
        self.bus = opener()

    def __call__(self, frame: can.Message) -> None:
        """Send one frame, retrying a refusal up to ``retries`` times; BusError if it failed."""
        if self.gone:
            self.counts["tx_bus_gone"] += 1
            msg = f"send of 0x{frame.arbitration_id:X}: the interface is gone"
            raise BusError(msg)
        for attempt in range(self.retries + 1):
            try:
                self.bus.send(frame, timeout=0)
            except (can.CanError, OSError) as err:
                code = error_number(err)
                if code in GONE_ERRNOS or (isinstance(err, can.CanOperationError) and _closed(err)):
                    self.mark_gone()
                    self.counts["tx_bus_gone"] += 1
                    msg = f"send of 0x{frame.arbitration_id:X} failed: {err}"
                    raise BusError(msg) from err
                if attempt == self.retries:
                    self.counts["tx_failed"] += 1
                    msg = f"send of 0x{frame.arbitration_id:X} failed: {err}"
                    raise BusError(msg) from err
                self.counts["tx_retry"] += 1
                time.sleep(self.retry_delay_s)
            else:
                return

    def mark_gone(self) -> None:
        """The interface went away (a send or a receive said so)."""
        if not self.gone:
            self.counts["bus_gone"] += 1
        self.gone = True

    def reopen(self) -> None:
        """Close the old bus and open a new one (BusError if it cannot be opened yet)."""
        why = self._down()
        if why is not None:
            raise BusError(why)
        with contextlib.suppress(Exception):
            self.bus.shutdown()
        self.bus = self._opener()
        self.gone = False
        self.counts["bus_reopened"] += 1

    def shutdown(self) -> None:
        """Close the bus."""
        with contextlib.suppress(Exception):
            self.bus.shutdown()


def _closed(err: can.CanOperationError) -> bool:
    # python-can's virtual bus (and others) refuse an operation on a bus that was shut down.
    return "closed bus" in str(err)


class BusReader:
    """Frames of a bus to ``on_frame`` on the loop; a receive failure to ``on_error``, once."""

    def __init__(
        self,
        bus: can.BusABC,
        loop: asyncio.AbstractEventLoop,
        on_frame: Callable[[can.Message], None],
        on_error: Callable[[Exception], None],
    ) -> None:
        self._bus = bus
        self._loop = loop
        self._on_frame = on_frame
        self._on_error = on_error
        self._stopped = threading.Event()
        self._lock = threading.Lock()
        self._pending: list[can.Message] = []
        self._scheduled = False
        self._fd: int | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Start reading."""
        try:
            fd = self._bus.fileno()
        except NotImplementedError:
            fd = -1
        if fd >= 0:
            self._fd = fd
            self._loop.add_reader(fd, self._readable)
        else:
            self._thread = threading.Thread(target=self._run, name="can-rx", daemon=True)
            self._thread.start()

    def stop(self, *, join: bool = False) -> None:
        """Stop reading; the thread, if any, ends within its receive timeout (``join``: wait)."""
        self._stopped.set()
        if self._fd is not None:
            with contextlib.suppress(Exception):
                self._loop.remove_reader(self._fd)
            self._fd = None
        if join and self._thread is not None:
            self._thread.join(timeout=1.0)

    def _readable(self) -> None:
        try:
            for _ in range(_DRAIN):
                msg = self._bus.recv(0)
                if msg is None:
                    return
                self._on_frame(msg)
        except (can.CanError, OSError, ValueError) as err:
            self.stop()
            self._on_error(err)

    def _run(self) -> None:
        # Frames go to the loop in batches: one callback for whatever arrived since the last
        # one ran, not one per frame (a busy bus would otherwise flood the loop's queue).
        while not self._stopped.is_set():
            try:
                msg = self._bus.recv(0.1)
            except Exception as err:  # any failure of the bus ends the reader
                if not self._stopped.is_set():
                    with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
                        self._loop.call_soon_threadsafe(self._on_error, err)
                return
            if msg is None or self._stopped.is_set():
                continue
            with self._lock:
                self._pending.append(msg)
                schedule = not self._scheduled
                self._scheduled = True
            if schedule:
                try:
                    self._loop.call_soon_threadsafe(self._deliver)
                except RuntimeError:  # the loop closed
                    return

    def _deliver(self) -> None:
        with self._lock:
            frames, self._pending = self._pending, []
            self._scheduled = False
        for frame in frames:
            if self._stopped.is_set():
                return
            self._on_frame(frame)
