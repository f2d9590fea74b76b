"""A loaded mapping at run time: each message's codec, and the vehicle's whole mapping.

A codec turns a command's fields into its message's signals and the vehicle's signals into
reports, through the DBC, as its mapping entry says.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cantools
from cantools.database.can import Message, Signal

from vigateway.platforms.integrity import CHECKSUMS, ChecksumKind
from vigateway.platforms.mapping.encoding import EncodePlan
from vigateway.platforms.mapping.schema import (
    MessageSpec,
    PlatformSpec,
)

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


def raw_range(signal: Signal) -> tuple[float, float]:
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
    lo, hi = raw_range(signal)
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
        muxes = {s.multiplexer_signal for s in self._active if s.multiplexer_signal}
        self._plan = (
            None
            if muxes & set(self._engaged_constants)
            else EncodePlan.compile(message, self._active, {m: self._base[m] for m in muxes})
        )
        self._hold = self._plan is not None and self._holdable(counter)
        """Whether the payload is held: the same values give the same bytes but for the counter
        and the checksum, written into plain unsigned fields of their own."""
        self._held: tuple[tuple[object, ...], int] | None = None
        self._checksum_field = (1 << self._checksum_width) - 1

    def _holdable(self, counter: Signal | None) -> bool:
        if any(sig.is_float for sig in self._active):
            return False  # -0.0 == 0.0, but their bits differ: no key of values would do
        plain = [counter] if counter is not None else []
        if self.checksum_signal is not None:
            plain.append(self.message.get_signal_by_name(self.checksum_signal))
        return all(sig.scale == 1 and sig.offset == 0 and not sig.is_signed for sig in plain)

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
        Where the payload is held (zero-order hold: the same safe command, cycle after cycle),
        the bytes of the last values are reused, checked when they were made; only the counter
        and the checksum are written again.
        """
        physical = dict(self._base if enable else self._base_disengaged)
        if enable:
            physical.update(self._engaged_constants)
        if self.enable_signal:
            physical[self.enable_signal] = 1.0 if enable else 0.0
        count = counter % (1 << self.counter_bits) if self.counter_signal else 0
        if self.counter_signal:
            physical[self.counter_signal] = 0.0 if self._hold else float(count)
        for b in self.bindings:
            value = values.get(b.target)
            p = None if value is None else self._physical(b, value)
            if p is not None:
                physical[b.signal.name] = p
        if self.checksum_signal:
            physical[self.checksum_signal] = 0.0
        if self._hold:
            return self._held_encode(physical, enable, count)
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

    def _held_encode(self, physical: dict[str, float], enable: bool, count: int) -> bytes:
        """The held payload of ``physical`` (made and checked if new), counter and checksum."""
        assert self._plan is not None  # noqa: S101 (held only with a plan)
        key = (enable, *physical.values())
        if self._held is None or self._held[0] != key:
            data = self._encode(physical)
            self._verify(data, physical)
            self._held = (key, int.from_bytes(data, "little"))
        frame = self._held[1]
        if self.counter_signal:
            frame |= self._plan.place(self.counter_signal, count)
        data = frame.to_bytes(self.length, "little")
        if self.checksum_signal and self.checksum_kind is not ChecksumKind.NONE:
            value = CHECKSUMS[self.checksum_kind](data) & self._checksum_field  # bits are 0
            frame |= self._plan.place(self.checksum_signal, value)
            data = frame.to_bytes(self.length, "little")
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
            if self._plan is not None:
                return self._plan.encode(physical)
            return bytes(self.message.encode(physical, scaling=True, strict=True))
        except (cantools.database.EncodeError, ValueError, KeyError, OverflowError) as err:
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
