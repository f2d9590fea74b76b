"""The control kinds besides Ackermann, the filters, and a crash: end to end on the virtual bus."""

from __future__ import annotations

import asyncio
import dataclasses
import math

import can
import pytest

from vigateway.messages import (
    AckermannControlCommand,
    Blinker,
    HighLevelControlCommand,
    RawControlCommand,
    VehicleControlCommand,
)
from vigateway.platforms.interface import FrameSender
from vigateway.safety.supervisor import Phase

from .harness import drive, loop_ns, running

pytestmark = [pytest.mark.asyncio, pytest.mark.looptime(start=1000)]


def _stamped(command: AckermannControlCommand, stamp_ns: int) -> AckermannControlCommand:
    return dataclasses.replace(command, stamp_ns=stamp_ns)


def high_level(speed: float, curvature: float) -> HighLevelControlCommand:
    return HighLevelControlCommand(loop_ns(), speed, curvature)


async def test_high_level_curvature_and_speed() -> None:
    async with running(node={"control_command": "high_level"}) as rig:
        rig.engage()
        await rig.stream(3.0, lambda: high_level(4.0, 0.05))
        sent = rig.ecu.last_decoded["VGW_ControlCmd"].values
        wheelbase = rig.gateway.platform.wheelbase_m
        assert sent["steer_rad"] == pytest.approx(math.atan(wheelbase * 0.05), abs=1e-3)
        assert sent["speed_mps"] == pytest.approx(4.0)
        # The controller: accel = gain * (target - measured), within the accel limits.
        measured = rig.gateway.sm.odometry.velocity_mps
        assert 0 < sent["accel_mps2"] <= 3.0
        assert sent["accel_mps2"] == pytest.approx(4.0 - measured, abs=0.3)
        assert rig.ecu.model.velocity_mps > 2.0
        # A curvature past what the wheels can do is held at the tire-angle limit.
        await rig.stream(0.3, lambda: high_level(4.0, 1.0))
        sent = rig.ecu.last_decoded["VGW_ControlCmd"].values
        assert sent["steer_rad"] == pytest.approx(0.331, abs=1e-4)


async def test_the_accel_filter_smooths_a_step() -> None:
    async with running(node={"accel_filter_hz": 1.0}) as rig:
        rig.engage()
        await rig.stream(0.5, lambda: drive(speed=5.0, accel=0.0))
        # Two commands 20 ms apart by their stamps (the filter's time, whatever the load).
        t = loop_ns()
        rig.client.send(_stamped(drive(speed=5.0, accel=0.0), t))
        rig.client.send(_stamped(drive(speed=5.0, accel=2.0), t + 20_000_000))
        await rig.until(
            lambda: rig.ecu.last_decoded["VGW_ControlCmd"].values["accel_mps2"] > 0, timeout=5
        )
        first = rig.ecu.last_decoded["VGW_ControlCmd"].values["accel_mps2"]
        alpha = 1 - math.exp(-0.02 * 2 * math.pi * 1.0)  # a step comes in slowly
        assert first == pytest.approx(2.0 * alpha, abs=0.002)
        # ... and arrives: however slowly the machine runs, the filtered value converges.
        async with rig.streaming(lambda: drive(speed=5.0, accel=2.0)):
            await rig.until(
                lambda: rig.ecu.last_decoded["VGW_ControlCmd"].values["accel_mps2"] > 1.95, 20
            )


async def test_a_basic_gateway_stops_with_basic_commands() -> None:
    async with running(node={"control_command": "basic"}) as rig:
        rig.engage()
        await rig.stream(2.0, lambda: VehicleControlCommand(loop_ns(), 1.0, 5.0))
        assert rig.ecu.model.velocity_mps > 1.0
        await rig.until(lambda: rig.gateway.supervisor.phase is Phase.STOPPING, timeout=2)
        await asyncio.sleep(0.8)
        earlier = rig.ecu.last_decoded["VGW_ControlCmd"].values["speed_mps"]
        await asyncio.sleep(0.3)
        later = rig.ecu.last_decoded["VGW_ControlCmd"].values
        assert later["speed_mps"] < earlier  # the stop profile, as VehicleControlCommands
        assert later["accel_mps2"] < 0
        assert rig.ecu.model.blinker == Blinker.HAZARD
        await rig.until(lambda: rig.ecu.model.velocity_mps == 0.0, timeout=10)


async def test_a_raw_gateway_stops_with_the_brake() -> None:
    async with running(node={"control_command": "raw"}) as rig:
        rig.engage()
        await rig.stream(1.5, lambda: RawControlCommand(loop_ns(), 40, 0, 12, 0))
        assert rig.ecu.model.velocity_mps > 0.5
        await rig.until(lambda: rig.gateway.supervisor.phase is not Phase.ACTIVE, timeout=2)
        await asyncio.sleep(0.5)
        sent = rig.ecu.last_decoded["VGW_RawCmd"].values
        assert sent["throttle"] == 0.0
        assert sent["brake"] > 0.0
        assert sent["steer"] == 12.0  # steering held
        await rig.until(lambda: rig.ecu.model.velocity_mps == 0.0, timeout=10)


async def test_a_crashed_task_leaves_the_vehicle_disengaged() -> None:
    state = {"crash": False}

    def wrap(send: FrameSender) -> FrameSender:
        def crash_once(frame: can.Message) -> None:
            if state["crash"]:
                state["crash"] = False
                raise RuntimeError("a bug in the TX path")
            send(frame)

        return crash_once

    async with running(wrap_send=wrap) as rig:
        rig.engage()
        await rig.stream(1.0)
        assert rig.ecu.model.dbw_engaged
        state["crash"] = True
        with pytest.raises(ExceptionGroup) as info:
            await asyncio.wait_for(rig.task, 5)
        assert info.group_contains(RuntimeError, match="a bug in the TX path")
        # The last attempt: disengaged frames went out.
        await asyncio.sleep(0.05)
        assert rig.ecu.last_decoded["VGW_ControlCmd"].enable is False
        assert not rig.gateway.platform.engaged
