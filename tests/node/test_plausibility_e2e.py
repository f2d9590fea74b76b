"""A vehicle that does not obey: found by the plausibility monitor, stopped with hazards.

The simulated vehicle with ``[sim] unresponsive = true`` engages and reports as ever, fresh
counters and good checksums, but neither drives nor steers. The stack asks 1 m/s^2 and 0.1 rad;
the frames on the bus are recorded and decoded with the DBC. On the loop's virtual time.
"""

from __future__ import annotations

import dataclasses

import cantools
import pytest

from vigateway.messages import Blinker
from vigateway.safety.supervisor import COMFORTABLE_STOP, Phase, StopReason

from .harness import drive, recorded, running

pytestmark = [pytest.mark.asyncio, pytest.mark.looptime(start=1000)]
S = 1_000_000_000
FOUND = {StopReason.ACTUATOR_UNRESPONSIVE, StopReason.STEERING_UNRESPONSIVE}


async def test_an_unresponsive_vehicle_is_found_within_3_s_and_stopped_with_hazards() -> None:
    async with running(sim={"unresponsive": True}) as rig:
        db = cantools.database.load_file(rig.gateway.platform.mapping.dbc_path)  # type: ignore[attr-defined]
        with recorded(rig) as heard:
            rig.engage()
            async with rig.streaming(lambda: drive(speed=5.0, accel=1.0, steer=0.1)):
                await rig.until(lambda: bool(rig.gateway.supervisor.critical & FOUND), timeout=5)
                await rig.until(lambda: rig.ecu.model.blinker == Blinker.HAZARD, timeout=2)
        assert rig.gateway.supervisor.phase in (Phase.STOPPING, Phase.HOLDING)
        assert rig.gateway.supervisor.reason in FOUND
    frames = [(t, f) for t, f in heard.frames if f.arbitration_id in (0x100, 0x102)]
    decoded = [
        (t, f.arbitration_id, db.decode_message(f.arbitration_id, f.data, decode_choices=False))
        for t, f in frames
    ]
    engaged_at = next(t for t, i, d in decoded if i == 0x100 and d["EnableCmd"] == 1)
    asked = [(t, d["AccelCmd"]) for t, i, d in decoded if i == 0x100 and d["EnableCmd"] == 1]
    assert max(a for _, a in asked) > 0.9  # the stack's 1 m/s^2 went out
    # The finding, then the stop: from it on, no frame asks for acceleration.
    first_stop = next(t for t, a in asked if t > engaged_at and a < 0)
    assert first_stop - engaged_at <= 3 * S, (first_stop - engaged_at) / S
    assert all(a <= 0 for t, a in asked if t >= first_stop)
    hazards = next(t for t, i, d in decoded if i == 0x102 and d["BlinkerCmd"] == Blinker.HAZARD)
    assert hazards - engaged_at <= 3.5 * S, (hazards - engaged_at) / S


async def test_a_vehicle_that_obeys_raises_no_finding() -> None:
    async with running() as rig:
        await rig.engage_and_drive(seconds=5.0)
        assert rig.gateway.supervisor.phase is Phase.ACTIVE
        assert not any(k.startswith("implausible_") for k in rig.gateway.counts)


async def test_wheels_that_disagree_with_the_speed_are_found_and_stopped_comfortably() -> None:
    """``[sim] speed_mismatch``: the wheel speeds read twice the speed; the comfortable stop."""
    async with running(sim={"speed_mismatch": True}) as rig:
        g = rig.gateway
        db = cantools.database.load_file(g.platform.mapping.dbc_path)  # type: ignore[attr-defined]
        with recorded(rig) as heard:
            rig.engage()
            async with rig.streaming(lambda: drive(speed=5.0, accel=1.0)):
                await rig.until(lambda: StopReason.SPEED_MISMATCH in g.supervisor.critical, 5)
                found_at = rig.now_ns()
                await rig.until(lambda: rig.ecu.model.blinker == Blinker.HAZARD, timeout=2)
                await rig.until(lambda: g.supervisor.phase is Phase.HOLDING, timeout=20)
        assert g.supervisor.reason is StopReason.SPEED_MISMATCH
        assert g.supervisor.profile == COMFORTABLE_STOP
        assert g.counts["implausible_speed_mismatch"] == 1
    asked = [
        (t, db.decode_message(0x100, f.data, decode_choices=False)["AccelCmd"])
        for t, f in heard.frames
        if f.arbitration_id == 0x100
    ]
    braking = [a for t, a in asked if t > found_at]
    assert min(braking) >= -COMFORTABLE_STOP.decel_mps2 - 0.01  # never harder than comfortable
    assert min(braking) < -0.5  # and a stop it is


async def test_a_vehicle_at_the_worst_lag_the_margins_allow_raises_no_finding() -> None:
    """Twice the simulated actuator's lag (0.3 s, the property test's bound) and a steering
    lag six times its own: accelerating, braking hard, steering both ways; nothing is found."""
    async with running() as rig:
        model = rig.ecu.model
        model.params = dataclasses.replace(model.params, accel_tau_s=0.3, steer_tau_s=0.3)
        rig.engage()
        for speed, accel, steer in ((6.0, 2.0, 0.2), (2.0, -3.0, -0.2), (5.0, 1.5, 0.0)):
            await rig.stream(4.0, lambda s=speed, a=accel, st=steer: drive(s, a, st))  # type: ignore[misc]
        assert rig.gateway.supervisor.phase is Phase.ACTIVE
        assert not [k for k in rig.gateway.counts if k.startswith("implausible_")]
        assert model.velocity_mps > 3.0
