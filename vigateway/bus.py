"""python-can at the edge: open a bus, send with error translation.

Everything that touches a python-can bus goes through here, so that no ``can.CanError`` or
``OSError`` reaches the runtime untranslated: they become :class:`~vigateway.errors.BusError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import can

from vigateway.errors import BusError


@dataclass(frozen=True, slots=True)
class BusSettings:
    """Which bus to open: a python-can interface (``socketcan``, ``virtual``, ...) and channel."""

    interface: str = "virtual"
    channel: str = "vigateway"
    bitrate: int | None = None
    fd: bool = False
    receive_own_messages: bool = False


def open_bus(settings: BusSettings) -> can.BusABC:
    """Open the bus, or raise BusError saying which and why."""
    kwargs: dict[str, int | bool] = {"fd": settings.fd}
    if settings.bitrate is not None:
        kwargs["bitrate"] = settings.bitrate
    if settings.receive_own_messages:
        kwargs["receive_own_messages"] = True
    try:
        return can.Bus(settings.channel, settings.interface, **kwargs)  # type: ignore[arg-type]
    except (can.CanError, OSError, ValueError, ImportError) as err:
        msg = f"cannot open {settings.interface} bus {settings.channel!r}: {err}"
        raise BusError(msg) from err


class BusSender:
    """Sends frames on a bus; a refusal is a BusError."""

    __slots__ = ("_bus", "_timeout_s")

    def __init__(self, bus: can.BusABC, timeout_s: float = 0.01) -> None:
        self._bus = bus
        self._timeout_s = timeout_s

    def __call__(self, frame: can.Message) -> None:
        """Send one frame."""
        try:
            self._bus.send(frame, timeout=self._timeout_s)
        except (can.CanError, OSError) as err:
            msg = f"send of 0x{frame.arbitration_id:X} failed: {err}"
            raise BusError(msg) from err
