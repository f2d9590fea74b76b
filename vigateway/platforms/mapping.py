"""Vehicle mappings: a DBC file plus a TOML file that ties vehicle-interface fields to signals.

A mapping lists the messages the gateway sends (``[[tx]]``) and receives (``[[rx]]``). Each names
its DBC message, its cycle time, its integrity (rolling ``counter`` signal, ``checksum`` signal
and algorithm), the ``enable`` signal that is 1 while the DBW system is engaged, and what each
signal carries::

    [[tx]]
    message = "VGW_ControlCmd"
    command = "control"            # control | raw | state | heartbeat
    cycle_ms = 20
    enable = "EnableCmd"
    counter = "Counter"
    checksum = { signal = "Checksum", kind = "xor8" }
    signals.AccelCmd = "accel_mps2"                          # a field, as it is
    signals.SteerCmd = { field = "steer_rad", steering_ratio = true, degrees = true }
    signals.ReqType = { value = 1 }                          # a constant (a multiplexer)
    signals.GearReq = { field = "gear", map = { PARK = 1, REVERSE = 2, DRIVE = 4, ... } }

A signal's physical value (in the DBC's units) is ``field * scale * (-1 if invert) *
(steering_ratio if steering_ratio) * (180/pi if degrees) + offset`` (of ``|field|`` with
``absolute``); received values go the other way, and ``sign_from_gear`` makes a speed negative
while the vehicle reports Reverse.

Expressions real kits need, on sent signals (each checked at load):

- ``default = X`` (with ``absolute``): the physical value ``X`` when the field is 0 or the
  command carries none: a limit the stack left unset, where 0 would mean "no limit" (Raptor's
  steering rate);
- ``floor = X`` (with ``absolute``): the physical value is at least ``X``, also when the command
  carries no such field (the smallest limit the signal can tell from 0);
- ``sign = "positive" | "negative"`` with ``limit = L``: a limit chosen by the sign of the
  field (an acceleration): its magnitude when it has that sign and is below ``L``, else ``L``
  (Raptor's speed-mode acceleration and deceleration limits); the vehicle side reads it as a
  limit, not as the field;
- ``engaged_only = true`` (with ``value``): the constant only while engaged, neutral otherwise
  (blocking the driver's stalk and cruise buttons under autonomy).

On received signals, ``disengage = true`` makes a ``fault.<name>`` bit end automation: while it
is set the platform disengages and the gateway stops the car (``vehicle_fault``, critical), as a
driver override does. ``sign_from = [targets]`` on ``odometry.velocity_mps`` takes a signless
speed's direction from other received values, the wheel speeds, when they all agree (a car
rolling back in Drive reads as backwards), else from the gear (``sign_from_gear``).
``dbw.ready`` (the kit could be enabled) makes the enable handshake's feedback "ready and no
driver override" instead of ``dbw.engaged``.

A control message may be mapped once per control command kind, ``control_kinds = [...]`` (the
gateway's ``node.control_command`` picks the one it sends): a kit that steers by angle for
Ackermann commands and by ``curvature`` for high-level ones has a layout for each.

A message's ``when_disengaged = "zero"`` sends its disengaged frames with every signal neutral
(constants and floors too) but the multiplexers that fix its layout.

``map`` turns enum names into the vehicle's codes (and back, the first name of a code winning;
an enum field carried by several signals, such as low and high beam, is received as the highest
value they decode to). Unmapped signals are sent at their DBC initial value, or the value
nearest zero.

Fields of sent messages, by command kind: control ``accel_mps2 speed_mps steer_rad
steer_rate_radps jerk_mps3 rear_steer_rad curvature``; raw ``throttle brake steer rear_steer``;
state ``gear blinker headlight wiper horn hand_brake mode``. Targets of received signals:
``odometry.velocity_mps|front_wheel_angle_rad|rear_wheel_angle_rad``, ``state.gear|blinker|
headlight|wiper|horn|hand_brake|mode|fuel``, ``dbw.engaged``, ``dbw.driver_override``,
``fault.<name>`` and ``extra.<name>``.

Everything is checked when the mapping is loaded, against the DBC: a mistake is a
:class:`~vigateway.errors.ConfigError` naming the mapping file, the key and the DBC, with a
"did you mean" where a name is close.
"""

