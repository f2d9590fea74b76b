"""The gateway's status as diagnostics: one status per concern, in ROS 2's levels.

What ``diagnostic_msgs/DiagnosticArray`` carries on ``/diagnostics`` (the ROS 2 link writes it
with every status: once a second and at each change of phase), built here from the status dict
the UDP link sends, so that both say the same. Concerns: the command link, the bus, the
vehicle's reports, plausibility, the watchdog, the DBW system, the emergency stop.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum

from vigateway.safety.plausibility import Implausible
from vigateway.safety.supervisor import StopReason


class Level(IntEnum):
    """``diagnostic_msgs/DiagnosticStatus``'s levels."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


@dataclass(frozen=True, slots=True)
class Diagnostic:
    """One concern's state."""

    level: Level
    name: str
    message: str
    values: tuple[tuple[str, str], ...] = ()


PREFIX = "vigateway: "
"""Before each concern's name, as ROS nodes name theirs (``node: concern``)."""
_EMERGENCY = frozenset({StopReason.EMERGENCY, StopReason.HEARTBEAT_LOST})
_PLAUSIBILITY = frozenset(StopReason(f) for f in Implausible)


def diagnostics(status: Mapping[str, object]) -> list[Diagnostic]:
    """The diagnostics of one status (:meth:`vigateway.node.reporting.Reporter.status`)."""
    phase, reason = str(status.get("phase")), status.get("reason")
    critical = {str(c) for c in _strings(status.get("critical"))}
    stale = _strings(status.get("stale_reports"))
    stopped = phase in ("stopping", "holding")
    out = [
        _link(phase, reason, stopped),
        _bus(str(status.get("bus")), critical),
        _reports(stale, critical),
        _one("plausibility", critical & _PLAUSIBILITY, "the vehicle does as asked", Level.ERROR),
        _watchdog(phase, reason, stopped),
        _dbw(bool(status.get("engaged")), critical),
        _one("emergency stop", critical & _EMERGENCY, "none held", Level.ERROR, " (until cleared)"),
    ]
    return [Diagnostic(d.level, PREFIX + d.name, d.message, d.values) for d in out]


def _strings(value: object) -> list[str]:
    return [str(v) for v in value] if isinstance(value, Sequence | set | frozenset) else []


def _link(phase: str, reason: object, stopped: bool) -> Diagnostic:
    if stopped and reason == StopReason.STALE_COMMANDS:
        return Diagnostic(Level.ERROR, "command link", "the stack's commands went stale")
    if phase == "waiting":
        return Diagnostic(Level.WARN, "command link", "no command from the stack yet")
    return Diagnostic(Level.OK, "command link", "commands fresh")


def _bus(state: str, critical: set[str]) -> Diagnostic:
    found = critical & {StopReason.BUS_ERROR, StopReason.FOREIGN_SENDER}
    if found:
        return Diagnostic(Level.ERROR, "bus", ", ".join(sorted(found)), (("state", state),))
    level = Level.OK if state == "ok" else Level.WARN
    return Diagnostic(level, "bus", state, (("state", state),))


def _reports(stale: list[str], critical: set[str]) -> Diagnostic:
    values = (("stale", ", ".join(stale)),) if stale else ()
    if StopReason.STALE_VEHICLE in critical:
        return Diagnostic(Level.STALE, "vehicle reports", "stale", values)
    if stale:
        return Diagnostic(Level.WARN, "vehicle reports", "some not heard yet", values)
    return Diagnostic(Level.OK, "vehicle reports", "fresh")


def _one(name: str, found: set[str], fine: str, level: Level, suffix: str = "") -> Diagnostic:
    if found:
        return Diagnostic(level, name, ", ".join(sorted(found)) + suffix)
    return Diagnostic(Level.OK, name, fine)


def _watchdog(phase: str, reason: object, stopped: bool) -> Diagnostic:
    values = (("phase", phase), ("reason", str(reason) if reason else ""))
    if stopped:
        return Diagnostic(Level.ERROR, "watchdog", f"{phase}: {reason}", values)
    return Diagnostic(Level.OK, "watchdog", phase, values)


def _dbw(engaged: bool, critical: set[str]) -> Diagnostic:
    if StopReason.VEHICLE_FAULT in critical:
        return Diagnostic(Level.ERROR, "dbw", "the vehicle reports a fault or a driver override")
    return Diagnostic(Level.OK, "dbw", "engaged" if engaged else "disengaged")
