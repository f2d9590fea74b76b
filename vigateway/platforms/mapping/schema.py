"""The mapping file's schema: what a ``[[tx]]`` or ``[[rx]]`` entry may say, with its bounds.

The names it may use (fields of sent messages, targets of received signals, enums) are here
too. The format, with examples: ``docs/platforms.md``.
"""

from __future__ import annotations

import re
from enum import IntEnum
from typing import Annotated, Literal

import msgspec

from vigateway.messages import Blinker, ControlKind, Gear, Headlight, Mode, ReportedMode, Wiper
from vigateway.platforms.integrity import ChecksumKind

_Positive = Annotated[float, msgspec.Meta(gt=0)]
_Finite = Annotated[float, msgspec.Meta(ge=-1e9, le=1e9)]
"""A number a signal's value is computed with: finite and bounded (1e300 switches a rule off)."""
_CycleMs = Annotated[float, msgspec.Meta(ge=1, le=10_000)]
_StaleMs = Annotated[float, msgspec.Meta(ge=1, le=60_000)]
MIN_SCALE = 1e-9
MAX_SCALE = 1e9
CommandKind = Literal["control", "raw", "state", "heartbeat"]

CONTROL_FIELDS = frozenset(
    {
        "accel_mps2",
        "speed_mps",
        "steer_rad",
        "steer_rate_radps",
        "jerk_mps3",
        "rear_steer_rad",
        "curvature",
    }
)
RAW_FIELDS = frozenset({"throttle", "brake", "steer", "rear_steer"})
STATE_FIELDS = frozenset({"gear", "blinker", "headlight", "wiper", "horn", "hand_brake", "mode"})
TX_FIELDS: dict[str, frozenset[str]] = {
    "control": CONTROL_FIELDS,
    "raw": RAW_FIELDS,
    "state": STATE_FIELDS,
    "heartbeat": frozenset(),
}
RX_TARGETS = frozenset(
    {
        "odometry.velocity_mps",
        "odometry.front_wheel_angle_rad",
        "odometry.rear_wheel_angle_rad",
        "state.gear",
        "state.blinker",
        "state.headlight",
        "state.wiper",
        "state.horn",
        "state.hand_brake",
        "state.mode",
        "state.fuel",
        "dbw.engaged",
        "dbw.ready",
        "dbw.driver_override",
    }
)
RX_OPEN = re.compile(r"^(fault|extra)\.[A-Za-z_][A-Za-z0-9_]*$")


class Flag(IntEnum):
    """A reported on/off state, for vehicles that code it (Raptor's parking brake: 1 off, 2 on)."""

    OFF = 0
    ON = 1


ENUMS: dict[str, type[IntEnum]] = {
    "gear": Gear,
    "blinker": Blinker,
    "headlight": Headlight,
    "wiper": Wiper,
    "mode": Mode,
    "state.gear": Gear,
    "state.blinker": Blinker,
    "state.headlight": Headlight,
    "state.wiper": Wiper,
    "state.mode": ReportedMode,
    "state.horn": Flag,
    "state.hand_brake": Flag,
}
# Sent enum values a map must cover (NO_COMMAND never: it means "leave as it is").
REQUIRED: dict[str, frozenset[int]] = {
    "gear": frozenset(Gear) - {Gear.NO_COMMAND},
    "blinker": frozenset({Blinker.OFF, Blinker.LEFT, Blinker.RIGHT}),
    "headlight": frozenset(Headlight) - {Headlight.NO_COMMAND},
    "wiper": frozenset(Wiper) - {Wiper.NO_COMMAND},
    "mode": frozenset(Mode) - {Mode.NO_COMMAND},
}


# --- the file --------------------------------------------------------------------------------


