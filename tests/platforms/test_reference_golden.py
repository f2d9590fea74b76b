"""The reference protocol: its ids and limits restated, and golden frames both ways."""

from __future__ import annotations

import cantools
import pytest

from tests.platforms.crc import crc8_j1850_bitwise
from vigateway.platforms.mapping import MessageCodec, load_mapping

from .rig import ROOT

MAPPING = load_mapping(ROOT / "vigateway" / "platforms" / "mappings" / "reference.toml")
CODECS: dict[str, MessageCodec] = {c.name: c for c in MAPPING.tx + MAPPING.rx}


def test_ids_cycles_and_ranges() -> None:
    expected = {
        "VGW_ControlCmd": (0x100, 20),
        "VGW_RawCmd": (0x101, 20),
        "VGW_StateCmd": (0x102, 100),
        "VEH_Odometry": (0x200, 20),
        "VEH_StateReport": (0x201, 100),
        "VEH_Dbw": (0x202, 20),
        "VEH_WheelSpeeds": (0x203, 20),
    }
    assert {n: (c.frame_id, c.cycle_ms) for n, c in CODECS.items()} == expected
    assert all(not c.is_extended and c.length == 8 for c in CODECS.values())
    db = cantools.database.load_file(str(ROOT / "dbc" / "vigateway_dbw.dbc"))
    control = db.get_message_by_name("VGW_ControlCmd")
    accel = control.get_signal_by_name("AccelCmd")
    assert (accel.minimum, accel.maximum, accel.scale) == (-10, 10, 0.001)
    steer = control.get_signal_by_name("SteerAngleCmd")
    assert (steer.minimum, steer.maximum, steer.scale) == (-1, 1, 0.0001)
    assert all(c.counter_bits == 4 for c in CODECS.values())
    assert all(c.checksum_kind == "crc8_j1850" for c in CODECS.values())


GOLDEN = [
    (
        "VGW_ControlCmd",
        {"accel_mps2": 1.0, "steer_rad": 0.0, "steer_rate_radps": 0.0, "speed_mps": 0.0},
        True,
        0,
        "e80300000000085b",
    ),
    (
        "VGW_ControlCmd",
        {"accel_mps2": -2.5, "steer_rad": 0.25, "steer_rate_radps": 0.4, "speed_mps": 12.5},
        True,
        7,
        "3cf6c40971a2788a",
    ),
    (
        "VGW_RawCmd",
        {"throttle": 30.0, "brake": 0.0, "steer": -45.0},
        True,
        3,
        "1e00d301000030e8",
    ),
    (
        "VGW_StateCmd",
        {
            "gear": 1,
            "blinker": 4,
            "headlight": 2,
            "wiper": 2,
            "horn": 1,
            "hand_brake": 0,
            "mode": 1,
        },
        False,
        9,
        "4122050000009003",
    ),
    (
        "VEH_Odometry",
        {
            "odometry.velocity_mps": 13.37,
            "odometry.front_wheel_angle_rad": -0.05,
            "odometry.rear_wheel_angle_rad": 0.0,
        },
        False,
        1,
        "39050cfe000010c8",
    ),
    (
        "VEH_StateReport",
        {
            "state.gear": 2,
            "state.blinker": 1,
            "state.headlight": 3,
            "state.wiper": 14,
            "state.horn": 0,
            "state.hand_brake": 1,
            "state.mode": 4,
            "state.fuel": 55,
        },
        False,
        2,
        "12e31237000020f0",
    ),
]


@pytest.mark.parametrize(("name", "values", "enable", "counter", "golden"), GOLDEN)
def test_golden_frames(
    name: str, values: dict[str, float], enable: bool, counter: int, golden: str
) -> None:
    codec = CODECS[name]
    data = codec.encode(values, enable=enable, counter=counter)
    assert data.hex() == golden
    assert data[7] == crc8_j1850_bitwise(data[:7] + b"\0")
    back = codec.decode(bytes.fromhex(golden))
    assert back.checksum_ok
    assert back.counter == counter
    assert back.values == pytest.approx(values)
    if codec.enable_signal:
        assert back.enable is enable


def test_out_of_range_values_are_clamped_before_encoding() -> None:
    codec = CODECS["VGW_ControlCmd"]
    data = codec.encode(
        {"accel_mps2": 99.0, "steer_rad": -5.0, "steer_rate_radps": -9.0, "speed_mps": -99.0},
        enable=False,
        counter=15,
    )
    assert data.hex() == "1027f0d83028f4e4"
    assert codec.decode(data).values == pytest.approx(
        {"accel_mps2": 10.0, "steer_rad": -1.0, "steer_rate_radps": -2.48, "speed_mps": -40.0}
    )


def test_non_finite_values_are_never_encoded() -> None:
    codec = CODECS["VGW_ControlCmd"]
    data = codec.encode(
        {"accel_mps2": float("nan"), "speed_mps": float("inf")}, enable=True, counter=1
    )
    assert codec.decode(data).values == {
        "accel_mps2": 0.0,
        "steer_rad": 0.0,
        "steer_rate_radps": 0.0,
        "speed_mps": 0.0,
    }


def test_checksum_mask_matches_cantools() -> None:
    db = cantools.database.load_file(str(ROOT / "dbc" / "vigateway_dbw.dbc"))
    message = db.get_message_by_name("VEH_Odometry")
    zero = {s.name: 0 for s in message.signals}
    only_checksum = message.encode({**zero, "Checksum": 255}, scaling=False)
    codec = CODECS["VEH_Odometry"]
    assert codec.corrupt_checksum(bytes(8)) == bytes(only_checksum)
