"""Build the platform a configuration names (for the gateway, the CLI and the simulator)."""

from __future__ import annotations

from pathlib import Path

import can

from vigateway.config import Config
from vigateway.errors import BusError, ConfigError
from vigateway.platforms.interface import FrameSender, PlatformInterface
from vigateway.platforms.mapping import Geometry
from vigateway.platforms.registry import get_platform


def no_bus(frame: can.Message) -> None:
    """A sender for commands that must not send anything."""
    msg = f"no bus here: 0x{frame.arbitration_id:X} not sent"
    raise BusError(msg)


def build_platform(config: Config, send: FrameSender, dbc: str | None = None) -> PlatformInterface:
    """The platform a config names, with its files; check its configured features."""
    settings = config.platform
    where = str(config.path) if config.path else None
    try:
        cls = get_platform(settings.name)
    except ConfigError as err:
        raise ConfigError(err.reason, path=where, key="platform.name") from err
    extra: dict[str, object] = {}
    geometry = Geometry(
        wheelbase_m=settings.wheelbase_m,
        steering_ratio=settings.steering_ratio,
        wheel_radius_m=settings.wheel_radius_m,
    )
    if geometry != Geometry():
        # Only then: a third-party platform's create() need not know the keyword otherwise.
        extra["geometry"] = geometry
    try:
        platform = cls.create(
            send,
            control_kind=config.node.control_command,
            mapping=settings.mapping,
            dbc=Path(dbc) if dbc is not None else settings.dbc,
            **extra,
        )
    except ConfigError as err:
        # The DBC named by --dbc or by the config: the error is theirs, not the mapping's.
        if err.key != "platform.dbc" or isinstance(err.__cause__, ConfigError):
            raise
        if dbc is not None:
            raise ConfigError(str(err.__cause__), key="--dbc") from err
        if settings.dbc is not None:
            raise ConfigError(str(err.__cause__), path=where, key="platform.dbc") from err
        raise
    unsupported = sorted(config.features - platform.features())
    if unsupported:
        msg = f"the {settings.name} platform does not support {', '.join(unsupported)}"
        raise ConfigError(msg, path=where, key="node.features")
    return platform
