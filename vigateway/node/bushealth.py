"""Error frames and the controller's state: counted by class, judged against thresholds.

SocketCAN reports the controller's trouble as error frames (``linux/can/error.h``): the error
class in the id bits, details in the data bytes (byte 1: controller state). python-can delivers
them with ``is_error_frame`` set and the class bits as the arbitration id.

Critical, for the gateway (a safe stop, then an explicit engage once it clears):

- **bus-off**: the controller left the bus; clears when it restarted (``CAN_ERR_RESTARTED``,
  systemd-networkd's ``RestartSec=``) or reports error-active again;
- **error-passive** for longer than ``error_passive_limit_ms`` (the controller still sends, but
  every error counter is high: the bus is failing);
- more than ``error_frames_per_s`` error frames within one second.

Pure: time comes in as ``now_ns``.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass

from vigateway.messages import NS_PER_MS

# Error classes (can_id bits) and controller states (data[1]), from linux/can/error.h.
CLASSES = {
    0x001: "tx_timeout",
    0x002: "lost_arbitration",
    0x004: "controller",
    0x008: "protocol",
    0x010: "transceiver",
    0x020: "no_ack",
    0x040: "bus_off",
    0x080: "bus_error",
    0x100: "restarted",
    0x200: "counters",
}
ERR_CRTL = 0x004
ERR_BUSOFF = 0x040
ERR_RESTARTED = 0x100
CRTL_RX_WARNING, CRTL_TX_WARNING = 0x04, 0x08
CRTL_RX_PASSIVE, CRTL_TX_PASSIVE = 0x10, 0x20
CRTL_ACTIVE = 0x40


def error_classes(frame_id: int) -> list[str]:
    """The error classes an error frame's id carries."""
    return [name for bit, name in CLASSES.items() if frame_id & bit] or ["unspecified"]


@dataclass(frozen=True, slots=True)
class BusHealthConfig:
    """The thresholds."""

    error_passive_limit_ms: float = 1000
    error_frames_per_s: int = 100


class BusHealth:
    """Tracks the controller's state from error frames."""

    def __init__(self, config: BusHealthConfig) -> None:
        self.config = config
        self.counts: Counter[str] = Counter()
        self.bus_off = False
        self.passive_since_ns: int | None = None
        self._recent: deque[int] = deque(maxlen=config.error_frames_per_s + 1)
        self.recoveries = 0
        """Bus-off episodes the controller recovered from."""

    def on_error_frame(self, frame_id: int, data: bytes, now_ns: int) -> None:
        """One error frame."""
        self.counts["error_frames"] += 1
        for name in error_classes(frame_id):
            self.counts[f"error_{name}"] += 1
        self._recent.append(now_ns)
        state = data[1] if len(data) > 1 and frame_id & ERR_CRTL else 0
        if frame_id & ERR_BUSOFF:
            self.bus_off = True
        if state & (CRTL_RX_PASSIVE | CRTL_TX_PASSIVE) and self.passive_since_ns is None:
            self.passive_since_ns = now_ns
        if frame_id & ERR_RESTARTED or state & CRTL_ACTIVE:
            if self.bus_off:
                self.recoveries += 1
            self.bus_off = False
            self.passive_since_ns = None

    def critical(self, now_ns: int) -> str | None:
        """What is critical about the bus now, or None."""
        if self.bus_off:
            return "bus_off"
        since = self.passive_since_ns
        if since is not None and now_ns - since > self.config.error_passive_limit_ms * NS_PER_MS:
            return "error_passive"
        recent = self._recent
        if len(recent) > self.config.error_frames_per_s and now_ns - recent[0] < 1_000_000_000:
            return "error_rate"
        return None

    def state(self, now_ns: int) -> str:
        """``ok``, ``error_passive`` (within its limit) or the critical condition."""
        critical = self.critical(now_ns)
        if critical is not None:
            return critical
        return "error_passive" if self.passive_since_ns is not None else "ok"
