"""``vigateway run``: the gateway daemon (under systemd: ``Type=notify``)."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import signal

import can
import msgspec

from vigateway import log
from vigateway.bus import BusSettings, ManagedBus, open_bus
from vigateway.cli.options import port_number
from vigateway.config import Config, load_config
from vigateway.errors import ConfigError
from vigateway.files import check_output_path
from vigateway.node.gateway import Gateway
from vigateway.node.record import Recorder
from vigateway.node.sdnotify import SdNotify
from vigateway.platforms.base import FrameSender
from vigateway.platforms.dbc import DbcPlatform
from vigateway.platforms.factory import build_platform
from vigateway.sim.ecu import SimEcu, serve


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """python-can's bus options, over the config's."""
    parser.add_argument("--config", required=True, metavar="FILE")
    parser.add_argument("-i", "--interface", help="python-can interface (default: the config's)")
    parser.add_argument("-c", "--channel", help="bus channel, e.g. vcan0 (default: the config's)")
    parser.add_argument("--dbc", metavar="PATH", help="use this DBC instead of the mapping's")


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``run``."""
    parser = subparsers.add_parser("run", help="run the gateway")
    add_bus_arguments(parser)
    parser.add_argument("--record", metavar="PATH", help="write every frame as a candump -L log")
    parser.add_argument(
        "--port", type=port_number, help="UDP port of the command link (0: any free)"
    )
    parser.set_defaults(func=_run)


def bus_settings(config: Config, args: argparse.Namespace) -> BusSettings:
    """The config's bus with the command line's overrides."""
    return BusSettings(
        interface=args.interface or config.bus.interface,
        channel=args.channel or config.bus.channel,
        bitrate=config.bus.bitrate,
        fd=config.bus.fd,
    )


async def run_gateway(
    config: Config,
    settings: BusSettings,
    *,
    dbc: str | None = None,
    record: str | None = None,
    shutdown: asyncio.Event | None = None,
) -> Gateway:
    """Run the gateway until ``shutdown``.

    Opens the bus, builds the platform and the gateway, and the simulated vehicle when the
    config asks for it.
    """
    b = config.bus
    bus = ManagedBus.open(settings, retries=b.send_retries, retry_ms=b.send_retry_ms)
    recorder = Recorder(record, settings.channel) if record else None
    sim_bus: can.BusABC | None = None
    try:
        send: FrameSender = bus
        if recorder is not None:
            send = recorder.sender(send)
        platform = build_platform(config, send, dbc)
        gateway = Gateway(config, bus, platform, notify=SdNotify(), recorder=recorder)
        stop = shutdown or asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, stop.set)
        async with asyncio.TaskGroup() as tg:
            sim_stop = asyncio.Event()
            if config.sim.enabled:
                if settings.interface != "virtual" or not isinstance(platform, DbcPlatform):
                    msg = "the in-process simulated vehicle needs the virtual bus and a mapping"
                    raise ConfigError(msg, path=str(config.path), key="sim.enabled")
                sim_bus = open_bus(settings)
                tg.create_task(serve(sim_bus, SimEcu(platform.mapping), sim_stop), name="sim")
            await gateway.run(stop)
            sim_stop.set()
        return gateway
    finally:
        if sim_bus is not None:
            sim_bus.shutdown()
        if recorder is not None:
            recorder.stop()
        bus.shutdown()


def _run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    if args.record:
        check_output_path(args.record, "--record")
    if args.port is not None:
        link = msgspec.structs.replace(config.link, udp_port=args.port)
        config = dataclasses.replace(config, link=link)
    log.configure()
    asyncio.run(run_gateway(config, bus_settings(config, args), dbc=args.dbc, record=args.record))
    return 0
