"""``vigateway check``: validate a config, its mapping and its DBC without any bus."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from typing import TextIO

from vigateway.config import Config, load_config
from vigateway.node.core import envelope_config
from vigateway.platforms.dbc import DbcPlatform
from vigateway.platforms.factory import build_platform, no_bus
from vigateway.platforms.interface import PlatformInterface
from vigateway.platforms.mapping import MessageCodec
from vigateway.safety.envelope import Schedule


def add_subparser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
    parents: list[argparse.ArgumentParser],
) -> None:
    """Register ``check``."""
    parser = subparsers.add_parser(
        "check",
        help="validate a config, its platform mapping and DBC (no bus needed)",
        parents=parents,
    )
    parser.add_argument("--config", required=True, metavar="FILE", help="the config to check")
    parser.add_argument("--dbc", metavar="PATH", help="use this DBC instead of the mapping's")
    parser.set_defaults(func=_run, on_interrupt="nothing checked")


def _describe(codec: MessageCodec) -> str:
    spec = codec.spec
    parts = [f"every {codec.cycle_ms:g} ms"]
    if spec.command:
        kinds = f" (for {'/'.join(spec.control_kinds)} commands)" if spec.control_kinds else ""
        parts.append(spec.command + kinds)
    if spec.enable:
        parts.append(f"enable {spec.enable}")
    if spec.counter:
        parts.append(f"counter {spec.counter} ({codec.counter_bits} bit)")
    if spec.checksum:
        parts.append(f"checksum {spec.checksum.signal} ({spec.checksum.kind})")
    ident = f"0x{codec.frame_id:X}" + (" ext" if codec.is_extended else "")
    return f"{codec.name} {ident}: {', '.join(parts)}"


def _run(args: argparse.Namespace) -> int:
    out = sys.stdout
    config = load_config(args.config)  # an error is one line, from the command line's main
    platform = build_platform(config, no_bus, args.dbc)
    out.write(f"config: {args.config}: ok\n")
    out.write(f"platform: {config.platform.name} ({type(platform).__name__})\n")
    out.write(f"control commands: {config.node.control_command}\n")
    if isinstance(platform, DbcPlatform):
        out.write(f"mapping: {platform.mapping.path}\n")
        out.write(f"dbc: {platform.mapping.dbc_path}\n")
        geometry = platform.mapping.platform
        for key in ("wheelbase_m", "steering_ratio"):
            mine = getattr(config.platform, key) is not None
            where = "config" if mine else "the mapping's default: set platform." + key
            out.write(f"{key}: {getattr(geometry, key):g} ({where})\n")
        radius = geometry.wheel_radius_m
        wheels = any(platform.measures(f"extra.wheel_speed_{w}_radps") for w in ("fl", "fr"))
        if radius is None:
            what = "not known: set platform.wheel_radius_m to compare the wheel speeds"
            out.write(f"wheel_radius_m: {what}\n" if wheels else "")
        else:
            where = "config" if config.platform.wheel_radius_m is not None else "the mapping's"
            compared = "compared with the speed" if wheels else "no wheel speeds reported"
            out.write(f"wheel_radius_m: {radius:g} ({where}; wheel speeds {compared})\n")
        for codec in platform.mapping.tx:
            out.write(f"  sends    {_describe(codec)}\n")
        for codec in platform.mapping.rx:
            out.write(f"  receives {_describe(codec)}\n")
    _envelope(config, platform, out)
    supported = ", ".join(sorted(platform.features())) or "none"
    live = ", ".join(sorted(config.features)) or "none"
    out.write(f"features supported: {supported}\n")
    out.write(f"features live: {live}\n")
    out.write(f"bus: {config.bus.interface} {config.bus.channel}\n")
    if config.ros2.enabled:
        _ros2(config, out)
    return 0


def _ros2(config: Config, out: TextIO) -> None:
    """The ROS 2 link as it will join, and what would stop it."""
    r = config.ros2
    discovery = "multicast" if r.multicast else "peers " + ", ".join(r.peers)
    out.write(
        f"ros2: domain {r.domain_id} on {r.interface} ({discovery}), {r.generation} messages, "
        f"namespace {r.namespace or '/'}\n"
    )
    if importlib.util.find_spec("cyclonedds") is None:
        out.write("ros2: the ros2 extra is not installed: pip install 'vigateway[ros2]'\n")
    if config.node.stamp_clock != "realtime":
        out.write(
            "ros2: Autoware stamps on ROS time (the system clock): set node.stamp_clock ="
            ' "realtime", or its commands are refused as old\n'
        )


def _table(schedule: Schedule) -> str:
    if len(schedule.points) == 1:
        return f"{schedule.points[0][1]:g}"
    return " ".join(f"{v:g}@{s:g}" for s, v in schedule.points)


def _envelope(config: Config, platform: PlatformInterface, out: TextIO) -> None:
    """The dynamics envelope in force: each limit (value@speed in m/s) and where it comes from."""
    envelope = envelope_config(config, platform)
    out.write(f"envelope (value@speed m/s; wheelbase {envelope.wheelbase_m:g} m):\n")
    for name in (
        "lat_acc_mps2",
        "lat_jerk_mps3",
        "steer_rad",
        "steer_rate_rps",
        "lon_acc_mps2",
        "lon_jerk_mps3",
        "speed_mps",
        "steer_diff_rad",
        "transition_lon_acc_mps2",
        "transition_lon_jerk_mps3",
        "transition_lat_acc_mps2",
    ):
        where = "config" if name in config.envelope_keys else "default"
        value = getattr(envelope, name)
        if value is None:
            out.write(f"  {name}: off: the platform reports no tire angle\n")
        else:
            out.write(f"  {name}: {_table(value)} ({where})\n")
    for name in ("transition_ms", "transition_above_mps", "raw_steer_rate_per_s"):
        where = "config" if name in config.envelope_keys else "default"
        out.write(f"  {name}: {getattr(envelope, name):g} ({where})\n")
    if config.node.control_command == "raw":
        out.write(
            "  raw commands: the lateral envelope is off (no tire angle in platform units); "
            "the steering moves at raw_steer_rate_per_s\n"
        )
