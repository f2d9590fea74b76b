"""A sent message's encoding, compiled once: each signal's raw value shifted into its place.

The gateway encodes the same few messages every cycle with the same signals. cantools'
``Message.encode(strict=True)`` checks the names and ranges of its input and packs through
bitstruct's format strings on every call; a plan does the same work with what it can decide
once decided once. Each raw value comes from the signal's own cantools conversion (so the
rounding is cantools'), the range checks are those of cantools' strict mode, and the packing is
two integer ORs: Intel signals into the frame read as a little-endian integer, Motorola ones
into the frame read big-endian (a Motorola signal's bits are contiguous there). The plan's bytes
equal ``Message.encode`` for every input, or both refuse it
(``tests/platforms/test_encoding.py``, a property over random layouts and the project's
mappings).

A message a plan does not cover (a container, signals that overlap or run past the frame) has
none, and is encoded by cantools.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from cantools.database.can import Message, Signal


class PlanRefusedError(ValueError):
    """The values cannot be encoded (what cantools' strict mode or its packing refuses)."""


@dataclass(frozen=True, slots=True)
class _Field:
    name: str
    to_raw: Callable[[float], int | float]
    shift: int
    mask: int
    lo: float
    """The scaled value's lowest allowed (cantools' tolerance included), or -inf."""
    hi: float
    raw_lo: int
    raw_hi: int
    choices: frozenset[int]
    """Raw values named by the signal's choices: exempt from the range check, as in cantools."""
    float_format: str | None
    """``>f`` or ``>d`` for a float signal."""
    big_endian: bool


def _field(signal: Signal, length: int) -> _Field:
    big = signal.byte_order == "big_endian"
    if big:
        msb = 8 * (signal.start // 8) + (7 - signal.start % 8)  # from the first byte's MSB
        shift = 8 * length - msb - signal.length
    else:
        shift = signal.start
    tolerance = abs(signal.conversion.scale) * 1e-6
    if signal.is_signed:
        raw_lo, raw_hi = -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
    else:
        raw_lo, raw_hi = 0, (1 << signal.length) - 1
    choices: Mapping[int, object] = signal.conversion.choices or {}
    return _Field(
        name=signal.name,
        to_raw=signal.conversion.numeric_scaled_to_raw,
        shift=shift,
        mask=(1 << signal.length) - 1,
        lo=-math.inf if signal.minimum is None else signal.minimum - tolerance,
        hi=math.inf if signal.maximum is None else signal.maximum + tolerance,
        raw_lo=raw_lo,
        raw_hi=raw_hi,
        choices=frozenset(int(k) for k in choices),
        float_format=(">f" if signal.length == 32 else ">d") if signal.is_float else None,
        big_endian=big,
    )


def _float_bits(fmt: str, value: float) -> int:
    """The IEEE bits of ``value`` (too large for a single: infinity, as bitstruct's C cast)."""
    try:
        packed = struct.pack(fmt, value)
    except OverflowError:
        packed = struct.pack(fmt, math.copysign(math.inf, value))
    return int.from_bytes(packed, "big")


class EncodePlan:
    """One message's encoding of a fixed set of signals (a multiplexed message: one branch)."""

    def __init__(self, length: int, fields: Sequence[_Field], fixed: Mapping[str, float]) -> None:
        self.length = length
        self._fields = tuple(fields)
        self._names = frozenset(f.name for f in fields)
        self._fixed = tuple(fixed.items())
        self._by_name = {f.name: f for f in fields}

    @classmethod
    def compile(
        cls, message: Message, signals: Sequence[Signal], fixed: Mapping[str, float]
    ) -> EncodePlan | None:
        """The plan for ``signals`` of ``message``; None where cantools must encode.

        ``fixed``: the multiplexer values that chose ``signals`` (a frame with another value
        belongs to another branch: refused).
        """
        if message.is_container or not signals:
            return None
        length = message.length
        taken = 0
        fields = []
        for signal in signals:
            if signal.is_float and signal.length not in (32, 64):
                return None
            f = _field(signal, length)
            if f.shift < 0 or f.shift + signal.length > 8 * length:
                return None
            bits = f.mask << f.shift
            if f.big_endian:  # the same bits, numbered in the little-endian reading
                bits = int.from_bytes(bits.to_bytes(length, "big"), "little")
            if taken & bits:
                return None
            taken |= bits
            fields.append(f)
        return cls(length, fields, fixed)

    def place(self, name: str, raw: int) -> int:
        """The frame, read as a little-endian integer, with only ``raw`` in signal ``name``."""
        f = self._by_name[name]
        bits = (raw & f.mask) << f.shift
        if f.big_endian:
            return int.from_bytes(bits.to_bytes(self.length, "big"), "little")
        return bits

    def encode(self, physical: Mapping[str, float]) -> bytes:
        """The frame's bytes; :class:`PlanRefusedError` for what cantools would refuse."""
        if len(physical) != len(self._fields) or not self._names.issuperset(physical):
            unknown = sorted(set(physical) - self._names) or sorted(self._names - set(physical))
            msg = f"signals given and signals encoded differ: {unknown}"
            raise PlanRefusedError(msg)
        for name, value in self._fixed:
            if physical[name] != value:
                msg = f"{name}: {physical[name]} selects another branch than {value}"
                raise PlanRefusedError(msg)
        little = big = 0
        for f in self._fields:
            value = physical[f.name]
            raw = f.to_raw(value)
            if (value < f.lo or value > f.hi) and raw not in f.choices:
                msg = f"{f.name}: {value} is outside the signal's range"
                raise PlanRefusedError(msg)
            if f.float_format is not None:
                bits = _float_bits(f.float_format, raw)
            else:
                if not f.raw_lo <= raw <= f.raw_hi:
                    msg = f"{f.name}: raw value {raw} does not fit"
                    raise PlanRefusedError(msg)
                bits = int(raw) & f.mask
            if f.big_endian:
                big |= bits << f.shift
            else:
                little |= bits << f.shift
        if big:
            little |= int.from_bytes(big.to_bytes(self.length, "big"), "little")
        return little.to_bytes(self.length, "little")
