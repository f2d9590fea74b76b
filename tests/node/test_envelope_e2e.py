"""The dynamics envelope on the bus: the frames a stack with a bug causes at 25 m/s, decoded.

The stack asks 0.3 rad and then -0.3 rad at 25 m/s (without the envelope: one 20 ms frame from 0
to 0.3 rad, 69 m/s^2 of lateral acceleration). The frames are recorded by another node on the
bus and decoded with cantools from the DBC, as a user would; the speed is the one the vehicle
reported in the frame before.
"""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import can
import cantools
import pytest

from tests.platforms.rig import RAPTOR_DBC
from vigateway.safety.supervisor import Phase

from .harness import Rig, drive, recorded, running

pytestmark = [pytest.mark.asyncio, pytest.mark.looptime(start=1000)]

NOMINAL_LAT_ACC_AT_25 = 4.5  # 5 m/s^2 at 20 m/s, 4 at 30: Autoware's nominal table
NOMINAL_LAT_JERK_AT_25 = 6.5  # 7 at 20, 6 at 30
LAG = 0.05
"""The speed the envelope saw is one report older than the one a frame is checked with."""


async def drive_then_swerve(rig: Rig) -> None:
    """Up to 25 m/s, then 0.3 rad for 2 s, then -0.3 rad for 2 s."""
    rig.engage()
    async with rig.streaming(lambda: drive(speed=25.0, accel=3.0)):
        await rig.until(lambda: rig.ecu.model.velocity_mps > 24.5, timeout=30)
    async with rig.streaming(lambda: drive(speed=25.0, accel=0.0, steer=0.3)):
        await asyncio.sleep(2.0)
    async with rig.streaming(lambda: drive(speed=25.0, accel=0.0, steer=-0.3)):
        await asyncio.sleep(2.0)
    assert rig.gateway.supervisor.phase is Phase.ACTIVE


def lateral(
    frames: list[tuple[int, can.Message]],
    dbc: Path,
    command: tuple[str, str],
    speed: tuple[str, str],
    angle_of: float,
    wheelbase_m: float,
) -> list[tuple[int, float]]:
    """(time, v^2 tan(d) / L) of each command frame sent at over 24 m/s, d and v decoded."""
    db = cantools.database.load_file(str(dbc), strict=False)
    ids = {db.get_message_by_name(name).frame_id: name for name, _ in (command, speed)}
    v = 0.0
    out = []
    for t, msg in frames:
        name = ids.get(msg.arbitration_id)
        if name is None:
            continue
        values = db.decode_message(msg.arbitration_id, bytes(msg.data), decode_choices=False)
        if name == speed[0]:
            v = float(values[speed[1]])
        elif v > 24.0:
            d = float(values[command[1]]) * angle_of
            out.append((t, v * v * math.tan(d) / wheelbase_m))
    return out


def check_envelope(samples: list[tuple[int, float]]) -> None:
    assert len(samples) > 150  # 4 s of 50 Hz frames at speed
    peak = max(abs(a) for _, a in samples)
    assert peak <= NOMINAL_LAT_ACC_AT_25 + LAG
    assert peak > 4.0  # the command acted, up to the limit
    # The change over any 100 ms stays within the lateral jerk.
    for i, (t0, a0) in enumerate(samples):
        for t1, a1 in samples[i + 1 :]:
            if t1 - t0 > 100_000_000:
                break
            assert abs(a1 - a0) <= NOMINAL_LAT_JERK_AT_25 * 0.1 + LAG


async def test_the_reference_car_at_25_mps_stays_within_the_envelope() -> None:
    async with running() as rig:
        with recorded(rig) as rec:
            await drive_then_swerve(rig)
        assert isinstance(rig.gateway.platform.wheelbase_m, float)
        samples = lateral(
            rec.frames,
            rig.gateway.platform.mapping.dbc_path,  # type: ignore[attr-defined]
            ("VGW_ControlCmd", "SteerAngleCmd"),
            ("VEH_Odometry", "VelocityMps"),
            1.0,
            2.8,
        )
        check_envelope(samples)
        counts = rig.gateway.counts
        assert counts["envelope_lateral_acceleration"] > 0
        assert counts["envelope_lateral_jerk"] > 0


@pytest.mark.skipif(
    not RAPTOR_DBC.exists(), reason=f"{RAPTOR_DBC} is absent (the shared real-data folder)"
)
async def test_the_raptor_kit_at_25_mps_stays_within_the_envelope() -> None:
    # The envelope acts on the tire angle; the kit's request is the steering wheel's, in
    # degrees, 14.8 times that (the mapping's ratio).
    async with running(platform={"name": "raptor", "dbc": RAPTOR_DBC}) as rig:
        with recorded(rig) as rec:
            await drive_then_swerve(rig)
        samples = lateral(
            rec.frames,
            RAPTOR_DBC,
            ("AKit_SteeringRequest", "AKit_SteeringWhlAngleReq"),
            ("DBW_Misc", "DBW_MiscVehicleSpeed"),
            math.radians(1.0) / 14.8,
            3.09,
        )
        check_envelope(samples)