from __future__ import annotations

import difflib
import importlib.resources
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import Annotated, Literal

import cantools
import msgspec
from cantools.database.can import Message, Signal

from vigateway import typed_files
from vigateway.errors import ConfigError, DbcError
from vigateway.files import load_dbc
from vigateway.messages import Blinker, ControlKind, Gear, Headlight, Mode, ReportedMode, Wiper
from vigateway.platforms.integrity import CHECKSUMS, ChecksumKind

_Positive = Annotated[float, msgspec.Meta(gt=0)]
_Finite = Annotated[float, msgspec.Meta(ge=-1e9, le=1e9)]
"""A number a signal's value is computed with: finite and bounded (1e300 switches a rule off)."""
_CycleMs = Annotated[float, msgspec.Meta(ge=1, le=10_000)]
_StaleMs = Annotated[float, msgspec.Meta(ge=1, le=60_000)]
_MIN_SCALE = 1e-9
_MAX_SCALE = 1e9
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
_RX_OPEN = re.compile(r"^(fault|extra)\.[A-Za-z_][A-Za-z0-9_]*$")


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
_REQUIRED: dict[str, frozenset[int]] = {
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
    dbw_debounce: Annotated[int, msgspec.Meta(ge=0, le=1000)] = 3
    max_rejections: Annotated[int, msgspec.Meta(ge=1, le=1000)] = 3
    """Consecutive rejected frames of one message that make its report stale."""


class Geometry(msgspec.Struct, frozen=True, kw_only=True):
    """A vehicle's own geometry, over its mapping's (None: the mapping's)."""

    wheelbase_m: float | None = None
    steering_ratio: float | None = None


class MappingSpec(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A mapping file."""

    platform: PlatformSpec
    tx: list[MessageSpec] = msgspec.field(default_factory=list)
    rx: list[MessageSpec] = msgspec.field(default_factory=list)


# --- compiled --------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Conversion:
    """Linear field <-> physical conversion, or an enum code map."""

    factor: float = 1.0
    offset: float = 0.0
    codes: Mapping[int, int] | None = None
    """Enum value -> vehicle code."""
    names: Mapping[int, int] | None = None
    """Vehicle code -> enum value (the first enum value of each code)."""
    values: frozenset[int] = frozenset()
    """The enum's values: a code the map does not name must not read as one of them."""
    flag: bool = False
    """An on/off state: a code the map does not name is unknown (NaN)."""

    def to_physical(self, value: float) -> float | None:
        """The physical value for a field value; None for an enum value with no code."""
        if self.codes is not None:
            code = self.codes.get(int(value))
            return None if code is None else float(code)
        return value * self.factor + self.offset

    def from_physical(self, physical: float) -> float:
        """The field value of a physical value.

        A code the map does not name passes as it is (the safety core reports an unknown value
        as BAD_STATE and keeps the last), unless it would read as another enum value (Raptor's
        "fault" 3 as Headlight.HIGH): then it is made unknown, ``-1 - code``; an on/off state's
        unnamed code (Raptor's horn "SNA") is NaN.
        """
        if self.names is not None:
            code = round(physical)
            if code in self.names:
                return float(self.names[code])
            if self.flag:
                return math.nan
            return float(-1 - code if code in self.values else code)
        return (physical - self.offset) / self.factor


@dataclass(frozen=True, slots=True)
class Binding:
    """A signal bound to a field (or target), with its conversion."""

    signal: Signal
    target: str
    conversion: Conversion
    sign_from_gear: bool = False
    absolute: bool = False
    floor: float | None = None
    """Physical floor of the sent value (``SignalSpec.floor``)."""
    default: float | None = None
    """Physical value sent for a field of 0 or none (``SignalSpec.default``)."""
    sign: Literal["positive", "negative"] | None = None
    limit: float = 0.0
    """With ``sign``: the field's side and limit (``SignalSpec.sign``)."""
    disengage: bool = False
    """A received fault bit that ends automation (``SignalSpec.disengage``)."""
    sign_from: tuple[str, ...] = ()
    """Received targets whose agreeing sign is this speed's (``SignalSpec.sign_from``)."""

    def field_value(self, value: float | None) -> float | None:
        """The value the conversion takes: the field's, or the limit a ``sign`` picks."""
        if self.sign is not None:
            if value is not None and math.isfinite(value):
                magnitude = value if self.sign == "positive" else -value
                if 0 < magnitude < self.limit:
                    return magnitude
            return self.limit
        if value is None:
            return None
        return abs(value) if self.absolute or self.sign_from_gear else value


@dataclass(frozen=True, slots=True)
class DecodedFrame:
    """A received frame after its integrity checks."""

    values: dict[str, float]
    enable: bool | None
    counter: int | None
    checksum_ok: bool


class EncodeMismatchError(Exception):
    """The encoded frame decodes to something other than what was meant: it is not sent."""


def _raw_range(signal: Signal) -> tuple[float, float]:
    """Physical range that the signal's bits can hold."""
    if signal.is_float:
        return -math.inf, math.inf
    if signal.is_signed:
        lo, hi = -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
    else:
        lo, hi = 0, (1 << signal.length) - 1
    a, b = lo * signal.scale + signal.offset, hi * signal.scale + signal.offset
    return min(a, b), max(a, b)


def physical_range(signal: Signal) -> tuple[float, float]:
    """The range a value of ``signal`` is clamped to: the DBC's, within what the bits hold."""
    lo, hi = _raw_range(signal)
    if signal.minimum is not None:
        lo = max(lo, signal.minimum)
    if signal.maximum is not None:
        hi = min(hi, signal.maximum)
    return lo, hi


def _whole(value: float) -> int:
    """A counter's or checksum's received value.

    -1 for a float signal's NaN or infinity: no counter or checksum is negative, the frame is
    refused.
    """
    return round(value) if math.isfinite(value) else -1


def _signal_bits(signal: Signal) -> list[int]:
    """The frame bit positions of ``signal``, least significant first."""
    bits = []
    pos = signal.start
    for _ in range(signal.length):
        bits.append(pos)
        if signal.byte_order == "little_endian":
            pos += 1
        elif pos % 8 == 0:
            pos += 15  # Motorola: from the lowest bit of a byte to the highest of the next
        else:
            pos -= 1
    # Intel signals start at their least significant bit, Motorola ones at their most.
    return bits if signal.byte_order == "little_endian" else bits[::-1]


def _signal_mask(signal: Signal, length: int) -> bytes:
    """The bytes of a frame with only ``signal``'s bits set."""
    mask = bytearray(length)
    for pos in _signal_bits(signal):
        mask[pos // 8] |= 1 << (pos % 8)
    return bytes(mask)


def _neutral(signal: Signal) -> float:
    if isinstance(signal.initial, int | float):
        return float(signal.initial) * signal.scale + signal.offset
    lo, hi = physical_range(signal)
    return min(max(lo, 0.0), hi)


class MessageCodec:
    """Encodes and decodes one mapped message, with its counter, checksum and enable bit.

    The gateway encodes the messages it sends and decodes those it receives; the simulated
    vehicle does the opposite with the same codecs, so both sides follow one mapping.
    """

    def __init__(
        self,
        spec: MessageSpec,
        message: Message,
        bindings: list[Binding],
        constants: dict[str, float],
        engaged_constants: dict[str, float] | None = None,
    ) -> None:
        self.spec = spec
        self.message = message
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.is_extended: bool = message.is_extended_frame
        self.length: int = message.length
        self.cycle_ms = spec.cycle_ms
        self.bindings = bindings
        self.constants = constants
        self.enable_signal = spec.enable
        self.counter_signal = spec.counter
        counter = message.get_signal_by_name(spec.counter) if spec.counter else None
        self.counter_bits: int = counter.length if counter is not None else 0
        self.checksum_signal = spec.checksum.signal if spec.checksum else None
        self.checksum_kind = spec.checksum.kind if spec.checksum else ChecksumKind.NONE
        self._checksum_mask = b""
        self._checksum_width = 0
        self._checksum_bits: list[int] | None = None
        if self.checksum_signal is not None:
            sig = message.get_signal_by_name(self.checksum_signal)
            self._checksum_mask = _signal_mask(sig, self.length)
            self._checksum_width = sig.length
            if sig.scale == 1 and sig.offset == 0 and not sig.is_signed and not sig.is_float:
                # A plain unsigned field: the checksum is written into the bytes directly.
                self._checksum_bits = _signal_bits(sig)
        self._active = self._active_signals()
        neutral = {sig.name: _neutral(sig) for sig in self._active}
        self._engaged_constants = engaged_constants or {}
        # Engaged: constants, floors and the limits a sign picks when the command has no field.
        self._base = neutral | constants
        self._ranges = {b.signal.name: physical_range(b.signal) for b in bindings}
        for b in bindings:
            if b.sign is not None or b.floor is not None or b.default is not None:
                unset = b.floor is None and b.default is None
                start = self._physical(b, None if unset else 0.0)
                if start is not None:
                    self._base[b.signal.name] = start
        self._base_disengaged = dict(self._base)
        if spec.when_disengaged == "zero":
            muxes = {s.multiplexer_signal for s in self._active if s.multiplexer_signal}
            self._base_disengaged = neutral | {k: v for k, v in constants.items() if k in muxes}
        self._tolerance = {
            b.signal.name: abs(b.signal.scale) / 2 + 1e-9 for b in bindings if not b.signal.is_float
        }
        self.targets = frozenset(b.target for b in bindings)

    def _active_signals(self) -> list[Signal]:
        """The signals to encode: all, or those of the multiplexer values fixed by constants."""
        active = []
        for sig in self.message.signals:
            mux = sig.multiplexer_signal
            if mux is not None and sig.multiplexer_ids is not None:
                chosen = self.constants.get(mux)
                if chosen is None or round(chosen) not in sig.multiplexer_ids:
                    continue
            active.append(sig)
        return active

    def checksum(self, data: bytes) -> int:
        """The checksum of a frame, computed with the checksum signal's bits cleared."""
        cleared = bytes(b & ~m & 0xFF for b, m in zip(data, self._checksum_mask, strict=True))
        value = CHECKSUMS[self.checksum_kind](cleared)
        return value & ((1 << self._checksum_width) - 1)

    def corrupt_checksum(self, data: bytes) -> bytes:
        """The frame with its checksum bits inverted (fault injection); as it is without one."""
        if not self._checksum_mask:
            return data
        return bytes(b ^ m for b, m in zip(data, self._checksum_mask, strict=True))

    def encode(self, values: Mapping[str, float], *, enable: bool, counter: int) -> bytes:
        """Encode field values (clamped to each signal's range) with integrity fields.

        Raises :class:`EncodeMismatchError` when the bytes do not decode back to the values.
        """
        physical = dict(self._base if enable else self._base_disengaged)
        if enable:
            physical.update(self._engaged_constants)
        if self.enable_signal:
            physical[self.enable_signal] = 1.0 if enable else 0.0
        if self.counter_signal:
            physical[self.counter_signal] = float(counter % (1 << self.counter_bits))
        for b in self.bindings:
            value = values.get(b.target)
            p = None if value is None else self._physical(b, value)
            if p is not None:
                physical[b.signal.name] = p
        if self.checksum_signal:
            physical[self.checksum_signal] = 0.0
        data = self._encode(physical)
        if self.checksum_signal and self.checksum_kind is not ChecksumKind.NONE:
            value = self.checksum(data)
            physical[self.checksum_signal] = float(value)
            if self._checksum_bits is None:
                data = self._encode(physical)
            else:
                frame = bytearray(data)  # the checksum bits are 0 in the first encoding
                for k, pos in enumerate(self._checksum_bits):
                    if value >> k & 1:
                        frame[pos // 8] |= 1 << (pos % 8)
                data = bytes(frame)
        self._verify(data, physical)
        return data

    def _physical(self, b: Binding, value: float | None) -> float | None:
        """The physical value a binding sends for a field value (None: nothing to send)."""
        field = b.field_value(value)
        if b.default is not None and not field:
            p: float | None = b.default
        else:
            p = None if field is None else b.conversion.to_physical(field)
        if p is None or not math.isfinite(p):
            return None
        if b.floor is not None:
            p = max(p, b.floor)
        lo, hi = self._ranges[b.signal.name]
        return min(max(lo, p), hi)

    def _encode(self, physical: dict[str, float]) -> bytes:
        try:
            return bytes(self.message.encode(physical, scaling=True, strict=True))
        except (cantools.database.EncodeError, ValueError, KeyError) as err:
            msg = f"{self.name}: {err}"
            raise EncodeMismatchError(msg) from err

    def _decode(self, data: bytes) -> dict[str, float]:
        raw = self.message.decode(data, decode_choices=False, scaling=True)
        assert isinstance(raw, dict)  # noqa: S101 (not a container message: checked at load)
        return {k: float(v) for k, v in raw.items() if isinstance(v, int | float)}

    def _verify(self, data: bytes, physical: dict[str, float]) -> None:
        """Judge the bytes sent: decode them and compare with what was meant."""
        back = self._decode(data)
        exact = [n for n in (self.enable_signal, self.counter_signal, self.checksum_signal) if n]
        for name, tol in [*self._tolerance.items(), *((n, 0.0) for n in exact)]:
            got = back[name]
            if abs(got - physical[name]) > tol:
                msg = f"{self.name}.{name}: meant {physical[name]}, the bytes say {got}"
                raise EncodeMismatchError(msg)

    def decode(self, data: bytes) -> DecodedFrame:
        """Decode a frame of the right length; integrity is reported, not enforced."""
        raw = self._decode(data)
        values: dict[str, float] = {}
        for b in self.bindings:
            if b.signal.name not in raw or b.sign is not None:
                continue  # a limit picked by the field's sign is not the field
            physical, conversion = raw[b.signal.name], b.conversion
            if conversion.names is not None and not math.isfinite(physical):
                value = math.nan  # a float signal's NaN or infinity names no code: unknown
            else:
                value = conversion.from_physical(physical)
            if b.conversion.codes is not None and b.target in values:
                # One enum field in several signals (low and high beam): the highest wins.
                value = max(value, values[b.target])
            values[b.target] = value
        enable = bool(raw[self.enable_signal]) if self.enable_signal else None
        counter = _whole(raw[self.counter_signal]) if self.counter_signal else None
        ok = True
        if self.checksum_signal and self.checksum_kind is not ChecksumKind.NONE:
            ok = _whole(raw[self.checksum_signal]) == self.checksum(data)
        return DecodedFrame(values, enable, counter, ok)


@dataclass(frozen=True)
class VehicleMapping:
    """A loaded, validated mapping: its platform settings and the codecs of its messages."""

    path: Path
    dbc_path: Path
    platform: PlatformSpec
    tx: tuple[MessageCodec, ...]
    rx: tuple[MessageCodec, ...]

    def tx_fields(self, kind: str) -> frozenset[str]:
        """The fields of a command kind that some sent message carries."""
        return frozenset(b.target for c in self.tx if c.spec.command == kind for b in c.bindings)

    def tx_codes(self, field: str) -> frozenset[int]:
        """The enum values of a sent state field that the vehicle has a code for."""
        out: set[int] = set()
        for c in self.tx:
            for b in c.bindings:
                if b.target == field and b.conversion.codes is not None:
                    out.update(b.conversion.codes)
        return frozenset(out)


# --- loading ---------------------------------------------------------------------------------


class _Loader:
    def __init__(self, path: Path, dbc_name: str) -> None:
        self.path = path
        self.dbc_name = dbc_name

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(message, path=str(self.path), key=key)

    def close(self, name: str, known: list[str]) -> str:
        hint = difflib.get_close_matches(name, known, n=1)
        return f" (did you mean {hint[0]!r}?)" if hint else ""

    def unique(self, spec: MappingSpec) -> None:
        """Each message is mapped once; a control message once per control command kind."""
        seen: dict[str, tuple[str, frozenset[str] | None]] = {}  # first key, kinds (None: all)
        keyed = [(f"tx[{i}]", m) for i, m in enumerate(spec.tx)]
        keyed += [(f"rx[{i}]", m) for i, m in enumerate(spec.rx)]
        for key, message in keyed:
            if message.control_kinds is not None:
                if message.command != "control":
                    raise self.error(f"{key}.control_kinds", "only control messages have this key")
                if not message.control_kinds:
                    raise self.error(f"{key}.control_kinds", "name at least one control kind")
            kinds = None if message.control_kinds is None else frozenset(message.control_kinds)
            earlier = seen.get(message.message)
            if earlier is None:
                seen[message.message] = (key, kinds)
                continue
            where, taken = earlier
            if kinds is None or taken is None or kinds & taken:
                both = "" if kinds is None or taken is None else ", ".join(sorted(kinds & taken))
                raise self.error(
                    f"{key}.message",
                    f"message {message.message!r} is already mapped at {where}"
                    + (f" for {both}" if both else ""),
                )
            seen[message.message] = (where, taken | kinds)

    def message(self, db: cantools.database.can.Database, key: str, name: str) -> Message:
        try:
            return db.get_message_by_name(name)
        except KeyError:
            known = [m.name for m in db.messages]
            raise self.error(
                key, f"no message {name!r} in {self.dbc_name}{self.close(name, known)}"
            ) from None

    def signal(self, message: Message, key: str, name: str) -> Signal:
        try:
            return message.get_signal_by_name(name)
        except KeyError:
            known = [s.name for s in message.signals]
            raise self.error(
                key,
                f"no signal {name!r} in message {message.name!r} of {self.dbc_name}"
                f"{self.close(name, known)}",
            ) from None

    def fits(self, signal: Signal, key: str, value: float, what: str, *, dbc_range: bool) -> None:
        # What is sent must fit the DBC's range (strict encoding); what is received only the
        # bits, since a DBC's declared range can be narrower than its own value table.
        lo, hi = physical_range(signal) if dbc_range else _raw_range(signal)
        if not lo - 1e-9 <= value <= hi + 1e-9:
            raise self.error(
                key,
                f"{what} {value:g} does not fit signal {signal.name!r} of {self.dbc_name} "
                f"(range {lo:g} .. {hi:g})",
            )

    def codec(
        self,
        db: cantools.database.can.Database,
        spec: MessageSpec,
        key: str,
        *,
        tx: bool,
        platform: PlatformSpec,
    ) -> MessageCodec:
        message = self.message(db, f"{key}.message", spec.message)
        if tx and spec.command is None:
            raise self.error(
                f"{key}.command",
                "a sent message needs command = 'control' | 'raw' | 'state' | 'heartbeat'",
            )
        if not tx:
            for attr in ("command", "enable"):
                if getattr(spec, attr) is not None:
                    raise self.error(f"{key}.{attr}", "only sent messages have this key")
        for attr in ("enable", "counter"):
            name = getattr(spec, attr)
            if name is not None:
                self.signal(message, f"{key}.{attr}", name)
        if spec.checksum is not None:
            self.signal(message, f"{key}.checksum.signal", spec.checksum.signal)
        bindings: list[Binding] = []
        constants: dict[str, float] = {}
        engaged_constants: dict[str, float] = {}
        allowed = TX_FIELDS[spec.command] if tx and spec.command else RX_TARGETS
        for sig_name, raw_spec in spec.signals.items():
            skey = f"{key}.signals.{sig_name}"
            signal = self.signal(message, skey, sig_name)
            sspec = SignalSpec(field=raw_spec) if isinstance(raw_spec, str) else raw_spec
            if (sspec.field is None) == (sspec.value is None):
                raise self.error(skey, "give exactly one of field or value")
            self.expressions(signal, sspec, skey, tx=tx)
            if sspec.value is not None:
                self.fits(signal, f"{skey}.value", sspec.value, "value", dbc_range=True)
                (engaged_constants if sspec.engaged_only else constants)[sig_name] = sspec.value
                continue
            target = sspec.field
            assert target is not None  # noqa: S101 (checked just above)
            if target not in allowed and (tx or not _RX_OPEN.match(target)):
                kind = f"{spec.command} messages" if tx else "received messages"
                known = sorted(allowed)
                raise self.error(
                    f"{skey}.field",
                    f"unknown field {target!r} for {kind}{self.close(target, known)}",
                )
            bindings.append(
                Binding(
                    signal,
                    target,
                    self.conversion(signal, sspec, target, skey, platform),
                    sign_from_gear=sspec.sign_from_gear,
                    absolute=sspec.absolute,
                    floor=sspec.floor,
                    default=sspec.default,
                    sign=sspec.sign,
                    limit=sspec.limit or 0.0,
                    disengage=sspec.disengage,
                    sign_from=tuple(sspec.sign_from or ()),
                )
            )
        return MessageCodec(spec, message, bindings, constants, engaged_constants)

    def expressions(self, signal: Signal, spec: SignalSpec, key: str, *, tx: bool) -> None:
        """Check a signal's expressions: each needs its companions and fits the signal."""
        used = [
            name
            for name, on in (
                ("floor", spec.floor is not None),
                ("default", spec.default is not None),
                ("sign", spec.sign is not None),
                ("limit", spec.limit is not None),
                ("engaged_only", spec.engaged_only),
            )
            if on
        ]
        if used and not tx:
            raise self.error(f"{key}.{used[0]}", "only sent signals have this key")
        if spec.disengage and (tx or not (spec.field or "").startswith("fault.")):
            raise self.error(f"{key}.disengage", "only received fault.<name> signals disengage")
        if spec.sign_from is not None and (tx or spec.field != "odometry.velocity_mps"):
            raise self.error(f"{key}.sign_from", "only a received odometry.velocity_mps takes it")
        for name, bound in (("floor", spec.floor), ("default", spec.default)):
            if bound is None:
                continue
            if not spec.absolute or spec.field is None:
                raise self.error(f"{key}.{name}", f"a {name} needs a field and absolute = true")
            if not bound > 0:
                raise self.error(f"{key}.{name}", f"must be > 0, got {bound:g}")
            self.fits(signal, f"{key}.{name}", bound, name, dbc_range=True)
        if (spec.sign is None) != (spec.limit is None):
            missing = "limit" if spec.limit is None else "sign"
            raise self.error(f"{key}.{used[0]}", f"sign and limit go together: give {missing}")
        if spec.limit is not None:
            if spec.field is None or spec.absolute or spec.map is not None:
                raise self.error(f"{key}.limit", "sign/limit need a number field, not absolute")
            if not spec.limit > 0:
                raise self.error(f"{key}.limit", f"must be > 0, got {spec.limit:g}")
        if spec.engaged_only and spec.value is None:
            raise self.error(f"{key}.engaged_only", "engaged_only needs a value")

    def _check_scale(self, scale: float, factor: float, key: str) -> None:
        """A scale that reads a signal's whole range as zero, or as infinities, is an error.

        A speed that reads 0 at 4.7 m/s lets a shift to Park through.
        """
        if factor == 0:
            raise self.error(f"{key}.scale", "must not be 0")
        if not _MIN_SCALE <= abs(scale) <= _MAX_SCALE:
            msg = f"must be from {_MIN_SCALE:g} to {_MAX_SCALE:g} in magnitude, got {scale!r}"
            raise self.error(f"{key}.scale", msg)

    def conversion(
        self, signal: Signal, spec: SignalSpec, target: str, key: str, platform: PlatformSpec
    ) -> Conversion:
        enum = ENUMS.get(target)
        if spec.map is not None and enum is None:
            raise self.error(f"{key}.map", f"{target!r} is not an enum field: no map")
        if enum is not None:
            codes: dict[int, int] = {}
            if spec.map is None:
                codes = {int(m): int(m) for m in enum}
            else:
                for name, code in spec.map.items():
                    try:
                        member = enum[name]
                    except KeyError:
                        known = [m.name for m in enum]
                        raise self.error(
                            f"{key}.map.{name}",
                            f"not a {enum.__name__} value{self.close(name, known)}; "
                            f"known: {', '.join(known)}",
                        ) from None
                    codes[int(member)] = code
            for value, code in codes.items():
                self.fits(
                    signal,
                    f"{key}.map",
                    code,
                    f"code of {enum(value).name}",
                    dbc_range=not target.startswith("state."),
                )
            required = _REQUIRED.get(target, frozenset())
            missing = sorted(required - set(codes))
            if missing and spec.map is not None:
                names = ", ".join(enum(v).name for v in missing)
                raise self.error(f"{key}.map", f"no code for {names}")
            names_of: dict[int, int] = {}
            for value, code in codes.items():
                names_of.setdefault(code, value)
            return Conversion(
                codes=codes,
                names=names_of,
                values=frozenset(int(m) for m in enum),
                flag=enum is Flag,
            )
        factor = spec.scale * (-1.0 if spec.invert else 1.0)
        if spec.steering_ratio:
            factor *= platform.steering_ratio
        if spec.degrees:
            factor *= 180.0 / math.pi
        self._check_scale(spec.scale, factor, key)
        return Conversion(factor=factor, offset=spec.offset)


def _dbc_path(mapping: Path, dbc: str | DbcResource) -> Path:
    """Where the DBC a mapping names is: beside the mapping, or in its package."""
    if isinstance(dbc, str):
        return Path(os.path.normpath(mapping.parent / dbc))
    try:
        ref = importlib.resources.files(dbc.package) / dbc.resource
    except ModuleNotFoundError as err:
        msg = f"no package {dbc.package!r} for the DBC resource {dbc.resource!r}"
        raise ConfigError(msg, path=str(mapping), key="platform.dbc.package") from err
    if not isinstance(ref, Path):  # pragma: no cover - an installed package is on a file system
        msg = f"{dbc.package}/{dbc.resource}: the package is not on a file system"
        raise ConfigError(msg, path=str(mapping), key="platform.dbc")
    return ref


def load_mapping(
    path: str | Path,
    dbc: str | Path | None = None,
    *,
    geometry: Geometry | None = None,
    control_kind: ControlKind = "ackermann",
) -> VehicleMapping:
    """Load and validate a mapping file.

    ``dbc`` overrides the DBC path it names, ``geometry`` the wheelbase and steering ratio of
    its ``[platform]`` table (a vehicle's own, from its config); ``control_kind`` is the
    gateway's control command kind, which picks the sent messages mapped for it.
    """
    path = Path(path)
    spec = typed_files.read(path, MappingSpec)
    if geometry is not None:
        changes = {k: v for k, v in msgspec.structs.asdict(geometry).items() if v is not None}
        spec = msgspec.structs.replace(
            spec, platform=msgspec.structs.replace(spec.platform, **changes)
        )
    dbc_path = Path(dbc) if dbc is not None else _dbc_path(path, spec.platform.dbc)
    try:
        db = load_dbc(dbc_path, strict=True)
    except DbcError as err:
        hint = "" if dbc_path.exists() else " (set [platform] dbc in the config, or give --dbc)"
        raise ConfigError(f"{err}{hint}", path=str(path), key="platform.dbc") from err
    loader = _Loader(path, dbc_path.name)
    loader.unique(spec)
    tx = tuple(
        loader.codec(db, m, f"tx[{i}]", tx=True, platform=spec.platform)
        for i, m in enumerate(spec.tx)
        if m.control_kinds is None or control_kind in m.control_kinds
    )
    rx = tuple(
        loader.codec(db, m, f"rx[{i}]", tx=False, platform=spec.platform)
        for i, m in enumerate(spec.rx)
    )
    received = {b.target for c in rx for b in c.bindings}
    for i, codec in enumerate(rx):
        for b in codec.bindings:
            missing = [t for t in b.sign_from if t not in received]
            if missing:
                key = f"rx[{i}].signals.{b.signal.name}.sign_from"
                raise loader.error(key, f"no received signal carries {missing[0]!r}")
    return VehicleMapping(path, dbc_path, spec.platform, tx, rx)
