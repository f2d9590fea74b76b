"""What the gateway tells the stack and the journal: reports, findings, status and summaries.

Each new odometry and state report goes to the safety state machine (its findings too) and to
every subscriber; platform extras at most 10 times a second. The status (phase, reason, critical
conditions, engagement, the bus, every counter) goes out on each change of phase, each mode
request and once a second; the summary line to the journal every ``node.summary_interval_s``.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass

import msgspec
import structlog

from vigateway.link.server import LinkServer
from vigateway.messages import NS_PER_MS, ViFeature
from vigateway.node.busguard import BusGuard
from vigateway.node.tx import FIGURES
from vigateway.platforms.interface import PlatformInterface
from vigateway.safety import SafetyStateMachine
from vigateway.safety.envelope import Limited
from vigateway.safety.state_machine import Finding
from vigateway.safety.supervisor import Supervisor

_EXTRAS_EVERY_NS = 100 * NS_PER_MS  # 10 Hz is plenty


@dataclass(slots=True)
class _Taken:
    """The receive stamps of the reports already taken (a new stamp is a new report)."""

    odometry_ns: int | None = None
    state_ns: int | None = None
    extras_ns: int | None = None
    extras_published_ns: int = 0


class Reporter:
    """Publishes on the link what the gateway learns and decides."""

    def __init__(  # noqa: PLR0913 (what it reports on, by keyword)
        self,
        *,
        link: LinkServer,
        platform: PlatformInterface,
        sm: SafetyStateMachine,
        supervisor: Supervisor,
        guard: BusGuard,
        counts: Counter[str],
        kind: str,
        features: frozenset[ViFeature],
        clock: Callable[[], int],
    ) -> None:
        self.link = link
        self.platform = platform
        self.sm = sm
        self.supervisor = supervisor
        self.guard = guard
        self.counts = counts
        self.kind = kind
        self.features = features
        self.clock = clock
        self.log = structlog.get_logger("vigateway")
        self.latencies_ns: deque[int] = deque(maxlen=FIGURES)
        """Command arrival -> its first frame sent, the latest ones."""
        self._taken = _Taken()
        self.sinks: list[Callable[[dict[str, object]], None]] = []
        """Other links that take every report (the ROS 2 link)."""

    def publish(self, obj: dict[str, object]) -> None:
        """One report to the link's subscribers and to every other link."""
        self.link.publish(obj)
        for sink in self.sinks:
            sink(obj)

    def take_reports(self) -> None:
        """Take the platform's new reports: to the safety state machine and the subscribers."""
        p, taken = self.platform, self._taken
        odometry, state, extras = p.odometry, p.state_report, p.extras
        if odometry is not None and taken.odometry_ns != odometry.received_ns:
            taken.odometry_ns = odometry.received_ns
            self.sm.update(odometry.value, None)
            self.findings(self.sm.findings())
            self.publish({"type": "vehicle_odometry", **_builtins(odometry.value)})
        if state is not None and taken.state_ns != state.received_ns:
            taken.state_ns = state.received_ns
            self.sm.update(None, state.value)
            self.findings(self.sm.findings())
            self.publish({"type": "vehicle_state_report", **_builtins(state.value)})
        if extras is not None and taken.extras_ns != extras.received_ns:
            taken.extras_ns = extras.received_ns
            if extras.received_ns - taken.extras_published_ns >= _EXTRAS_EVERY_NS:
                taken.extras_published_ns = extras.received_ns
                self.publish(
                    {
                        "type": "platform_report",
                        "received_ns": extras.received_ns,
                        **_builtins(extras.value),
                    }
                )

    def latency(self, ns: int) -> None:
        """A command's arrival to its first frame sent."""
        self.latencies_ns.append(ns)

    def findings(self, findings: tuple[Finding, ...]) -> None:
        """Publish the safety state machine's findings (and count them)."""
        for f in findings:
            self.counts[f"report_{f.report}"] += 1
            self.publish(
                {
                    "type": "safety_report",
                    "report": str(f.report),
                    "field": f.field,
                    "requested": _plain(f.requested),
                    "applied": _plain(f.applied),
                }
            )

    def limited(self, found: tuple[Limited, ...], changed: frozenset[str] | None) -> None:
        """The dynamics envelope's limits that acted this cycle.

        Counted every cycle; published and logged only when the set of them changes (a limit
        that holds a command for a minute is one line, not 3,000).
        """
        for f in found:
            self.counts[f"envelope_{f.limit}"] += 1
        if changed is None:
            return
        self.log.info("envelope_limiting", limits=sorted(changed))
        for f in found:
            self.publish(
                {
                    "type": "safety_report",
                    "report": "envelope",
                    "limit": f.limit,
                    "field": f.field,
                    "requested": f.requested,
                    "applied": f.applied,
                }
            )

    def status(self) -> dict[str, object]:
        """What the gateway is doing, for the link and the logs."""
        now_ns = self.clock()
        s = self.supervisor
        return {
            "type": "status",
            "phase": str(s.phase),
            "reason": str(s.reason) if s.reason else None,
            "critical": sorted(str(c) for c in s.critical),
            "engaged": self.platform.engaged,
            "control_command": self.kind,
            "features": sorted(str(f) for f in self.features),
            "stale_reports": list(self.platform.stale_reports(now_ns)),
            "bus": self.guard.state(now_ns),
            "counters": {
                **self.counts,
                **self.link.counts,
                **self.platform.counters,
                **self.guard.bus.counts,
                **self.guard.health.counts,
            },
        }

    def status_line(self) -> str:
        """A short line for systemd."""
        s = self.supervisor
        engaged = "engaged" if self.platform.engaged else "disengaged"
        line = f"{s.phase}, {engaged}"
        if s.reason:
            line += f", {s.reason}"
        return line

    def publish_status(self) -> None:
        """Send the status to every subscriber."""
        self.publish(self.status())

    def summary(self, interval_ns: int) -> None:
        """The periodic summary line in the journal."""
        lat = sorted(self.latencies_ns)
        p50 = lat[len(lat) // 2] / 1e3 if lat else None
        p99 = lat[min(len(lat) - 1, int(len(lat) * 0.99))] / 1e3 if lat else None
        counts = self.counts
        self.log.info(
            "summary",
            seconds=round(interval_ns / 1e9, 1),
            phase=str(self.supervisor.phase),
            engaged=self.platform.engaged,
            accepted=self.link.counts.get("accepted", 0),
            rejected=sum(v for k, v in self.link.counts.items() if k.startswith("rejected_")),
            dropped_old=counts.get("old_data", 0) + counts.get("out_of_order", 0),
            rx_frames=counts.get("rx_frames", 0),
            tx_ok=counts.get("tx_ok", 0),
            latency_p50_us=p50,
            latency_p99_us=p99,
            subscribers=self.link.subscribers,
        )


def _plain(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, int | float | str | bool) or value is None:
        return value
    return str(value)


def _builtins(value: object) -> dict[str, object]:
    out = msgspec.to_builtins(value)
    assert isinstance(out, dict)  # noqa: S101 (a dataclass encodes to a dict)
    return out
