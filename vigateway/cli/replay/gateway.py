"""``vigateway replay gateway``: the gateway against the vehicle side of a log."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import sys
import uuid
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

import can
import msgspec

from vigateway.bus import BusSettings
from vigateway.cli.options import SPEED_FACTOR, add_log_options
from vigateway.config import Config, load_config
from vigateway.replay.log_set import Frames, check_not_an_input
from vigateway.replay.player import PlayStats, frames_of, play

if TYPE_CHECKING:
    from vigateway.node.assembly import System


def add_parser(
    sub: argparse._SubParsersAction[argparse.ArgumentParser],
    parents: list[argparse.ArgumentParser],
) -> None:
    """Register ``replay gateway``."""
    gw = sub.add_parser(
        "gateway", help="the gateway against the vehicle side of a log", parents=parents
    )
    gw.add_argument("logs", nargs="+", metavar="LOG", help="candump -l/-L (.gz), ASC, BLF, TRC")
    gw.add_argument(
        "--config", required=True, metavar="FILE", help="the gateway's config (its platform)"
    )
    gw.add_argument("--dbc", metavar="PATH", help="use this DBC instead of the mapping's")
    gw.add_argument(
        "--speed",
        type=SPEED_FACTOR,
        default=1.0,
        help="faster (2) or slower (0.5) than recorded",
    )
    gw.add_argument("--out", metavar="JSONL", help="what the gateway reported (default: stdout)")
    add_log_options(gw)
    gw.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from vigateway import log  # noqa: PLC0415

    config = load_config(args.config)
    log.configure(level=logging.WARNING, stderr=True)  # stdout may carry the reports
    return asyncio.run(run_against_log(config, args))


async def run_against_log(config: Config, args: argparse.Namespace) -> int:
    """The gateway on a virtual bus; the log's vehicle side played onto it; its reports out."""
    from vigateway.node.assembly import open_system  # noqa: PLC0415

    check_not_an_input(Path(args.out) if args.out else None, args.logs)
    settings = BusSettings(interface="virtual", channel=f"replay-{uuid.uuid4().hex[:12]}")
    link = msgspec.structs.replace(config.link, udp_port=0, unix_path=None)
    config = dataclasses.replace(config, link=link)
    counts: Counter[str] = Counter()
    async with open_system(config, bus=settings, dbc=args.dbc) as system:
        out_file: BinaryIO = open(args.out, "wb") if args.out else sys.stdout.buffer  # noqa: SIM115
        try:
            stats, status = await _replay_into(system, out_file, counts, args)
        finally:
            if args.out:
                out_file.close()
        await system.task  # the gateway's error, if it failed
    summary = ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
    print(f"vehicle side: {stats.line()}", file=sys.stderr)
    print(f"gateway reported: {summary}", file=sys.stderr)
    print(
        f"gateway at the end: phase {status['phase']}, critical {status['critical']},"
        f" stale {status['stale_reports']}",
        file=sys.stderr,
    )
    return 0


async def _replay_into(
    system: System, out_file: BinaryIO, counts: Counter[str], args: argparse.Namespace
) -> tuple[PlayStats, dict[str, object]]:
    """Play the log's vehicle side into the running gateway; write what it reports."""
    from vigateway.link.client import GatewayClient  # noqa: PLC0415
    from vigateway.platforms.dbc import DbcPlatform  # noqa: PLC0415

    gateway = system.gateway
    platform = gateway.platform
    ours = set()
    if isinstance(platform, DbcPlatform):
        ours = {(c.frame_id, c.is_extended) for c in platform.mapping.tx}
    host, port = gateway.link.udp_address or ("", 0)
    client = await GatewayClient.connect(host, port)
    vehicle = can.Bus(interface="virtual", channel=system.settings.channel)
    try:
        await client.subscribe()
        frames = Frames(args.logs, strict=args.strict, progress=False)
        vehicle_side = (
            (t, m)
            for t, m in frames_of(iter(frames))
            if m is None or (m.arbitration_id, m.is_extended_id) not in ours
        )
        loop = asyncio.get_running_loop()

        def drain() -> None:
            for message in client.drain():
                counts[str(message.get("type"))] += 1
                out_file.write(msgspec.json.encode(message) + b"\n")

        # The vehicle side in a thread (its timing), the gateway on this loop.
        def send(message: can.Message) -> None:
            vehicle.send(message)

        stats = await loop.run_in_executor(
            None, lambda: play(lambda: vehicle_side, send, speed=args.speed)
        )
        drain()
        status = gateway.status()
        system.shutdown.set()
        await asyncio.wait({system.task})  # the orderly stop: its last reports too
        drain()
    finally:
        vehicle.shutdown()
        client.close()
    return stats, status
