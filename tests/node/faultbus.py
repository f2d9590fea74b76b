"""A fault-injecting python-can bus: a real virtual bus whose sends and receives fail on demand.

The failures are the ones SocketCAN gives: ``ENOBUFS`` (the TX queue is full), ``ENETDOWN``
(the interface went down: sends and receives fail, opening it again fails until it is up).
"""

from __future__ import annotations

import errno
import os
from collections.abc import Callable
from dataclasses import dataclass

import can

from vigateway.bus import BusSettings
from vigateway.errors import BusError


@dataclass
class BusFaults:
    """What the interface does now; shared by every bus opened on it."""

    refuse_sends: int = 0
    """The next this many sends fail with ENOBUFS."""
    refuse_all: bool = False
    """Every send fails with ENOBUFS (a controller that cannot get a frame out)."""
    down: bool = False
    """The interface is down: sends, receives and opening fail with ENETDOWN."""
    opened: int = 0


def _error(op: str, code: int) -> can.CanOperationError:
    return can.CanOperationError(f"Failed to {op}: {os.strerror(code)}", code)


class FaultyBus(can.BusABC):
    """A virtual bus on ``channel`` with the faults of ``faults``."""

    def __init__(self, channel: str, faults: BusFaults, inner: can.BusABC | None = None) -> None:
        self._inner = inner or can.Bus(interface="virtual", channel=channel)
        self.faults = faults
        self.channel_info = f"faulty {self._inner.channel_info}"
        super().__init__(channel=channel)

    def fileno(self) -> int:
        return self._inner.fileno()  # the loop reads it, when the inner bus can be read so

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        f = self.faults
        if f.down:
            raise _error("transmit", errno.ENETDOWN)
        if f.refuse_all or f.refuse_sends > 0:
            f.refuse_sends = max(0, f.refuse_sends - 1)
            raise _error("transmit", errno.ENOBUFS)
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.faults.down:
            raise _error("receive", errno.ENETDOWN)
        return self._inner.recv(timeout), False

    def shutdown(self) -> None:
        self._inner.shutdown()
        super().shutdown()


def opener(
    faults: BusFaults, inner: Callable[[str], can.BusABC] | None = None
) -> Callable[[BusSettings], can.BusABC]:
    """``open_bus`` for the rig: a faulty bus, or BusError while the interface is down.

    ``inner`` opens the bus it wraps on a channel (python-can's virtual bus by default).
    """

    def open_bus(settings: BusSettings) -> can.BusABC:
        channel = settings.channel
        if faults.down:
            msg = f"cannot open socketcan bus {channel!r}: [Errno 19] No such device"
            raise BusError(msg)
        faults.opened += 1
        return FaultyBus(channel, faults, inner(channel) if inner is not None else None)

    return open_bus
