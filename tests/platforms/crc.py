"""An independent CRC for the tests: checksums recomputed bit by bit, not by the code under test."""

from __future__ import annotations


def crc8_j1850_bitwise(data: bytes) -> int:
    """An independent, bit-at-a-time CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xorout 0xFF)."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF
