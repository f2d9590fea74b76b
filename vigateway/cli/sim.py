"""``vigateway sim``: run the simulated vehicle alone on a bus, for a gateway in another process.

The vehicle follows the config's platform mapping from the vehicle side. Fault knobs make it
misbehave from the start: a report that stops, freezes, or carries a bad checksum or counter; a
stuck gear; a driver override.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import signal
import sys

import can

from vigateway.bus import open_bus
from vigateway.cli.interrupt import after_stop, stop_on_signals
from vigateway.cli.options import DURATION, add_bus_arguments, bus_settings
from vigateway.config import load_config
from vigateway.errors import ConfigError
from vigateway.messages import NS_PER_MS
from vigateway.node.assembly import config_bus
from vigateway.platforms.dbc import DbcPlatform
from vigateway.platforms.factory import build_platform, no_bus
from vigateway.sim.ecu import ENABLE_TIMEOUT_NS, Faults, SimEcu, serve

_MAX_TIMEOUT_MS = 3_600_000.0  # an hour: beyond it, a typo
_FAULTS = {
    "silent": "stop sending this report",
    "freeze": "send this report's last bytes again and again",
    "bad_checksum": "corrupt this report's checksum",
    "skip_counter": "skip a counter value in every frame of this report",
}


def add_subparser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
    parents: list[argparse.ArgumentParser],
) -> None:
    """Register ``sim``."""
    parser = subparsers.add_parser(
        "sim", help="run the simulated vehicle on a bus", parents=parents
    )
    add_bus_arguments(parser)
    parser.add_argument(
        "--duration",
        type=DURATION,
        metavar="S",
        help="stop after S seconds (default: run until ^C)",
    )
    for name, text in _FAULTS.items():
        parser.add_argument(
            f"--{name.replace('_', '-')}", action="append", default=[], metavar="MESSAGE", help=text
        )
    parser.add_argument(
        "--enable-timeout",
        type=_positive_ms,
        default=ENABLE_TIMEOUT_NS / NS_PER_MS,
        metavar="MS",
        help="drop out of by-wire when no command has asked to engage for MS milliseconds"
        " (default: %(default)g)",
    )
    parser.add_argument("--stuck-gear", action="store_true", help="ignore gear requests")
    parser.add_argument("--driver-override", action="store_true", help="the driver holds control")
    parser.add_argument(
        "--unresponsive",
        action="store_true",
        help="engaged and reporting, but drive, brake and steering ignore their commands",
    )
    parser.add_argument(
        "--steering-unresponsive", action="store_true", help="the steering ignores its commands"
    )
    parser.add_argument(
        "--speed-mismatch", action="store_true", help="the wheel speeds read twice the speed"
    )
    parser.set_defaults(func=_run)


def _positive_ms(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0 < value <= _MAX_TIMEOUT_MS:
        msg = f"{text!r} is not a time in (0, {_MAX_TIMEOUT_MS:g}] milliseconds"
        raise argparse.ArgumentTypeError(msg)
    return value


def _run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    platform = build_platform(config, no_bus, args.dbc)
    if not isinstance(platform, DbcPlatform):
        msg = f"the {config.platform.name} platform has no mapping to simulate"
        raise ConfigError(msg, path=args.config, key="platform.name")
    reports = [c.name for c in platform.mapping.rx]
    faults = Faults()
    for name in _FAULTS:
        for message in getattr(args, name):
            if message not in reports:
                msg = f"--{name.replace('_', '-')}: no report {message!r}; reports: " + ", ".join(
                    reports
                )
                raise ConfigError(msg)
            getattr(faults, name.replace("freeze", "frozen")).add(message)
    ecu = SimEcu(
        platform.mapping, faults=faults, enable_timeout_ns=round(args.enable_timeout * NS_PER_MS)
    )
    ecu.model.stuck_gear = args.stuck_gear
    ecu.model.driver_override = args.driver_override
    ecu.model.unresponsive = args.unresponsive or config.sim.unresponsive
    ecu.model.steering_unresponsive = args.steering_unresponsive or config.sim.steering_unresponsive
    ecu.model.speed_mismatch = args.speed_mismatch or config.sim.speed_mismatch
    settings = bus_settings(args, config_bus(config))
    bus = open_bus(settings)
    banner = (
        f"simulated {config.platform.name} vehicle on {settings.interface} {settings.channel}"
        + ("" if args.duration else " (Ctrl-C to stop)")
    )
    signals: list[signal.Signals] = []
    try:
        asyncio.run(_serve(bus, ecu, args.duration, signals, banner))
    finally:
        bus.shutdown()
    return after_stop(signals, "the simulated vehicle left the bus")


async def _serve(
    bus: can.BusABC,
    ecu: SimEcu,
    duration: float | None,
    signals: list[signal.Signals],
    banner: str,
) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    stop_on_signals(stop, signals)
    print(banner, file=sys.stderr, flush=True)  # once Ctrl-C is the orderly stop
    if duration is not None:
        loop.call_later(duration, stop.set)
    await serve(bus, ecu, stop)
