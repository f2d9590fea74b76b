"""``vigateway run``: the gateway daemon (under systemd: ``Type=notify``)."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import signal

import msgspec

from vigateway import log
from vigateway.bus import BusSettings
from vigateway.cli.interrupt import after_stop, stop_on_signals
from vigateway.cli.options import (
    add_bus_arguments,
    bus_settings,
    port_number,
    positive_number,
    positive_whole,
)
from vigateway.config import Config, load_config
from vigateway.errors import ConfigError
from vigateway.node.assembly import config_bus, open_system
from vigateway.node.gateway import Gateway
from vigateway.node.record import recorder_for
from vigateway.node.sdnotify import SdNotify
from vigateway.small_files import check_output_path


def add_subparser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
    parents: list[argparse.ArgumentParser],
) -> None:
    """Register ``run``."""
    parser = subparsers.add_parser("run", help="run the gateway", parents=parents)
    add_bus_arguments(parser)
    parser.add_argument("--record", metavar="PATH", help="write every frame as a candump -L log")
    parser.add_argument(
        "--record-max-bytes",
        type=positive_whole,
        metavar="N",
        help="rotate: a new numbered file (PATH.000, .001 ...) once one holds N bytes",
    )
    parser.add_argument(
        "--record-max-seconds",
        type=positive_number,
        metavar="S",
        help="rotate: a new numbered file once one is S seconds old",
    )
    parser.add_argument(
        "--port", type=port_number, help="UDP port of the command link (0: any free)"
    )
    parser.set_defaults(func=_run)


async def run_gateway(  # noqa: PLR0913 (what to run, and what the caller wants to learn)
    config: Config,
    settings: BusSettings,
    *,
    dbc: str | None = None,
    record: str | None = None,
    rotate: tuple[int | None, float | None] = (None, None),
    shutdown: asyncio.Event | None = None,
    signals: list[signal.Signals] | None = None,
) -> Gateway:
    """Run the gateway until ``shutdown`` (or SIGINT/SIGTERM); raise its error if it failed.

    With the simulated vehicle when the config asks for it; ``rotate``: the recording's
    ``max_bytes`` and ``max_seconds``. The signals that asked for the orderly stop are appended
    to ``signals``.
    """
    recorder = None
    if record:
        max_bytes, max_seconds = rotate
        recorder = recorder_for(
            record, settings.channel, max_bytes=max_bytes, max_seconds=max_seconds
        )
    stop = shutdown or asyncio.Event()
    stop_on_signals(stop, signals if signals is not None else [])
    try:
        async with open_system(
            config,
            bus=settings,
            dbc=dbc,
            sim=config.sim.enabled,
            recorder=recorder,
            notify=SdNotify(),
            shutdown=stop,
        ) as system:
            await system.task
        return system.gateway
    finally:
        if recorder is not None:
            recorder.stop()


def _run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    if args.record:
        check_output_path(args.record, "--record")
        # A file-size limit (systemd's LimitFSIZE=) fails the write, which ends the recording;
        # its signal's default would end the gateway.
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    elif args.record_max_bytes or args.record_max_seconds:
        raise ConfigError("--record-max-bytes and --record-max-seconds rotate --record: give it")
    if args.port is not None:
        link = msgspec.structs.replace(config.link, udp_port=args.port)
        config = dataclasses.replace(config, link=link)
    log.configure()
    signals: list[signal.Signals] = []
    settings = bus_settings(args, config_bus(config))
    gateway = asyncio.run(
        run_gateway(
            config,
            settings,
            dbc=args.dbc,
            record=args.record,
            signals=signals,
            rotate=(args.record_max_bytes, args.record_max_seconds),
        )
    )
    return after_stop(signals, gateway.handed_back)
