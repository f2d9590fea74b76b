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
from collections import Counter
from collections.abc import Callable
from typing import Any, TextIO

from vigateway.cli.options import port_number, positive_number
from vigateway.errors import ConfigError, RefusalError
from vigateway.link import protocol
from vigateway.link.auth import load_key
from vigateway.link.client import GatewayClient
from vigateway.messages import Blinker, Gear, Headlight, Wiper
from vigateway.small_files import read_small_file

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


_GEARS = {g.name.lower(): g for g in Gear if g is not Gear.NO_COMMAND}
_BLINKERS = {b.name.lower(): b for b in Blinker if b is not Blinker.NO_COMMAND}
_HEADLIGHTS = {h.name.lower(): h for h in Headlight if h is not Headlight.NO_COMMAND}
_WIPERS = {w.name.lower(): w for w in Wiper if w is not Wiper.NO_COMMAND}
_STATE_EVERY_S = 0.5
KINDS = ("ackermann", "basic", "raw", "high_level")
"""``--kind``: the control command each kind of gateway (``node.control_command``) takes."""


def add_subparser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
    parents: list[argparse.ArgumentParser],
) -> None:
    """Register ``send``."""
    parser = subparsers.add_parser(
        "send",
        help="send commands to a running gateway",
        description="A stand-in stack: a steady command (or a script) at a rate; replies as "
        "JSON lines on stdout, a summary on stderr. Exit 1 if no gateway answered or it "
        "accepted nothing.",
        parents=parents,
    )
    add_link_arguments(parser)
    parser.add_argument(
        "--rate", type=positive_number, default=50.0, help="messages per second (50)"
    )
    parser.add_argument(
        "--duration", type=positive_number, default=5.0, help="seconds to send for (5)"
    )
    parser.add_argument(
        "--timeout",
        type=positive_number,
        default=2.0,
        help="give up if the gateway has not answered within S seconds (2)",
    )
    parser.add_argument("--script", metavar="JSONL", help="send these messages, in a loop")
    parser.add_argument(
        "--kind", choices=KINDS, default="ackermann", help="the steady command's kind (ackermann)"
    )
    parser.add_argument(
        "--speed", type=float, default=0.0, help="m/s (ackermann, basic, high_level)"
    )
    parser.add_argument("--accel", type=float, default=0.0, help="m/s2 (ackermann, basic)")
    parser.add_argument(
        "--steer", type=float, default=0.0, help="tire angle, rad (ackermann, basic)"
    )
    parser.add_argument("--curvature", type=float, default=0.0, help="1/m (high_level)")
    parser.add_argument("--throttle", type=int, default=0, help="raw units (raw)")
    parser.add_argument("--brake", type=int, default=0, help="raw units (raw)")
    parser.add_argument("--engage", action="store_true", help="ask to engage first")
    parser.add_argument("--disengage", action="store_true", help="ask to disengage at the end")
    state = parser.add_argument_group("the state command (sent every 0.5 s, after the engage)")
    state.add_argument("--gear", choices=list(_GEARS), help="the gear to ask for")
    lights = state.add_mutually_exclusive_group()
    lights.add_argument("--hazards", choices=["on", "off"], help="hazard lights on or off")
    lights.add_argument("--blinker", choices=list(_BLINKERS), help="turn indicators")
    state.add_argument("--headlight", choices=list(_HEADLIGHTS), help="headlights")
    state.add_argument("--wiper", choices=list(_WIPERS), help="wipers")
    parser.add_argument("--subscribe", action="store_true", help="print every report too")
    parser.set_defaults(
        func=_run,
        on_interrupt="stopped sending (a gateway that was driving stops the car: its watchdog)",
    )


def no_answer(host: str, port: int, timeout: float) -> str:
    """The error line of a client that heard nothing from the gateway."""
    return f"error: no gateway answered at {host}:{port} within {timeout:g} s\n"


