"""The simulated vehicle model, stepped by hand."""

from __future__ import annotations

import math

import pytest

from vigateway.messages import Blinker, Gear, Headlight
from vigateway.sim.model import VehicleModel, VehicleParams


def drive(model: VehicleModel, seconds: float, dt: float = 0.01) -> None:
    for _ in range(round(seconds / dt)):
        model.step(dt)


def engaged(**kwargs: object) -> VehicleModel:
    return VehicleModel(gear=Gear.DRIVE, engage_requested=True, **kwargs)  # type: ignore[arg-type]


def test_accel_is_followed_with_lag() -> None:
    model = engaged()
    model.commands.accel_mps2 = 2.0
    drive(model, 0.15)  # one time constant
    assert 0.55 * 2.0 < model.accel_mps2 < 0.7 * 2.0
    drive(model, 2.0)
    assert model.accel_mps2 == pytest.approx(2.0, abs=1e-3)
    assert model.velocity_mps == pytest.approx(2.0 * 2.15 - 2.0 * 0.15, abs=0.1)


def test_speed_target_tracked_within_the_commanded_accel() -> None:
    model = engaged()
    model.commands.speed_mps = 10.0
    model.commands.accel_mps2 = 1.0
    drive(model, 3.0)
    assert model.accel_mps2 <= 1.0 + 1e-9
    drive(model, 20.0)
    assert model.velocity_mps == pytest.approx(10.0, abs=0.05)


def test_no_motion_against_the_gear() -> None:
    model = engaged()
    model.commands.accel_mps2 = -3.0
    drive(model, 1.0)
    assert model.velocity_mps == 0.0
    park = VehicleModel(gear=Gear.PARK, engage_requested=True)
    park.commands.accel_mps2 = 3.0
    drive(park, 1.0)
    assert park.velocity_mps == 0.0
    reverse = VehicleModel(gear=Gear.REVERSE, engage_requested=True)
    reverse.commands.speed_mps = 2.0
    drive(reverse, 10.0)
    assert reverse.velocity_mps == pytest.approx(-2.0, abs=0.05)


def test_disengaged_ignores_commands() -> None:
    model = VehicleModel(gear=Gear.DRIVE)
    model.commands.accel_mps2 = 3.0
    model.commands.steer_rad = 0.3
    drive(model, 1.0)
    assert (model.velocity_mps, model.steer_rad) == (0.0, 0.0)
    overridden = engaged(driver_override=True)
    overridden.commands.accel_mps2 = 3.0
    drive(overridden, 1.0)
    assert not overridden.dbw_engaged
    assert overridden.velocity_mps == 0.0


def test_steering_is_rate_limited() -> None:
    model = engaged()
    model.commands.steer_rad = 0.5
    drive(model, 0.1)
    assert model.steer_rad <= 0.1 * VehicleParams().max_steer_rate_radps + 1e-9
    drive(model, 2.0)
    assert model.steer_rad == pytest.approx(0.5, abs=1e-3)


def test_gear_changes_only_at_standstill_after_a_delay() -> None:
    model = engaged()
    model.commands.accel_mps2 = 2.0
    drive(model, 2.0)
    model.command_body("gear", Gear.REVERSE)
    drive(model, 1.0)
    assert model.gear == Gear.DRIVE  # moving: refused for now
    model.commands.accel_mps2 = -4.0
    drive(model, 3.0)
    # At standstill the pending request went through, and the car now backs up.
    assert model.gear == Gear.REVERSE
    assert model.velocity_mps < 0.0
    stuck = VehicleModel(stuck_gear=True)
    stuck.command_body("gear", Gear.DRIVE)
    drive(stuck, 2.0)
    assert stuck.gear == Gear.PARK


def test_body_follows_after_its_delay() -> None:
    model = engaged()
    model.command_body("blinker", Blinker.LEFT)
    model.command_body("headlight", Headlight.ON)
    model.command_body("horn", value=True)
    model.command_body("wiper", 0)  # NO_COMMAND changes nothing
    drive(model, 0.1)
    assert model.blinker == Blinker.OFF
    drive(model, 0.15)
    assert (model.blinker, model.headlight, model.horn) == (Blinker.LEFT, Headlight.ON, True)
    model.command_body("blinker", Blinker.RIGHT)
    model.command_body("blinker", Blinker.LEFT)  # withdrawn before it happened
    drive(model, 1.0)
    assert model.blinker == Blinker.LEFT


def test_kinematic_bicycle_turns_a_circle() -> None:
    params = VehicleParams(wheelbase_m=2.5)
    model = VehicleModel(params=params, gear=Gear.DRIVE, engage_requested=True)
    model.velocity_mps = 5.0
    model.steer_rad = 0.2
    model.commands.steer_rad = 0.2
    model.commands.accel_mps2 = 0.0
    radius = params.wheelbase_m / math.tan(0.2)
    drive(model, 2 * math.pi * radius / 5.0, dt=0.001)
    assert math.hypot(model.x_m, model.y_m) < 0.1  # back where it started
    assert model.fuel_pct < params.fuel_pct


def test_raw_commands_scale_the_limits() -> None:
    model = engaged()
    model.commands.throttle_pct = 50.0
    model.commands.raw_steer_pct = -50.0
    drive(model, 2.0)
    assert model.accel_mps2 == pytest.approx(0.5 * VehicleParams().max_accel_mps2, abs=1e-3)
    assert model.steer_rad == pytest.approx(-0.5 * VehicleParams().max_steer_rad, abs=1e-3)
    model.commands.throttle_pct = 0.0
    model.commands.brake_pct = 100.0
    drive(model, 5.0)
    assert model.velocity_mps == 0.0
    assert model.wheel_speed_radps == 0.0


def test_non_positive_steps_change_nothing() -> None:
    model = engaged()
    model.step(0.0)
    model.step(-1.0)
    assert model.t_s == 0.0
