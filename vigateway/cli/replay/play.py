"""``vigateway replay play``: a log onto a bus at its recorded timing (like canplayer)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator

import can

from vigateway.bus import BusSettings, open_bus
from vigateway.cli.options import (
    DURATION,
    LOG_TIME,
    SPEED_FACTOR,
    add_bus_arguments,
    add_log_options,
    bus_settings,
    positive_number,
)
from vigateway.errors import BusError
from vigateway.replay.log_set import Frames
from vigateway.replay.player import frames_of, play


def add_parser(
    sub: argparse._SubParsersAction[argparse.ArgumentParser],
    parents: list[argparse.ArgumentParser],
) -> None:
    """Register ``replay play``."""
    play = sub.add_parser(
        "play",
        help="play a log onto a bus at its recorded timing",
        description="Like can.player: the frames of the logs onto a bus (default: socketcan "
        "vcan0) at their recorded timing.",
        parents=parents,
    )
    play.add_argument("logs", nargs="+", metavar="LOG", help="candump -l/-L (.gz), ASC, BLF, TRC")
    add_bus_arguments(play, config=False)
    play.add_argument("--speed", type=SPEED_FACTOR, default=1.0, help="faster (2) or slower (0.5)")
    play.add_argument("--loop", type=int, default=1, metavar="N", help="play N times (0: forever)")
    play.add_argument(
        "-s",
        "--skip",
        type=positive_number,
        metavar="S",
        help="cut gaps longer than S seconds to S (as can.player's --skip)",
    )
    play.add_argument(
        "--skip-first", type=DURATION, default=0.0, metavar="S", help="start S seconds into the log"
    )
    play.add_argument("--start", type=LOG_TIME, metavar="T", help="from log time T")
    play.add_argument("--stop", type=LOG_TIME, metavar="T", help="until log time T")
    add_log_options(play)
    play.set_defaults(func=_run, on_interrupt="stopped playing")


def _run(args: argparse.Namespace) -> int:
    bus = open_bus(bus_settings(args, BusSettings(interface="socketcan", channel="vcan0")))
    try:

        def send(message: can.Message) -> None:
            try:
                bus.send(message, timeout=0.1)
            except (can.CanError, OSError) as err:
                raise BusError(f"send of 0x{message.arbitration_id:X} failed: {err}") from err

        def frames() -> Iterator[tuple[float, can.Message | None]]:
            return frames_of(iter(Frames(args.logs, strict=args.strict, progress=False)))

        stats = play(
            frames,
            send,
            speed=args.speed,
            loops=args.loop,
            skip_s=args.skip_first,
            max_gap_s=args.skip,
            start=args.start,
            stop=args.stop,
        )
    finally:
        bus.shutdown()
    print(stats.line(), file=sys.stderr)
    return 0
