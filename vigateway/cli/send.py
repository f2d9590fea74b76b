"""``vigateway send``: a stand-in stack that sends commands at a rate and prints the replies.

Either a steady command from the options (``--speed``, ``--accel``, ``--steer``, as an Ackermann
command, or ``--kind`` another), or a script of JSON lines, one message per line, each with its
``type`` (control commands without ``stamp_ns`` are stamped when sent). Replies (errors, safety
reports; with ``--subscribe`` every report and status) are printed as JSON lines.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from pathlib import Path
from typing import TextIO

import msgspec

from vigateway.cli.options import port_number, positive_number
from vigateway.errors import ConfigError, RefusalError
from vigateway.link import protocol
from vigateway.link.auth import load_key
from vigateway.link.client import GatewayClient

_CONTROL_TAGS = {
    "ackermann_control_command",
    "vehicle_control_command",
    "raw_control_command",
    "high_level_control_command",
}


def add_link_arguments(parser: argparse.ArgumentParser) -> None:
    """Where the gateway's command link is."""
    parser.add_argument("--host", default="127.0.0.1", help="gateway address (127.0.0.1)")
    parser.add_argument("--port", type=port_number, default=47800, help="gateway UDP port (47800)")
    parser.add_argument("--key-file", metavar="FILE", help="sign every datagram with this key")


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``send``."""
    parser = subparsers.add_parser("send", help="send commands to a running gateway")
    add_link_arguments(parser)
    parser.add_argument(
        "--rate", type=positive_number, default=50.0, help="messages per second (50)"
    )
    parser.add_argument(
        "--duration", type=positive_number, default=5.0, help="seconds to send for (5)"
    )
    parser.add_argument("--script", metavar="JSONL", help="send these messages, in a loop")
    parser.add_argument("--speed", type=float, default=0.0, help="m/s")
    parser.add_argument("--accel", type=float, default=0.0, help="m/s2")
    parser.add_argument("--steer", type=float, default=0.0, help="tire angle, rad")
    parser.add_argument("--engage", action="store_true", help="ask to engage first")
    parser.add_argument("--gear", choices=["drive", "reverse", "park", "neutral", "low"])
    parser.add_argument("--disengage", action="store_true", help="ask to disengage at the end")
    parser.add_argument("--subscribe", action="store_true", help="print every report too")
    parser.set_defaults(func=_run)


def load_script(path: str) -> list[dict[str, object]]:
    """The messages of a JSON-lines script; a bad line is an error naming its number."""
    out = []
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as err:
        raise ConfigError(f"cannot read: {err.strerror or err}", path=path) from err
    for number, line in enumerate(lines, 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            message = protocol.decode(line.encode())
        except RefusalError as err:
            raise ConfigError(err.reason, path=path, key=f"line {number}") from err
        obj = msgspec.to_builtins(message)
        assert isinstance(obj, dict)  # noqa: S101 (a struct encodes to a dict)
        out.append(obj)
    if not out:
        raise ConfigError("no messages", path=path)
    return out


def _steady(args: argparse.Namespace) -> list[dict[str, object]]:
    return [
        {
            "type": "ackermann_control_command",
            "lateral": {"steering_tire_angle": args.steer},
            "longitudinal": {"speed": args.speed, "acceleration": args.accel},
        }
    ]


async def send(args: argparse.Namespace, out: TextIO | None = None) -> int:
    """Send as the options say; print the replies."""
    stream = out if out is not None else sys.stdout
    messages = load_script(args.script) if args.script else _steady(args)
    key = load_key(args.key_file) if args.key_file else None
    client = await GatewayClient.connect(args.host, args.port, key=key)
    try:
        await client.subscribe()  # the safety reports come to subscribers
        if args.engage:
            client.engage()
        if args.gear:
            gear = {"drive": 1, "reverse": 2, "park": 3, "low": 4, "neutral": 5}[args.gear]
            client.send_dict({"type": "vehicle_state_command", "gear": gear})
        end = time.monotonic() + args.duration
        i = 0
        while time.monotonic() < end:
            message = dict(messages[i % len(messages)])
            if message.get("type") in _CONTROL_TAGS and not message.get("stamp_ns"):
                message["stamp_ns"] = time.monotonic_ns()
            client.send_dict(message)
            i += 1
            for reply in client.drain():
                if args.subscribe or reply.get("type") in ("error", "safety_report"):
                    stream.write(json.dumps(reply) + "\n")
            await asyncio.sleep(1 / args.rate)
        if args.disengage:
            client.disengage()
        await asyncio.sleep(0.1)
        for reply in client.drain():
            if args.subscribe or reply.get("type") in ("error", "safety_report"):
                stream.write(json.dumps(reply) + "\n")
    finally:
        client.close()
    return 0


def _run(args: argparse.Namespace) -> int:
    return asyncio.run(send(args))