def load_script(path: str) -> list[dict[str, object]]:
    """The messages of a JSON-lines script; a bad line is an error naming its number."""
    out = []
    # The checks a config file gets: a regular file of bounded size (not /dev/zero, not a FIFO).
    raw = read_small_file(path)
    try:
        lines = raw.decode().splitlines()
    except UnicodeDecodeError as err:
        raise ConfigError(f"not UTF-8 text (byte {err.start})", path=path) from err
    for number, line in enumerate(lines, 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            message = protocol.decode(line.encode())
        except RefusalError as err:
            raise ConfigError(err.reason, path=path, key=f"line {number}") from err
        out.append(protocol.to_wire(message))
    if not out:
        raise ConfigError("no messages", path=path)
    return out


def _steady(args: argparse.Namespace) -> list[dict[str, object]]:
    match args.kind:
        case "basic":
            command: dict[str, object] = {
                "type": "vehicle_control_command",
                "long_accel_mps2": args.accel,
                "velocity_mps": args.speed,
                "front_wheel_angle_rad": args.steer,
            }
        case "raw":
            command = {
                "type": "raw_control_command",
                "throttle": args.throttle,
                "brake": args.brake,
            }
        case "high_level":
            command = {
                "type": "high_level_control_command",
                "velocity_mps": args.speed,
                "curvature": args.curvature,
            }
        case _:
            command = {
                "type": "ackermann_control_command",
                "lateral": {"steering_tire_angle": args.steer},
                "longitudinal": {"speed": args.speed, "acceleration": args.accel},
            }
    return [command]


def state_command(args: argparse.Namespace) -> dict[str, object] | None:
    """The state command the options ask for (None if they ask for none)."""
    fields = {
        "gear": _GEARS[args.gear] if args.gear else 0,
        "blinker": (
            _BLINKERS[args.blinker]
            if args.blinker
            else {"on": Blinker.HAZARD, "off": Blinker.OFF}.get(args.hazards or "", 0)
        ),
        "headlight": _HEADLIGHTS[args.headlight] if args.headlight else 0,
        "wiper": _WIPERS[args.wiper] if args.wiper else 0,
    }
    if not any(fields.values()):
        return None
    return {"type": "vehicle_state_command", **{k: int(v) for k, v in fields.items()}}


class Session:
    """One run of ``send``: what went out, and what came back."""

    def __init__(self, client: GatewayClient, out: TextIO, *, everything: bool) -> None:
        self.client = client
        self.out = out
        self.everything = everything
        """Print every report (else errors and safety reports only)."""
        self.sent = 0
        """What the stack sent (the subscription is the client's own)."""
        self.answered = False
        self.refused: Counter[str] = Counter()
        self.status: dict[str, Any] | None = None

    def put(self, message: dict[str, object]) -> None:
        """Send one message."""
        self.client.send_dict(message)
        self.sent += 1

    def collect(self) -> None:
        """Take the replies so far; print those asked for."""
        for reply in self.client.drain():
            self.answered = True
            kind = reply.get("type")
            if kind == "error":
                self.refused[str(reply.get("code"))] += 1
            elif kind == "status":
                self.status = reply
            if self.everything or kind in ("error", "safety_report"):
                self.out.write(json.dumps(reply) + "\n")

    def accepted_any(self) -> bool:
        """Whether anything sent was not refused."""
        return self.sent > sum(self.refused.values())

    def summary(self) -> str:
        """One line: sent, accepted, refused by code, the last status.

        Every refusal is answered with its code; a refused subscription (no key) counts too,
        so that nothing sent is counted as accepted then.
        """
        refused = sum(self.refused.values())
        line = f"sent {self.sent}, accepted {max(0, self.sent - refused)}, refused {refused}"
        if self.refused:
            line += " (" + ", ".join(f"{c} {n}" for c, n in self.refused.most_common()) + ")"
        s = self.status
        if s is not None:
            words = [str(s.get("phase")), "engaged" if s.get("engaged") else "disengaged"]
            if s.get("reason"):
                words.append(str(s["reason"]))
            words.extend(str(c) for c in s.get("critical") or [])
            line += "; gateway " + ", ".join(words)
        return line


async def _stream(session: Session, args: argparse.Namespace) -> None:
    """The commands at ``--rate`` for ``--duration`` (until ``--timeout`` if nobody answers)."""
    loop = asyncio.get_running_loop()
    messages = load_script(args.script) if args.script else _steady(args)
    state = state_command(args)
    start = loop.time()
    end = start + args.duration
    i, state_at = 0, start
    while loop.time() < end:
        if state is not None and loop.time() >= state_at:
            session.put(state)  # again now and then, as a stack does (UDP may drop)
            state_at += _STATE_EVERY_S
        message = dict(messages[i % len(messages)])
        if message.get("type") in _CONTROL_TAGS and not message.get("stamp_ns"):
            message["stamp_ns"] = session.client.clock()
        session.put(message)
        i += 1
        session.collect()
        if not session.answered and loop.time() - start >= args.timeout:
            return
        # Never past the end, nor past the timeout while nobody answered (--rate 1e-300).
        until = end if session.answered else min(end, start + args.timeout)
        await asyncio.sleep(max(0.0, min(1 / args.rate, until - loop.time())))


async def send(
    args: argparse.Namespace,
    out: TextIO | None = None,
    err: TextIO | None = None,
    clock: Callable[[], int] | None = None,
) -> int:
    """Send as the options say; print the replies, then a summary line on ``err``.

    ``clock`` stamps the commands (default: the client's, the gateway's monotonic clock).
    """
    errors = err if err is not None else sys.stderr
    if args.script:
        load_script(args.script)  # a bad script is an error before anything is sent
    key = load_key(args.key_file) if args.key_file else None
    client = await GatewayClient.connect(args.host, args.port, key=key)
    if clock is not None:
        client.clock = clock
    session = Session(client, out if out is not None else sys.stdout, everything=args.subscribe)
    loop = asyncio.get_running_loop()
    try:
        await client.subscribe()  # the safety reports come to subscribers
        if args.engage:
            session.put({"type": "mode_change_request", "mode": 1})
        await _stream(session, args)
        if args.disengage:
            session.put({"type": "mode_change_request", "mode": 2})
        # The replies still on the way, and a status after the last command.
        last, wait_end = session.status, loop.time() + 1.2
        while session.status is last and loop.time() < wait_end:
            await asyncio.sleep(0.05)
            session.collect()
    finally:
        client.close()
    if not session.answered:
        errors.write(no_answer(args.host, args.port, args.timeout))
        return 1
    errors.write(session.summary() + "\n")
    return 0 if session.accepted_any() else 1


def _run(args: argparse.Namespace) -> int:
    return asyncio.run(send(args))
