"""A disengage asked while the car moves: the car is stopped first, then handed back.

The stack's ``mode_change_request`` MANUAL (or its ROS 2 equivalents, which reach the same
intake) at 4 m/s used to put the next frames in the disengaged state at 4 m/s, leaving the car
rolling with nobody's command. Now the stop plays (hazards on) and the disengage follows at
standstill; ``node.disengage_at_speed = "hand_over"`` keeps the old behaviour for kits whose
safety driver takes over.
"""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator

import pytest

from vigateway.messages import Blinker
from vigateway.safety.supervisor import Phase, StopReason

from .harness import Rig, drive, running

pytestmark = [pytest.mark.asyncio, pytest.mark.looptime(start=1000)]


@contextlib.asynccontextmanager
async def disengaged_at_speed(rig: Rig) -> AsyncIterator[None]:
    """Driving at over 4 m/s with the stack streaming, when it asks to disengage."""
    rig.engage()
    async with rig.streaming(lambda: drive(speed=5.0, accel=1.5)):
        await rig.until(lambda: rig.ecu.model.velocity_mps > 4.0)
        rig.client.disengage()
        yield


async def test_a_disengage_at_speed_stops_the_car_then_disengages_at_standstill() -> None:
    async with running() as rig, disengaged_at_speed(rig):
        model = rig.ecu.model
        await rig.until(lambda: rig.gateway.supervisor.phase is Phase.STOPPING, timeout=1)
        assert rig.gateway.supervisor.reason is StopReason.DISENGAGE_REQUEST
        assert rig.gateway.platform.engaged  # still by wire: the stop is being played
        assert model.dbw_engaged
        await rig.until(lambda: model.blinker == Blinker.HAZARD, timeout=2)
        speeds = []
        while rig.gateway.platform.engaged:
            speeds.append(model.velocity_mps)
            await rig.stream(0.02)
        # Handed back only at standstill, and the stack's commands do not resume it.
        assert speeds[0] > 3.5
        assert abs(model.velocity_mps) < 0.1
        await rig.stream(0.5)
        assert not rig.gateway.platform.engaged
        assert rig.gateway.supervisor.phase is Phase.HOLDING


async def test_an_engage_during_the_stop_withdraws_the_disengage() -> None:
    async with running() as rig, disengaged_at_speed(rig):
        await rig.until(lambda: rig.gateway.supervisor.phase is Phase.STOPPING, timeout=1)
        rig.client.engage()  # the stack changes its mind
        await rig.until(lambda: rig.gateway.supervisor.phase is Phase.ACTIVE, timeout=5)
        await rig.stream(1.0)
        assert rig.gateway.platform.engaged


async def test_hand_over_disengages_at_once() -> None:
    async with running(node={"disengage_at_speed": "hand_over"}) as rig, disengaged_at_speed(rig):
        await rig.until(lambda: not rig.gateway.platform.engaged, timeout=1)
        assert rig.ecu.model.velocity_mps > 3.5  # the safety driver's car now


async def test_a_disengage_at_standstill_is_at_once() -> None:
    async with running() as rig:
        rig.engage()
        await rig.stream(0.3, lambda: drive(speed=0.0, accel=0.0))
        assert rig.gateway.platform.engaged
        rig.client.disengage()
        await rig.until(lambda: not rig.gateway.platform.engaged, timeout=1)
        assert rig.gateway.supervisor.reason is None
