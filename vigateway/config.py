"""Configuration files: TOML, validated with msgspec; a mistake names the file and the key.

One file per deployment. Its ``[safety]`` section sets the safety state machine: every key of
:class:`~vigateway.safety.StateMachineConfig` (limits as inline tables
``{min = .., max = .., threshold = ..}``), plus ``on_violation`` and ``raise_on``. A key left out
keeps its default; ``configs/example.toml`` lists every key with its default. Unknown keys, wrong
types and out-of-range values are a :class:`~vigateway.errors.ConfigError` such as::

    configs/car.toml: safety.acel_limits: unknown key (did you mean 'accel_limits'?)
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from vigateway.errors import ConfigError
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


class _File(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    safety: SafetySection = msgspec.field(default_factory=SafetySection)  # type: ignore[valid-type]


@dataclass(frozen=True, slots=True)
class SafetySettings:
    """The safety state machine's configuration and violation policy."""

    state_machine: StateMachineConfig
    on_violation: Literal["warn", "raise"] = "warn"
    raise_on: frozenset[StateMachineReport] = PROBLEMATIC_REPORTS


@dataclass(frozen=True, slots=True)
class Config:
    """A validated configuration file."""

    safety: SafetySettings


_SECTIONS: dict[str, type[msgspec.Struct]] = {"": _File, "safety": SafetySection}
_CHOICES: dict[str, list[str]] = {
    "safety.on_violation": ["warn", "raise"],
    "safety.raise_on": [r.value for r in StateMachineReport],
}
_AT = re.compile(r"^(?P<message>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.DOTALL)
_UNKNOWN = re.compile(r"^Object contains unknown field `(?P<name>[^`]+)`$")
_FIELD = re.compile(r"^(?:StateMachineConfig|Limits)\.(?P<name>\w+)")


def _translate(err: msgspec.ValidationError, path: str) -> ConfigError:
    match = _AT.match(str(err))
    message, at = (match["message"], match["path"]) if match else (str(err), None)
    key = (at or "").lstrip(".")
    unknown = _UNKNOWN.match(message)
    if unknown:
        name = unknown["name"]
        section = _SECTIONS.get(key)
        known = list(section.__struct_fields__) if section is not None else []
        hint = difflib.get_close_matches(name, known, n=1)
        suffix = f" (did you mean {hint[0]!r}?)" if hint else f" (known keys: {', '.join(known)})"
        return ConfigError("unknown key" + suffix, path=path, key=f"{key}.{name}".lstrip("."))
    allowed = _CHOICES.get(re.sub(r"\[\d+\]$", "", key))
    if allowed and message.startswith("Invalid enum value"):
        message += f" (allowed: {', '.join(repr(a) for a in allowed)})"
    return ConfigError(message, path=path, key=key or None)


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
        field = _FIELD.match(text)
        key = f"safety.{field['name']}" if field else "safety"
        raise ConfigError(_FIELD.sub(r"\g<name>", text), path=path, key=key) from err
    chosen = getattr(section, "raise_on")  # noqa: B009 (a field of a generated struct)
    raise_on = PROBLEMATIC_REPORTS if chosen is msgspec.UNSET else frozenset(chosen)
    return SafetySettings(machine, getattr(section, "on_violation"), raise_on)  # noqa: B009


def parse_config(text: str | bytes, path: str = "<config>") -> Config:
    """Validate a configuration document; ``path`` names it in errors."""
    try:
        raw = msgspec.toml.decode(text, type=_File)
    except msgspec.ValidationError as err:
        raise _translate(err, path) from err
    except msgspec.DecodeError as err:
        raise ConfigError(f"not valid TOML: {err}", path=path) from err
    return Config(safety=_safety(raw.safety, path))


def load_config(path: str | Path) -> Config:
    """Read and validate a configuration file."""
    name = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise ConfigError(f"cannot read: {err.strerror or err}", path=name) from err
    return parse_config(data, name)
