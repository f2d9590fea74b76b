"""Configuration files: TOML, validated with msgspec; a mistake names the file and the key.

One file per deployment, with the sections ``[platform]`` (name, mapping, dbc), ``[bus]``
(python-can interface, channel, bitrate, fd), ``[node]`` (features) and ``[safety]``. File names
are relative to the config file. The ``[safety]`` section sets the safety state machine: every
key of :class:`~vigateway.safety.StateMachineConfig` (limits as inline tables
``{min = .., max = .., threshold = ..}``), plus ``on_violation`` and ``raise_on``. A key left out
keeps its default; ``configs/example.toml`` lists every key with its default. Unknown keys, wrong
types and out-of-range values are a :class:`~vigateway.errors.ConfigError` such as::

    configs/car.toml: safety.acel_limits: unknown key (did you mean 'accel_limits'?)
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from vigateway import _toml
from vigateway.bus import BusSettings
from vigateway.errors import ConfigError
from vigateway.platforms.base import ViFeature
from vigateway.safety import (
    PROBLEMATIC_REPORTS,
    Limits,
    StateMachineConfig,
    StateMachineReport,
)

_Positive = Annotated[float, msgspec.Meta(gt=0)]


class LimitsSection(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A ``{min, max, threshold}`` table."""

    min: float
    max: float
    threshold: Annotated[float, msgspec.Meta(ge=0)]


def _safety_fields() -> list[tuple[str, Any, Any]]:
    out: list[tuple[str, Any, Any]] = [
        ("on_violation", Literal["warn", "raise"], "warn"),
        ("raise_on", list[StateMachineReport] | msgspec.UnsetType, msgspec.UNSET),
    ]
    for f in fields(StateMachineConfig):
        kind = LimitsSection if f.name.endswith("_limits") else _Positive
        out.append((f.name, kind | msgspec.UnsetType, msgspec.UNSET))
    return out


# Built from StateMachineConfig itself, so that the file accepts exactly its fields and the
# defaults live in one place.
SafetySection = msgspec.defstruct(
    "SafetySection", _safety_fields(), forbid_unknown_fields=True, frozen=True, kw_only=True
)


class PlatformSection(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``[platform]``: which vehicle, and the files that describe it."""

    name: str = "reference"
    mapping: str | None = None
    """Mapping file, relative to this file (default: the platform's own)."""
    dbc: str | None = None
    """DBC file, relative to this file (default: the one the mapping names)."""


class BusSection(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``[bus]``: the python-can bus to open."""

    interface: str = "virtual"
    channel: str = "vigateway"
    bitrate: Annotated[int, msgspec.Meta(gt=0)] | None = None
    fd: bool = False


class NodeSection(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``[node]``: the gateway node."""

    features: list[ViFeature] = msgspec.field(default_factory=list)
    """Optional features to use; each must be supported by the platform."""


class _File(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    platform: PlatformSection = msgspec.field(default_factory=PlatformSection)
    bus: BusSection = msgspec.field(default_factory=BusSection)
    node: NodeSection = msgspec.field(default_factory=NodeSection)
    safety: SafetySection = msgspec.field(default_factory=SafetySection)  # type: ignore[valid-type]


@dataclass(frozen=True, slots=True)
class SafetySettings:
    """The safety state machine's configuration and violation policy."""

    state_machine: StateMachineConfig
    on_violation: Literal["warn", "raise"] = "warn"
    raise_on: frozenset[StateMachineReport] = PROBLEMATIC_REPORTS


@dataclass(frozen=True, slots=True)
class PlatformSettings:
    """Which platform, with its files resolved against the config file's folder."""

    name: str = "reference"
    mapping: Path | None = None
    dbc: Path | None = None


@dataclass(frozen=True, slots=True)
class Config:
    """A validated configuration file."""

    safety: SafetySettings
    platform: PlatformSettings = field(default_factory=PlatformSettings)
    bus: BusSettings = field(default_factory=BusSettings)
    features: frozenset[ViFeature] = frozenset()
    path: Path | None = None


_FIELD = re.compile(r"^(?:StateMachineConfig|Limits)\.(?P<name>\w+)")


def _limits(section: LimitsSection, path: str, key: str) -> Limits:
    try:
        return Limits(section.min, section.max, section.threshold)
    except ValueError as err:
        raise ConfigError(str(err).replace("Limits.", ""), path=path, key=key) from err


def _safety(section: msgspec.Struct, path: str) -> SafetySettings:
    values: dict[str, Any] = {}
    for f in fields(StateMachineConfig):
        value = getattr(section, f.name)
        if value is msgspec.UNSET:
            continue
        key = f"safety.{f.name}"
        values[f.name] = _limits(value, path, key) if isinstance(value, LimitsSection) else value
    try:
        machine = StateMachineConfig(**values)
    except ValueError as err:
        text = str(err)
        named = _FIELD.match(text)
        key = f"safety.{named['name']}" if named else "safety"
        raise ConfigError(_FIELD.sub(r"\g<name>", text), path=path, key=key) from err
    chosen = getattr(section, "raise_on")  # noqa: B009 (a field of a generated struct)
    raise_on = PROBLEMATIC_REPORTS if chosen is msgspec.UNSET else frozenset(chosen)
    return SafetySettings(machine, getattr(section, "on_violation"), raise_on)  # noqa: B009


def _resolve(base: Path | None, name: str | None) -> Path | None:
    if name is None:
        return None
    path = Path(name)
    return path if path.is_absolute() or base is None else base / path


def parse_config(text: str | bytes, path: str = "<config>", base: Path | None = None) -> Config:
    """Validate a configuration document.

    ``path`` names it in errors; ``base`` is the folder its relative file names start from.
    """
    raw = _toml.decode(text, _File, path)
    platform = PlatformSettings(
        raw.platform.name, _resolve(base, raw.platform.mapping), _resolve(base, raw.platform.dbc)
    )
    bus = BusSettings(raw.bus.interface, raw.bus.channel, raw.bus.bitrate, raw.bus.fd)
    return Config(
        safety=_safety(raw.safety, path),
        platform=platform,
        bus=bus,
        features=frozenset(raw.node.features),
        path=Path(path) if base is not None else None,
    )


def load_config(path: str | Path) -> Config:
    """Read and validate a configuration file."""
    name = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise ConfigError(f"cannot read: {err.strerror or err}", path=name) from err
    return parse_config(data, name, base=Path(path).parent)
