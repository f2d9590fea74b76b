"""The emergency stop that holds: raised by a request or a silent heartbeat, ended by a clear.

Two ways in: the stack or an operator asks (:meth:`EmergencyLatch.request`: a link message, the
ROS 2 ``emergency_cmd``), or the external heartbeat falls silent (when one is configured, every
``heartbeat_timeout_ms`` at least, from the start: a gateway whose watcher never showed up does
not drive). Either latches: the end of the request, the heartbeat coming back, fresh commands or
an engage change nothing. One way out: :meth:`EmergencyLatch.clear`, refused while the request
still stands or the heartbeat is still silent. Pure: time comes in as ``now_ns``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from vigateway.safety.supervisor import StopReason

_NS_PER_MS = 1_000_000


@dataclass(frozen=True, slots=True)
class EmergencyConfig:
    """``heartbeat_timeout_ms``: silence on the heartbeat this long is an emergency (None: off)."""

    heartbeat_timeout_ms: float | None = None

    def __post_init__(self) -> None:
        t = self.heartbeat_timeout_ms
        if t is not None and not (isinstance(t, int | float) and 0 < t < float("inf")):
            msg = f"EmergencyConfig.heartbeat_timeout_ms must be finite and > 0, got {t!r}"
            raise ValueError(msg)


class ClearRefused(StrEnum):
    """Why a clear was refused."""

    STILL_ASKED = "the emergency request still stands"
    HEARTBEAT_SILENT = "the emergency heartbeat is silent"


class EmergencyLatch:
    """What holds the car stopped until an explicit clear."""

    def __init__(self, config: EmergencyConfig, start_ns: int) -> None:
        self._timeout_ns = (
            None
            if config.heartbeat_timeout_ms is None
            else round(config.heartbeat_timeout_ms * _NS_PER_MS)
        )
        self._heard_ns = start_ns
        self._asked = False
        self._latched: set[StopReason] = set()

    @property
    def asked(self) -> bool:
        """Whether the request stands now."""
        return self._asked

    def request(self, on: bool) -> bool:
        """The request begins (``on``) or ends; whether this began a new one."""
        began = on and not self._asked
        self._asked = on
        if on:
            self._latched.add(StopReason.EMERGENCY)
        return began

    def heartbeat(self, now_ns: int) -> None:
        """The watcher is alive (a later time than any before; an earlier one changes nothing)."""
        self._heard_ns = max(self._heard_ns, now_ns)

    def silent(self, now_ns: int) -> bool:
        """Whether the heartbeat (if one is configured) is past its timeout at ``now_ns``."""
        return self._timeout_ns is not None and now_ns - self._heard_ns > self._timeout_ns

    def latched(self, now_ns: int) -> frozenset[StopReason]:
        """What holds the car now (a silence at ``now_ns`` latches first)."""
        if self.silent(now_ns):
            self._latched.add(StopReason.HEARTBEAT_LOST)
        return frozenset(self._latched)

    def clear(self, now_ns: int) -> ClearRefused | None:
        """The explicit clear: everything latched ends, or why not (nothing is then cleared)."""
        if self._asked:
            return ClearRefused.STILL_ASKED
        if self.silent(now_ns):
            return ClearRefused.HEARTBEAT_SILENT
        self._latched.clear()
        return None
