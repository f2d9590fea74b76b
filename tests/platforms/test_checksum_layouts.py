"""Checksums written into the bytes directly equal cantools' encoding, for any bit layout."""

from __future__ import annotations

from pathlib import Path

import cantools
import pytest

from vigateway.platforms.mapping import load_mapping

DBC = """VERSION ""
NS_ :
BS_:
BU_: A B
BO_ 256 M: 8 A
 SG_ Value : 8|16@1+ (0.5,0) [0|1000] "" B
 SG_ Counter : 32|4@1+ (1,0) [0|15] "" B
 SG_ Sum : {layout} (1,0) [0|{top}] "" B
"""

MAPPING = """
[platform]
name = "t"
dbc = "t.dbc"
[[tx]]
message = "M"
command = "control"
cycle_ms = 10
counter = "Counter"
checksum = {{ signal = "Sum", kind = "{kind}" }}
signals.Value = "speed_mps"
"""


@pytest.mark.parametrize(
    ("layout", "top"),
    [
        ("56|8@1+", 255),  # Intel, byte 7
        ("63|8@0+", 255),  # Motorola, byte 7
        ("7|8@0+", 255),  # Motorola, byte 0
        ("44|12@1+", 4095),  # Intel, across bytes
        ("43|12@0+", 4095),  # Motorola, across bytes 5-6
        ("60|4@1+", 15),  # a nibble
    ],
)
@pytest.mark.parametrize("kind", ["xor8", "sum8", "sum8_inv", "crc8_j1850"])
def test_patched_checksum_equals_cantools(tmp_path: Path, layout: str, top: int, kind: str) -> None:
    (tmp_path / "t.dbc").write_text(DBC.format(layout=layout, top=top))
    mapping_path = tmp_path / "m.toml"
    mapping_path.write_text(MAPPING.format(kind=kind))
    codec = load_mapping(mapping_path).tx[0]
    db = cantools.database.load_file(str(tmp_path / "t.dbc"))
    message = db.get_message_by_name("M")
    for i, speed in enumerate([0.0, 1.5, 123.0, 999.5]):
        data = codec.encode({"speed_mps": speed}, enable=False, counter=i)
        checksum = codec.checksum(data)
        expected = message.encode({"Value": speed, "Counter": i, "Sum": checksum})
        assert data == bytes(expected)
        assert codec.decode(data).checksum_ok
