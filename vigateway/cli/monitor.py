"""``vigateway monitor``: a live view of what a running gateway reports.

On a terminal the view refreshes in place: the phase and why, stale reports in bold red,
odometry, the vehicle's state by name (``gear DRIVE``, ``blinker HAZARD``), the platform's
extras, and the safety reports by kind with a count and the last values. Otherwise every report
is printed as a JSON line, and no answer within ``--timeout`` is an error.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from enum import IntEnum
from typing import Any, TextIO

from vigateway.cli.options import positive_number
from vigateway.cli.send import add_link_arguments, no_answer
from vigateway.link.auth import load_key
from vigateway.link.client import GatewayClient
from vigateway.messages import Blinker, Gear, Headlight, ReportedMode, Wiper
from vigateway.safety.supervisor import StopReason

REASONS = {
    StopReason.STALE_COMMANDS: "the stack fell silent",
    StopReason.STALE_VEHICLE: "the vehicle's reports are late",
    StopReason.BUS_ERROR: "the bus fails",
    StopReason.FOREIGN_SENDER: "another node sends our command ids",
    StopReason.VEHICLE_FAULT: "a vehicle fault or a driver override",
    StopReason.EMERGENCY: "an emergency stop was asked for (held until cleared)",
    StopReason.HEARTBEAT_LOST: "the emergency heartbeat fell silent (held until cleared)",
    StopReason.ACTUATOR_UNRESPONSIVE: "the vehicle does not accelerate as asked",
    StopReason.BRAKE_UNRESPONSIVE: "the vehicle does not slow down as asked",
    StopReason.STEERING_UNRESPONSIVE: "the steering does not follow",
    StopReason.IMPLAUSIBLE_REPORT: "the vehicle reports a speed no car can reach so fast",
    StopReason.SPEED_MISMATCH: "the vehicle's speed and its wheels' disagree",
    StopReason.VIOLATION: "a safety violation",
    StopReason.DISENGAGE_REQUEST: "the stack asked to disengage while moving",
    StopReason.SHUTDOWN: "the gateway is shutting down",
    StopReason.GATEWAY_ERROR: "a task of the gateway failed",
}
"""Why the car is being stopped, in words."""
_NAMES: dict[str, type[IntEnum]] = {
    "gear": Gear,
    "blinker": Blinker,
    "headlight": Headlight,
    "wiper": Wiper,
    "mode": ReportedMode,
}
_MAX_REPORT_KINDS = 8
"""Kinds of safety report shown (the most recent)."""
_BOLD_RED, _PLAIN = "\x1b[1;31m", "\x1b[0m"


def add_subparser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
    parents: list[argparse.ArgumentParser],
) -> None:
    """Register ``monitor``."""
    parser = subparsers.add_parser(
        "monitor",
        help="watch a running gateway",
        description="A live view on a terminal; JSON lines otherwise. Exit 1 if no gateway "
        "answers within --timeout (not on a terminal: a terminal keeps waiting).",
        parents=parents,
    )
    add_link_arguments(parser)
    parser.add_argument("--duration", type=positive_number, help="stop after S seconds")
    parser.add_argument(
        "--timeout",
        type=positive_number,
        default=3.0,
        help="not on a terminal: give up if no gateway answered within S seconds (3)",
    )
    parser.set_defaults(func=_run, on_interrupt="stopped watching")


def name(field: str, value: object) -> str:
    """A reported enum value by its name (an unknown one as its number)."""
    enum = _NAMES.get(field)
    if enum is None or not isinstance(value, int) or isinstance(value, bool):
        return str(value)
    try:
        return enum(value).name
    except ValueError:
        return f"{value}?"


class SafetyReports:
    """The safety reports seen, by kind and field: how many, and the last values."""

    def __init__(self) -> None:
        self.kinds: dict[tuple[str, str], tuple[int, dict[str, Any]]] = {}

    def add(self, report: dict[str, Any]) -> None:
        """One more report (the oldest kind is forgotten past the table's size)."""
        key = (str(report.get("report")), str(report.get("field")))
        count = self.kinds.pop(key, (0, report))[0]
        self.kinds[key] = (count + 1, report)  # the most recent last
        while len(self.kinds) > _MAX_REPORT_KINDS:
            del self.kinds[next(iter(self.kinds))]

    def lines(self) -> list[str]:
        """One line per kind, the most recent first."""
        return [
            f"  {count:5d}x {kind} {field}: {last['requested']} -> {last['applied']}"
            for (kind, field), (count, last) in reversed(self.kinds.items())
        ]


def _status_line(status: dict[str, Any], *, color: bool) -> str:
    line = f"{status['phase']}, {'engaged' if status['engaged'] else 'disengaged'}"
    reason = status.get("reason")
    if reason:
        line += f": {REASONS.get(reason, reason)}"
    critical = status.get("critical") or []
    if critical:
        line += f"  critical {', '.join(critical)}"
    stale = status.get("stale_reports") or []
    if stale:
        text = f"STALE {', '.join(stale)}"
        line += f"  {_BOLD_RED}{text}{_PLAIN}" if color else f"  {text}"
    return line


def render(
    latest: dict[str, dict[str, Any]], reports: SafetyReports, *, color: bool = False
) -> str:
    """The screen: one block per kind of report (``color``: stale reports in bold red)."""
    lines = []
    status = latest.get("status")
    if status:
        lines.append(_status_line(status, color=color))
    odom = latest.get("vehicle_odometry")
    if odom:
        lines.append(
            f"speed {odom['velocity_mps']:7.2f} m/s  steer {odom['front_wheel_angle_rad']:+.3f} rad"
        )
    state = latest.get("vehicle_state_report")
    if state:
        shown = ("gear", "blinker", "headlight", "wiper", "mode")
        lines.append(
            "  ".join(f"{f} {name(f, state.get(f))}" for f in shown) + f"  fuel {state['fuel']}%"
        )
    extras = latest.get("platform_report")
    if extras:
        faults = [k for k, v in extras["faults"].items() if v]
        lines.append(
            f"dbw engaged {extras['dbw_engaged']}  override {extras['driver_override']}  "
            f"faults {','.join(faults) or '-'}"
        )
    if reports.kinds:
        lines.append("safety reports (count, last values):")
        lines.extend(reports.lines())
    return "\n".join(lines) or "waiting for the gateway ..."


async def monitor(  # noqa: PLR0913 (the link, the view's bounds, where it goes)
    host: str,
    port: int,
    duration: float | None,
    out: TextIO,
    key: bytes | None = None,
    *,
    timeout: float = 3.0,
    err: TextIO | None = None,
) -> int:
    """Subscribe and show what comes; 1 if nothing came within ``timeout`` (not on a tty)."""
    client = await GatewayClient.connect(host, port, key=key)
    await client.subscribe()
    latest: dict[str, dict[str, Any]] = {}
    reports = SafetyReports()
    tty = out.isatty()
    loop = asyncio.get_running_loop()
    start = loop.time()
    end = None if duration is None else start + duration
    try:
        while end is None or loop.time() < end:
            for message in client.drain():
                kind = str(message.get("type"))
                if kind == "safety_report":
                    reports.add(message)
                latest[kind] = message
                if not tty:
                    out.write(json.dumps(message) + "\n")
            if tty:
                out.write("\x1b[H\x1b[2J" + render(latest, reports, color=True) + "\n")
            elif not latest and loop.time() - start >= timeout:
                errors = err if err is not None else sys.stderr
                errors.write(no_answer(host, port, timeout))
                return 1
            out.flush()
            await asyncio.sleep(0.2)
    finally:
        client.close()
    return 0


def _run(args: argparse.Namespace) -> int:
    key = load_key(args.key_file) if args.key_file else None
    return asyncio.run(
        monitor(args.host, args.port, args.duration, sys.stdout, key, timeout=args.timeout)
    )
