"""Counters and checksums."""

from __future__ import annotations

import pytest

from vigateway.platforms.integrity import (
    CHECKSUMS,
    ChecksumKind,
    CounterCheck,
    RollingCounter,
    crc8_j1850,
    sum8,
    sum8_inv,
    xor8,
)


def test_crc8_j1850_check_value() -> None:
    assert crc8_j1850(b"123456789") == 0x4B
    assert crc8_j1850(b"") == 0x00


def test_simple_checksums() -> None:
    data = bytes([0x01, 0x02, 0xFF, 0x10])
    assert xor8(data) == 0x01 ^ 0x02 ^ 0xFF ^ 0x10
    assert sum8(data) == (0x01 + 0x02 + 0xFF + 0x10) & 0xFF
    assert sum8_inv(data) == 0xFF - sum8(data)
    assert CHECKSUMS[ChecksumKind.NONE](data) == 0
    assert set(CHECKSUMS) == set(ChecksumKind)


def test_rolling_counter_wraps() -> None:
    counter = RollingCounter(2)
    assert [counter.next() for _ in range(6)] == [0, 1, 2, 3, 0, 1]
    assert counter.modulus == 4
    assert counter.peek() == 2
    assert counter.peek() == 2  # peeking does not advance
    counter.advance()
    assert counter.next() == 3
    with pytest.raises(ValueError, match="counter bits"):
        RollingCounter(0)


def test_counter_check_follows_the_sender() -> None:
    check = CounterCheck(4)
    assert check.check(5)  # the first value is taken as it is
    assert check.check(6)
    assert not check.check(8)  # one skipped: rejected once
    assert check.check(9)  # and followed from there
    assert not check.check(9)  # a frozen sender is rejected every time
    assert not check.check(9)
    assert check.check(10)
    assert check.check(11)
    check.reset()
    assert check.check(3)


def test_counter_check_wraps() -> None:
    check = CounterCheck(4)
    assert check.check(15)
    assert check.check(0)
