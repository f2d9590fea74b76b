"""Rolling counters and checksums of CAN messages, chosen per message in a mapping.

Checksums are computed over the frame's data bytes with the checksum signal's own bits set to
zero, so the checksum may sit anywhere in the frame; the result is truncated to the signal's
width. The algorithms:

- ``none``: no checksum (the signal, if any, is sent as 0 and not checked);
- ``xor8``: XOR of the bytes;
- ``sum8``: sum of the bytes modulo 256;
- ``sum8_inv``: 255 minus ``sum8`` (the ones' complement, as some DBW kits use);
- ``crc8_j1850``: CRC-8 SAE J1850 (polynomial 0x1D, initial value 0xFF, final XOR 0xFF; check
  value 0x4B for the ASCII bytes ``123456789``).

The CRC is written here because it is a 256-entry table and a loop: no library among the
project's dependencies provides it, and adding one for eight lines is not worth its upkeep.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import StrEnum


def _crc8_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_J1850 = _crc8_table(0x1D)


def crc8_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 of ``data``."""
    crc = 0xFF
    for byte in data:
        crc = _J1850[crc ^ byte]
    return crc ^ 0xFF


def xor8(data: bytes) -> int:
    """XOR of the bytes of ``data``."""
    result = 0
    for byte in data:
        result ^= byte
    return result


def sum8(data: bytes) -> int:
    """Sum of the bytes of ``data`` modulo 256."""
    return sum(data) & 0xFF


def sum8_inv(data: bytes) -> int:
    """255 minus the byte sum modulo 256."""
    return 0xFF - sum8(data)


class ChecksumKind(StrEnum):
    """The checksum algorithms a mapping can name."""

    NONE = "none"
    XOR8 = "xor8"
    SUM8 = "sum8"
    SUM8_INV = "sum8_inv"
    CRC8_J1850 = "crc8_j1850"


CHECKSUMS: dict[ChecksumKind, Callable[[bytes], int]] = {
    ChecksumKind.NONE: lambda _data: 0,
    ChecksumKind.XOR8: xor8,
    ChecksumKind.SUM8: sum8,
    ChecksumKind.SUM8_INV: sum8_inv,
    ChecksumKind.CRC8_J1850: crc8_j1850,
}


class RollingCounter:
    """An n-bit counter that wraps: ``next()`` gives 0, 1, ..., 2**bits - 1, 0, ..."""

    __slots__ = ("_modulus", "_value")

    def __init__(self, bits: int) -> None:
        if not 1 <= bits <= 32:
            msg = f"counter bits must be 1..32, got {bits}"
            raise ValueError(msg)
        self._modulus = 1 << bits
        self._value = self._modulus - 1

    @property
    def modulus(self) -> int:
        """The number of counter values."""
        return self._modulus

    def peek(self) -> int:
        """The value the next frame carries."""
        return (self._value + 1) % self._modulus

    def advance(self) -> None:
        """The frame with :meth:`peek`'s value went out."""
        self._value = self.peek()

    def next(self) -> int:
        """Advance and return the counter."""
        self.advance()
        return self._value


class CounterCheck:
    """Receive side of a rolling counter: each frame must carry the previous value + 1.

    A wrong value is reported once and the check follows the sender from there, so one skipped
    or repeated frame costs one rejection, and a frozen sender (the same counter again and again)
    is rejected every time.
    """

    __slots__ = ("_expected", "_modulus")

    def __init__(self, bits: int) -> None:
        self._modulus = 1 << bits
        self._expected: int | None = None

    def check(self, value: int) -> bool:
        """Take one received counter value; return whether it was the expected one.

        A negative value is no counter value: refused, and the next is still the one expected.
        """
        if value < 0:
            return False
        ok = self._expected is None or value == self._expected
        self._expected = (value + 1) % self._modulus
        return ok

    def reset(self) -> None:
        """Accept any value next (after a gap in reception)."""
        self._expected = None
