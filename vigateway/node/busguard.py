"""The bus's keeper: its reader, its reopening, failed cycles and another sender of our ids.

``bus.failed_cycles_critical`` failed TX cycles in a row, a receive failure, the interface gone,
bus-off, error-passive or a storm of error frames (:mod:`vigateway.node.bushealth`) make the bus
not OK (a critical stop). So does a frame with one of the gateway's own command ids that it did
not send, for ``watchdog.foreign_sender_hold_ms``. When the interface goes away the bus is
reopened with a doubling backoff while the TX cycle goes on; after a reopen or a recovery from
bus-off ``on_recovered`` is told (the vehicle may have dropped out of by-wire).
"""

from __future__ import annotations

import asyncio
from collections import Counter
from collections.abc import Callable

import can
import structlog

from vigateway.bus import BusReader, ManagedBus
from vigateway.config import Config
from vigateway.errors import BusError
from vigateway.messages import NS_PER_MS
from vigateway.node.bushealth import BusHealth, BusHealthConfig

_MAX_FOREIGN_IDS = 16
"""Foreign ids remembered for the start-up refusal's message (a flood of ids stays bounded)."""


class BusGuard:
    """Watches over the gateway's bus; the gateway asks it whether the bus is OK."""

    def __init__(  # noqa: PLR0913 (the parts it watches, by keyword)
        self,
        bus: ManagedBus,
        config: Config,
        *,
        counts: Counter[str],
        clock: Callable[[], int],
        on_frame: Callable[[can.Message], None],
        on_recovered: Callable[[str], None],
    ) -> None:
        self.bus = bus
        self.config = config
        self.counts = counts
        self.clock = clock
        self.log = structlog.get_logger("vigateway")
        b = config.bus
        self.health = BusHealth(BusHealthConfig(b.error_passive_limit_ms, b.error_frames_per_s))
        self.foreign_ids: set[int] = set()
        self.sending = False
        """Set once the start-up listening passed and the gateway drives the bus."""
        self._on_frame = on_frame
        self._on_recovered = on_recovered
        self._cycles_ok = True
        self.failed_cycles = 0
        self._rx_error: Exception | None = None
        self._reader: BusReader | None = None
        self._reopen_at_ns = 0
        self._reopen_backoff_ns = 0
        self._foreign_ns: int | None = None

    # --- the reader ---------------------------------------------------------------------------

    @property
    def reading(self) -> bool:
        """Whether a reader is on the bus."""
        return self._reader is not None

    def start_reader(self, loop: asyncio.AbstractEventLoop) -> None:
        """Read the bus on ``loop``."""
        self._rx_error = None
        self._reader = BusReader(self.bus.bus, loop, self._on_frame, self.on_rx_error)
        self._reader.start()

    def stop_reader(self, *, join: bool = False) -> None:
        """Stop reading (``join``: wait for the reader's thread, if it has one)."""
        if self._reader is not None:
            self._reader.stop(join=join)
            self._reader = None

    def on_rx_error(self, exc: Exception) -> None:
        """The bus failed while receiving: the reader ended, the bus must be reopened."""
        self._rx_error = exc
        self.counts["rx_error"] += 1
        self.bus.mark_gone()

    # --- what it judges ------------------------------------------------------------------------

    def cycle(self, *, failed: bool) -> None:
        """A TX cycle's outcome: too many failed in a row make the bus not OK."""
        self.failed_cycles = self.failed_cycles + 1 if failed else 0
        self._cycles_ok = self.failed_cycles < self.config.bus.failed_cycles_critical

    def ok(self, now_ns: int) -> bool:
        """Whether the bus carries the gateway's frames (no critical bus condition)."""
        return self._cycles_ok and not self.bus.gone and self.health.critical(now_ns) is None

    def error_frame(self, frame: can.Message, now_ns: int) -> None:
        """An error frame: the controller's state, and a recovery from bus-off."""
        recoveries = self.health.recoveries
        self.health.on_error_frame(frame.arbitration_id, bytes(frame.data), now_ns)
        if self.health.recoveries > recoveries:
            self._on_recovered("bus_off_recovered")

    def foreign_frame(self, frame: can.Message, now_ns: int) -> None:
        """A frame with one of our command ids that we did not send."""
        if len(self.foreign_ids) < _MAX_FOREIGN_IDS:
            self.foreign_ids.add(frame.arbitration_id)
        if not self.foreign(now_ns):
            # Before the gateway's first frame this is the start-up listening: nothing to stop.
            action = "safe stop" if self.sending else "not starting: another node drives it"
            self.log.error("foreign_sender", id=f"0x{frame.arbitration_id:X}", action=action)
        self._foreign_ns = now_ns

    def foreign(self, now_ns: int) -> bool:
        """Another node sent one of our command ids within ``foreign_sender_hold_ms``."""
        last = self._foreign_ns
        hold_ns = self.config.watchdog.foreign_sender_hold_ms * NS_PER_MS
        return last is not None and now_ns - last <= hold_ns

    def heard_foreign(self) -> bool:
        """Whether any frame of another sender of our ids was seen (start-up listening)."""
        return self._foreign_ns is not None

    def state(self, now_ns: int) -> str:
        """The bus in a word, for the status."""
        if self.bus.gone:
            return "gone"
        if self.failed_cycles:
            return "send_failing"
        return self.health.state(now_ns)

    # --- reopening ----------------------------------------------------------------------------

    def after_cycle(self, loop: asyncio.AbstractEventLoop) -> None:
        """Past each TX cycle: reopen the bus if its interface went away."""
        if self.bus.gone:
            self._try_reopen(loop)

    def _try_reopen(self, loop: asyncio.AbstractEventLoop) -> None:
        """The first attempt after ``reopen_backoff_ms``, then doubling up to the maximum."""
        now_ns = self.clock()
        b = self.config.bus
        if self._reopen_backoff_ns == 0:
            self._reopen_backoff_ns = round(b.reopen_backoff_ms * NS_PER_MS)
            self._reopen_at_ns = now_ns + self._reopen_backoff_ns
            why = str(self._rx_error) if self._rx_error is not None else None
            self.log.error("bus_gone", channel=str(self.bus.bus.channel_info), error=why)
            return
        if now_ns < self._reopen_at_ns:
            return
        self.stop_reader()
        try:
            self.bus.reopen()
        except BusError as err:
            self.counts["bus_reopen_failed"] += 1
            limit_ns = round(b.reopen_backoff_max_ms * NS_PER_MS)
            self._reopen_backoff_ns = min(2 * self._reopen_backoff_ns, limit_ns)
            self._reopen_at_ns = now_ns + self._reopen_backoff_ns
            self.log.warning(
                "bus_reopen_failed", error=str(err), retry_in_ms=self._reopen_backoff_ns / 1e6
            )
            return
        self._reopen_backoff_ns = 0
        self.failed_cycles = 0
        self._cycles_ok = True
        self.start_reader(loop)
        self._on_recovered("bus_reopened")
