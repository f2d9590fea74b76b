"""The watchdog: the supervisor's inputs each tick, the phase's news, and systemd's watchdog.

Ticks come from three places: the TX cycle (before each frame), the timer at each command's
expiry, and this loop every ``HOUSEKEEPING_S`` (READY, the status, the summaries; a tick between
the frames of a slow cycle). Every wake of the loop costs the vehicle PC's CPU, so this one is
not frequent: the cycle's own tick finds a change within a cycle. A change of phase is logged,
published and put in systemd's status line; the first stop frame goes out at once. systemd's
watchdog is pinged by the TX cycle running (a critical fault is the gateway's own to handle,
with the safe stop and the bus reopen); READY once the vehicle's first report arrived.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable

import structlog

from vigateway.node.busguard import BusGuard
from vigateway.node.reporting import Reporter
from vigateway.node.sdnotify import SdNotify
from vigateway.node.tx import TxSchedule
from vigateway.platforms.interface import PlatformInterface
from vigateway.safety.supervisor import Motion, Phase, StopReason, Supervisor

_STATUS_EVERY_NS = 1_000_000_000
HOUSEKEEPING_S = 0.05
"""How often the loop below wakes."""


class Watchdog:
    """Feeds the supervisor and tells everyone what it decided."""

    def __init__(  # noqa: PLR0913 (what it watches, by keyword)
        self,
        *,
        supervisor: Supervisor,
        platform: PlatformInterface,
        guard: BusGuard,
        reporter: Reporter,
        schedule: TxSchedule,
        notify: SdNotify,
        clock: Callable[[], int],
        motion: Callable[[], Motion],
        latched: Callable[[int], frozenset[StopReason]] = lambda _now_ns: frozenset(),
    ) -> None:
        self.supervisor = supervisor
        self.platform = platform
        self.guard = guard
        self.reporter = reporter
        self.schedule = schedule
        self.notify = notify
        self.clock = clock
        self.motion = motion
        self.latched = latched
        """What holds the car stopped until a clear (the emergency latch), at a time."""
        self._held: frozenset[StopReason] = frozenset()
        self.keep: Callable[[frozenset[StopReason]], None] = lambda _held: None
        """Told what the latch holds each time it changes (it is kept across restarts)."""
        self.log = structlog.get_logger("vigateway")
        self.phase = Phase.WAITING
        """The phase acted on (the supervisor's, as of the last tick)."""
        self._ready = False
        self._pinged_ns: int | None = None
        self.implausible: frozenset[StopReason] = frozenset()
        """What the plausibility monitor finds now (set by the node core each TX cycle)."""

    def tick(self, now_ns: int) -> Phase:
        """The state of things to the supervisor; the phase to act on."""
        platform, s = self.platform, self.supervisor
        stale = platform.stale_reports(now_ns)
        held = self.latched(now_ns)
        for cause in sorted(held - self._held):
            self.log.error("emergency_held", cause=str(cause), action="safe stop until cleared")
        if held != self._held:
            self.keep(held)
        self._held = held
        phase = s.tick(
            now_ns,
            self.motion(),
            stale_reports=bool(stale),
            reports_seen=platform.odometry is not None,
            bus_ok=self.guard.ok(now_ns),
            foreign_sender=self.guard.foreign(now_ns),
            vehicle_fault=bool(platform.vehicle_faults()),
            held=self.implausible | held,
        )
        if phase is not self.phase:
            level = self.log.warning if phase in (Phase.STOPPING, Phase.HOLDING) else self.log.info
            level(
                "phase",
                phase=str(phase),
                was=str(self.phase),
                reason=str(s.reason) if s.reason else None,
                critical=sorted(s.critical),
                stale=list(stale),
            )
            self.phase = phase
            if phase is Phase.STOPPING:
                self.schedule.prompt()  # the first stop frame goes out now, not at the next cycle
            self.reporter.publish_status()
            self.notify.status(self.reporter.status_line())
        return phase

    def tx_ran(self, now_ns: int) -> None:
        """A TX cycle ran: what systemd's watchdog watches."""
        interval_s = self.notify.watchdog_interval_s
        if interval_s is None:
            return
        if self._pinged_ns is None or now_ns - self._pinged_ns >= interval_s * 1e9:
            self._pinged_ns = now_ns
            self.notify.watchdog()

    async def run(
        self, shutdown: asyncio.Event, summary_interval_s: float, period_s: float = HOUSEKEEPING_S
    ) -> None:
        """Tick every ``period_s`` until ``shutdown``; READY, status and summaries on the way."""
        summary_ns = round(summary_interval_s * 1e9)
        last_summary = last_status = self.clock()
        while not shutdown.is_set():
            now_ns = self.clock()
            self.tick(now_ns)
            if not self._ready and self.platform.odometry is not None:
                self._ready = True
                self.notify.ready(self.reporter.status_line())
                self.log.info("ready", platform=type(self.platform).name)
            if now_ns - last_status >= _STATUS_EVERY_NS:
                last_status = now_ns
                self.reporter.publish_status()
            if now_ns - last_summary >= summary_ns:
                self.reporter.summary(now_ns - last_summary)
                last_summary = now_ns
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(shutdown.wait(), period_s)
