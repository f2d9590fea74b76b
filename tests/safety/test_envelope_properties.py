"""The envelope's invariants, for any commands, any measured speeds and angles, any step times."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    LongitudinalCommand,
    VehicleControlCommand,
)
from vigateway.safety.envelope import MAX_STEP_S, Envelope, EnvelopeConfig, Measured

L = 2.7
CFG = EnvelopeConfig(wheelbase_m=L)
TOL = 1e-9

angles = st.floats(-0.5, 0.5, allow_nan=False)
accels = st.floats(-3.0, 3.0, allow_nan=False)
speeds = st.floats(-40.0, 40.0, allow_nan=False)
measured_angles = st.one_of(st.none(), st.floats(-0.6, 0.6), st.just(math.nan))
steps_ns = st.integers(-5_000_000, 200_000_000)

step = st.tuples(angles, accels, speeds, measured_angles, steps_ns, st.booleans(), st.booleans())
"""Command angle, accel, measured speed, measured angle, step length, engaged, basic kind."""


def bounds_at(speed: float, *, transition: bool) -> tuple[float, float]:
    """The absolute angle and acceleration bounds at a speed."""
    v = abs(speed)
    angle = CFG.steer_rad.at(v)
    lat = (CFG.transition_lat_acc_mps2 if transition else CFG.lat_acc_mps2).at(v)
    if v * v > 0:
        angle = min(angle, math.atan(lat * L / (v * v)))
    return angle, CFG.lon_acc_mps2.at(v)


@settings(max_examples=300, deadline=None)
@given(st.lists(step, min_size=1, max_size=60))
def test_every_output_is_within_the_envelope_at_its_speed(seq: list[tuple]) -> None:  # type: ignore[type-arg]
    env = Envelope(CFG)
    now = 0
    prev_angle: float | None = None
    prev_accel: float | None = None
    was_engaged = False
    last_measured: float | None = None
    for angle, accel, speed, measured, dt_ns, engaged, basic in seq:
        now += dt_ns
        dt = min(max(dt_ns, 0) / 1e9, MAX_STEP_S)
        command = (
            VehicleControlCommand(0, accel, 0.0, angle, 0.0)
            if basic
            else AckermannControlCommand(
                0, AckermannLateralCommand(0, angle), LongitudinalCommand(0, 0.0, accel)
            )
        )
        m = Measured(speed, measured)
        transition_before = env.in_transition or not was_engaged
        out, _ = env.step(command, now, m, engaged=engaged)
        if not engaged:
            assert out == command
            was_engaged = False
            if measured is not None and math.isfinite(measured):
                last_measured = measured
            prev_angle, prev_accel = None, None
            continue
        if isinstance(out, VehicleControlCommand):
            a, acc = out.front_wheel_angle_rad, out.long_accel_mps2
        else:
            assert isinstance(out, AckermannControlCommand)
            a, acc = out.lateral.steering_tire_angle, out.longitudinal.acceleration
        top_angle, top_accel = bounds_at(speed, transition=transition_before)
        # The absolute limits hold at every step, at that step's measured speed.
        assert abs(a) <= top_angle + TOL
        assert (
            abs(speed) ** 2 * abs(math.tan(a)) / L
            <= max(CFG.lat_acc_mps2.at(abs(speed)), 0.0) + 1e-6
        )
        assert abs(acc) <= top_accel + TOL
        # The rates hold wherever the last output was inside this step's absolute limits.
        rate = CFG.steer_rate_rps.at(abs(speed)) * dt
        if prev_angle is not None and abs(prev_angle) <= top_angle:
            assert abs(a - prev_angle) <= rate + TOL
        if not was_engaged and last_measured is not None:
            # The first engaged output starts from the vehicle.
            start = max(min(last_measured, top_angle), -top_angle)
            assert abs(a - start) <= rate + TOL or abs(a) == top_angle
        jerk = max(CFG.lon_jerk_mps3.at(abs(speed)), CFG.transition_lon_jerk_mps3.at(abs(speed)))
        if prev_accel is not None and abs(prev_accel) <= top_accel:
            assert abs(acc - prev_accel) <= jerk * dt + TOL
        prev_angle, prev_accel, was_engaged, last_measured = a, acc, True, None


@settings(max_examples=200, deadline=None)
@given(speeds, st.lists(angles, min_size=1, max_size=40))
def test_at_a_steady_speed_the_lateral_jerk_holds(speed: float, targets: list[float]) -> None:
    env = Envelope(CFG)
    env.step(AckermannControlCommand(), 0, Measured(speed, 0.0), engaged=False)
    now, prev = 0, 0.0
    for target in targets:
        now += 20_000_000
        command = AckermannControlCommand(0, AckermannLateralCommand(0, target))
        out, _ = env.step(command, now, Measured(speed, None), engaged=True)
        assert isinstance(out, AckermannControlCommand)
        a = out.lateral.steering_tire_angle
        change = speed**2 * abs(math.tan(a) - math.tan(prev)) / L / 0.02
        assert change <= CFG.lat_jerk_mps3.at(abs(speed)) + 1e-6
        prev = a
