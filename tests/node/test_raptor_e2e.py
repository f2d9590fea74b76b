"""End to end on the Raptor kit: the gateway, the simulated kit, and the Raptor safety monitor.

The kit is New Eagle's DBC and vigateway's Raptor mapping; the monitor decodes every AKit_*
request with the DBC and checks it against rules restated from the DBC and the limits
(``tests/node/monitor.py``: ``RaptorMonitor``).
"""

from __future__ import annotations

import pytest

from tests.platforms.rig import RAPTOR_DBC
from vigateway.messages import Blinker, Gear, VehicleStateCommand, Wiper
from vigateway.safety.supervisor import Phase, StopReason

from .harness import drive, running
from .monitor import RaptorMonitor

pytestmark = [
    pytest.mark.asyncio,
    pytest.mark.looptime(start=1000),
    pytest.mark.skipif(
        not RAPTOR_DBC.exists(), reason=f"{RAPTOR_DBC} is absent (the shared real-data folder)"
    ),
]

RAPTOR = {"name": "raptor", "dbc": RAPTOR_DBC}


async def test_the_kit_engages_drives_stops_reverses_and_stops_on_stale_commands() -> None:
    # The simulated kit's tyres: its wheel speeds are compared with its speed, too.
    async with running(platform=RAPTOR | {"wheel_radius_m": 0.33}) as rig:
        assert isinstance(rig.monitor, RaptorMonitor)
        model = rig.ecu.model
        rig.engage()
        async with rig.streaming(lambda: drive(speed=3.0, accel=1.0, steer=0.05)):
            await rig.until(lambda: model.velocity_mps > 2.0)
            assert rig.gateway.platform.engaged
            assert model.steer_rad == pytest.approx(0.05, abs=0.01)
        # A stop asked for by the stack, then Reverse at standstill and back up.
        async with rig.streaming(lambda: drive(speed=0.0, accel=-2.0)):
            await rig.until(lambda: model.velocity_mps == 0.0)
            rig.client.send(VehicleStateCommand(gear=Gear.REVERSE, wiper=Wiper.LOW))
            await rig.until(lambda: model.gear == Gear.REVERSE)
        async with rig.streaming(lambda: drive(speed=-1.5, accel=1.0)):
            await rig.until(lambda: model.velocity_mps < -1.0)
        # The stack goes silent: the watchdog's smooth stop, hazards on, the kit held.
        await rig.until(lambda: rig.gateway.supervisor.phase is not Phase.ACTIVE, timeout=3)
        assert rig.gateway.supervisor.reason is StopReason.STALE_COMMANDS
        await rig.until(lambda: model.blinker == Blinker.HAZARD, timeout=3)
        await rig.until(lambda: model.velocity_mps == 0.0, timeout=10)
        assert model.gear == Gear.REVERSE

        def reported_still() -> bool:
            odometry = rig.gateway.platform.odometry
            return odometry is not None and odometry.value.velocity_mps == 0.0

        await rig.until(reported_still, timeout=2)  # the report follows within a cycle
        # The kit obeyed throughout: no plausibility finding, the wheel speeds compared too.
        assert not [k for k in rig.gateway.counts if k.startswith("implausible_")]
        frames = rig.monitor.frames
        assert frames["AKit_SteeringRequest"] > 0
        assert frames["DBW_WheelSpeedReport"] > 0


async def test_the_kit_reports_backwards_motion_from_its_wheel_speeds() -> None:
    async with running(platform=RAPTOR) as rig:
        model = rig.ecu.model
        rig.engage()
        rig.client.send(VehicleStateCommand(gear=Gear.REVERSE))
        async with rig.streaming(lambda: drive(speed=-1.5, accel=1.0)):
            await rig.until(lambda: model.velocity_mps < -1.0)
            rig.client.drain()
            odometry = await rig.client.wait_for("vehicle_odometry")
        assert odometry["velocity_mps"] < -0.5
