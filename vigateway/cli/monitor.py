"""``vigateway monitor``: a live view of what a running gateway reports.

On a terminal the view refreshes in place (status, odometry, state, the latest safety reports);
otherwise every report is printed as a JSON line.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from collections import deque
from typing import Any, TextIO

from vigateway.cli.send import add_link_arguments
from vigateway.link.auth import load_key
from vigateway.link.client import GatewayClient


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``monitor``."""
    parser = subparsers.add_parser("monitor", help="watch a running gateway")
    add_link_arguments(parser)
    parser.add_argument("--duration", type=float, help="stop after S seconds")
    parser.set_defaults(func=_run)


def render(latest: dict[str, dict[str, Any]], reports: deque[dict[str, Any]]) -> str:
    """The screen: one block per kind of report."""
    lines = []
    status = latest.get("status")
    if status:
        lines.append(
            f"phase {status['phase']}  engaged {status['engaged']}  reason {status['reason']}  "
            f"critical {','.join(status['critical']) or '-'}  stale "
            f"{','.join(status['stale_reports']) or '-'}"
        )
    odom = latest.get("vehicle_odometry")
    if odom:
        lines.append(
            f"speed {odom['velocity_mps']:7.2f} m/s  steer {odom['front_wheel_angle_rad']:+.3f} rad"
        )
    state = latest.get("vehicle_state_report")
    if state:
        lines.append(
            "gear {gear}  blinker {blinker}  headlight {headlight}  wiper {wiper}  "
            "fuel {fuel}%  mode {mode}".format(**state)
        )
    extras = latest.get("platform_report")
    if extras:
        faults = [k for k, v in extras["faults"].items() if v]
        lines.append(
            f"dbw engaged {extras['dbw_engaged']}  override {extras['driver_override']}  "
            f"faults {','.join(faults) or '-'}"
        )
    if reports:
        lines.append("safety reports:")
        lines.extend(
            f"  {r['report']} {r['field']}: {r['requested']} -> {r['applied']}" for r in reports
        )
    return "\n".join(lines) or "waiting for the gateway ..."


async def monitor(
    host: str, port: int, duration: float | None, out: TextIO, key: bytes | None = None
) -> int:
    """Subscribe and show what comes."""
    client = await GatewayClient.connect(host, port, key=key)
    await client.subscribe()
    latest: dict[str, dict[str, Any]] = {}
    reports: deque[dict[str, Any]] = deque(maxlen=8)
    tty = out.isatty()
    end = None if duration is None else time.monotonic() + duration
    try:
        while end is None or time.monotonic() < end:
            for message in client.drain():
                kind = str(message.get("type"))
                if kind == "safety_report":
                    reports.append(message)
                latest[kind] = message
                if not tty:
                    out.write(json.dumps(message) + "\n")
            if tty:
                out.write("\x1b[H\x1b[2J" + render(latest, reports) + "\n")
            out.flush()
            await asyncio.sleep(0.2)
    finally:
        client.close()
    return 0


def _run(args: argparse.Namespace) -> int:
    try:
        key = load_key(args.key_file) if args.key_file else None
        return asyncio.run(monitor(args.host, args.port, args.duration, sys.stdout, key))
    except KeyboardInterrupt:
        return 0