class SignalSpec(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """What one signal carries."""

    field: str | None = None
    value: _Finite | None = None
    scale: _Finite = 1.0
    """From 1e-9 to 1e9 in magnitude: a scale past either end reads a signal's whole range as
    zero, or as infinities."""
    offset: _Finite = 0.0
    invert: bool = False
    steering_ratio: bool = False
    degrees: bool = False
    map: dict[str, int] | None = None
    absolute: bool = False
    """Sent: the magnitude of the field (a speed or rate limit without a sign)."""
    sign_from_gear: bool = False
    """Received: a speed without a sign, negative while the vehicle reports Reverse (sent as
    its magnitude, by the simulated vehicle)."""
    floor: _Finite | None = None
    """Sent, with ``absolute``: the physical value is at least this (0 would mean no limit)."""
    default: _Finite | None = None
    """Sent, with ``absolute``: the physical value when the field is 0 or the command has none
    (a limit the stack left unset)."""
    sign: Literal["positive", "negative"] | None = None
    """Sent, with ``limit``: the field's magnitude when it has this sign and is under the limit,
    else the limit."""
    limit: _Finite | None = None
    engaged_only: bool = False
    """Sent, with ``value``: the constant only while engaged, neutral otherwise."""
    disengage: bool = False
    """Received, a ``fault.<name>`` bit: while it is set the vehicle is disengaged and the
    gateway stops the car (a critical fault)."""
    sign_from: list[str] | None = None
    """Received, a speed without a sign: the sign of these received targets (the wheel speeds)
    when they agree; when they do not (or all are 0), the gear's with ``sign_from_gear``."""


class ChecksumSpec(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The checksum signal of a message and its algorithm."""

    signal: str
    kind: ChecksumKind


class MessageSpec(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """One sent or received message."""

    message: str
    cycle_ms: _CycleMs
    command: CommandKind | None = None
    enable: str | None = None
    counter: str | None = None
    checksum: ChecksumSpec | None = None
    signals: dict[str, str | SignalSpec] = msgspec.field(default_factory=dict)
    stale_after_ms: _StaleMs | None = None
    """Received: overdue after this long without a good frame (default: 3 cycles)."""
    control_kinds: list[ControlKind] | None = None
    """Sent control messages: only for a gateway taking one of these control command kinds
    (default: any). One message may be mapped once per kind, with a layout for each."""
    when_disengaged: Literal["neutral", "zero", "silent"] = "neutral"
    """Sent: while not engaged send the frame with enable 0 and neutral values (constants
    kept), every signal neutral but the multiplexers (zero), or nothing (silent)."""


class DbcResource(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A DBC installed with a Python package (``importlib.resources``), not a path."""

    resource: str
    """The file's name in the package."""
    package: str = "vigateway.dbc"


class PlatformSpec(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """The ``[platform]`` table of a mapping."""

    name: str
    dbc: str | DbcResource
    """Path of the DBC, relative to the mapping file, or a package's file
    (``{ resource = "vigateway_dbw.dbc" }``); a config or ``--dbc`` may override it."""
    wheelbase_m: Annotated[float, msgspec.Meta(ge=0.5, le=20)] = 2.7
    steering_ratio: Annotated[float, msgspec.Meta(ge=0.1, le=100)] = 1.0
    wheel_radius_m: Annotated[float, msgspec.Meta(ge=0.05, le=5)] | None = None
    """The tyres' rolling radius: the wheel speeds (rad/s) become a second speed source for the
    plausibility monitor (none: the two are not compared)."""
    dbw_debounce: Annotated[int, msgspec.Meta(ge=0, le=1000)] = 3
    max_rejections: Annotated[int, msgspec.Meta(ge=1, le=1000)] = 3
    """Consecutive rejected frames of one message that make its report stale."""


class Geometry(msgspec.Struct, frozen=True, kw_only=True):
    """A vehicle's own geometry, over its mapping's (None: the mapping's)."""

    wheelbase_m: float | None = None
    steering_ratio: float | None = None
    wheel_radius_m: float | None = None


class MappingSpec(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A mapping file."""

    platform: PlatformSpec
    tx: list[MessageSpec] = msgspec.field(default_factory=list)
    rx: list[MessageSpec] = msgspec.field(default_factory=list)
