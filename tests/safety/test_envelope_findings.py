"""The envelope's reports, exactly: which limit, on which field, the value asked and the one sent.

With the boundaries of its settings and the ties between its bounds (the first limit that sets
an end keeps it), so that every decision is pinned by a literal.
"""

from __future__ import annotations

import math

import pytest

from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    LongitudinalCommand,
    RawControlCommand,
    VehicleControlCommand,
)
from vigateway.safety.envelope import (
    Envelope,
    EnvelopeConfig,
    Limited,
    Measured,
    Schedule,
    _Bounds,
)

L = 2.8
STEP = 20_000_000


def ack(angle: float = 0.0, accel: float = 0.0, speed: float = 0.0) -> AckermannControlCommand:
    return AckermannControlCommand(
        0, AckermannLateralCommand(0, angle), LongitudinalCommand(0, speed, accel)
    )


def engaged(config: EnvelopeConfig, measured: Measured) -> tuple[Envelope, list[int]]:
    """An envelope that followed ``measured`` at t=0; the clock as a one-item list."""
    env = Envelope(config)
    env.step(ack(), 0, measured, engaged=False)
    return env, [0]


def step(env: Envelope, clock: list[int], command: object, measured: Measured) -> tuple:  # type: ignore[type-arg]
    clock[0] += STEP
    return env.step(command, clock[0], measured, engaged=True)  # type: ignore[arg-type]


def test_a_new_envelope_has_the_defaults_and_no_transition() -> None:
    env = Envelope()
    assert env.config == EnvelopeConfig()
    assert env.in_transition is False
    assert env.acting_changed(()) is None  # nothing acted, as before


def test_following_the_vehicle_ends_a_transition() -> None:
    env, clock = engaged(EnvelopeConfig(wheelbase_m=L), Measured(10.0))
    step(env, clock, ack(), Measured(10.0))
    assert env.in_transition is True
    env.step(ack(), clock[0] + STEP, Measured(10.0), engaged=False)
    assert env.in_transition is False


def test_each_angle_report_names_its_limit_and_field_with_both_values() -> None:
    m = Measured(0.0)
    env, clock = engaged(EnvelopeConfig(wheelbase_m=L), m)
    _, found = step(env, clock, ack(0.5), m)
    assert found == (Limited("angle_rate", "steering_tire_angle", 0.5, 0.02),)
    env, clock = engaged(EnvelopeConfig(wheelbase_m=L, steer_rate_rps=Schedule.of(10.0)), m)
    for _ in range(10):
        _, found = step(env, clock, ack(1.2), m)
    assert found == (Limited("steer_limit", "steering_tire_angle", 1.2, 1.0),)


def test_the_longitudinal_reports() -> None:
    m = Measured(10.0)
    cfg = EnvelopeConfig(wheelbase_m=L, transition_above_mps=100.0)  # no transition
    env, clock = engaged(cfg, m)
    out, found = step(env, clock, ack(accel=-2.0, speed=30.0), m)
    assert found == (
        Limited("longitudinal_jerk", "acceleration", -2.0, -0.1),
        Limited("speed_limit", "speed", 30.0, 25.0),
    )
    assert out.longitudinal.acceleration == -0.1
    for _ in range(60):
        _, found = step(env, clock, ack(accel=-6.0), m)
    assert found == (Limited("longitudinal_acceleration", "acceleration", -6.0, -5.0),)


def test_basic_commands_report_both_axles_and_limit_their_speed() -> None:
    m = Measured(0.0)
    env, clock = engaged(EnvelopeConfig(wheelbase_m=L), m)
    out, found = step(env, clock, VehicleControlCommand(0, 0.0, 30.0, 0.3, -0.3), m)
    assert found == (
        Limited("angle_rate", "steering_tire_angle", 0.3, 0.02),
        Limited("angle_rate", "rear_wheel_angle_rad", -0.3, -0.02),
        Limited("speed_limit", "speed", 30.0, 25.0),
    )
    assert out.velocity_mps == 25.0


def test_raw_reports_name_each_axle() -> None:
    m = Measured(0.0)
    env, clock = engaged(EnvelopeConfig(wheelbase_m=L), m)
    _, found = step(env, clock, RawControlCommand(0, 0, 0, 50, -50), m)
    assert found == (
        Limited("angle_rate", "front_steer", 50, 4),
        Limited("angle_rate", "rear_steer", -50, -4),
    )


def test_the_first_step_is_exact_at_the_rate() -> None:
    m = Measured(0.0)
    env, clock = engaged(EnvelopeConfig(wheelbase_m=L), m)
    out, _ = step(env, clock, ack(0.5), m)
    assert out.lateral.steering_tire_angle == 0.02  # 1 rad/s over exactly 20 ms


def test_a_speed_it_cannot_read_is_the_last_it_could() -> None:
    cfg = EnvelopeConfig(wheelbase_m=L, steer_rate_rps=Schedule.of(10.0))
    env, clock = engaged(cfg, Measured(30.0))
    for _ in range(300):
        out, _ = step(env, clock, ack(0.9), Measured(math.nan))
    # As at 30 m/s (4 m/s^2 allowed), not at standstill (the 1 rad limit).
    assert 900 * math.tan(out.lateral.steering_tire_angle) / L == pytest.approx(4.0)


def test_the_lateral_jerk_acts_even_below_1_mps() -> None:
    cfg = EnvelopeConfig(wheelbase_m=L, lat_jerk_mps3=Schedule.of(0.1))
    m = Measured(0.9)
    env, clock = engaged(cfg, m)
    out, found = step(env, clock, ack(0.5), m)
    allowed = math.atan(0.1 * 0.02 * L / 0.81)
    assert out.lateral.steering_tire_angle == pytest.approx(allowed)
    assert [f.limit for f in found] == ["lateral_jerk"]


def test_in_the_transition_the_acceleration_is_capped_at_its_table() -> None:
    cfg = EnvelopeConfig(
        wheelbase_m=L, transition_ms=600_000, transition_lon_jerk_mps3=Schedule.of(100.0)
    )
    m = Measured(20.0)
    env, clock = engaged(cfg, m)
    for _ in range(100):
        out, found = step(env, clock, ack(accel=3.0), m)
    assert out.longitudinal.acceleration == 1.0
    assert found == (Limited("longitudinal_acceleration", "acceleration", 3.0, 1.0),)


def test_an_acceleration_past_a_lower_limit_at_a_higher_speed_is_met_at_once() -> None:
    cfg = EnvelopeConfig(wheelbase_m=L, transition_above_mps=100.0)
    env, clock = engaged(cfg, Measured(20.0))
    for _ in range(100):
        step(env, clock, ack(accel=4.9), Measured(20.0))
    out, found = step(env, clock, ack(accel=4.9), Measured(30.0))
    assert out.longitudinal.acceleration == 4.0  # 4 m/s^2 at 30 m/s, at once
    assert found == (Limited("longitudinal_acceleration", "acceleration", 4.9, 4.0),)


def test_at_a_tie_the_first_limit_keeps_its_end() -> None:
    b = _Bounds()
    b.cap(-1.0, 1.0, "first")
    b.cap(-1.0, 1.0, "second")
    assert (b.lo_by, b.hi_by) == ("first", "first")
    other = _Bounds(-1.0, "other", 1.0, "other")
    met = b.meet(other)
    assert (met.lo_by, met.hi_by) == ("first", "first")
    tighter = b.meet(_Bounds(-0.5, "tight", 0.5, "tight"))
    assert (tighter.lo, tighter.lo_by, tighter.hi, tighter.hi_by) == (-0.5, "tight", 0.5, "tight")
    assert b.place(1.5) == (1.0, "first")
    assert b.place(-1.5) == (-1.0, "first")
    assert b.place(0.5) == (0.5, "")


@pytest.mark.parametrize(
    ("field", "value", "ok"),
    [
        ("transition_ms", 0.0, True),
        ("transition_ms", 0.5, True),
        ("transition_ms", 600_000.0, True),
        ("transition_ms", 600_000.5, False),
        ("raw_steer_rate_per_s", 0.001, True),
        ("raw_steer_rate_per_s", 0.0009, False),
        ("raw_steer_rate_per_s", 100_000.0, True),
        ("raw_steer_rate_per_s", 100_000.5, False),
        ("wheelbase_m", 0.1, True),
        ("wheelbase_m", 0.09, False),
        ("transition_above_mps", 0.0, True),
        ("transition_above_mps", 100.0, True),
        ("transition_above_mps", 100.5, False),
    ],
)
def test_the_scalar_settings_at_their_bounds(field: str, value: float, ok: bool) -> None:
    if ok:
        assert getattr(EnvelopeConfig(**{field: value}), field) == value  # type: ignore[arg-type]
    else:
        with pytest.raises(ValueError, match=field):
            EnvelopeConfig(**{field: value})  # type: ignore[arg-type]


def test_without_a_steer_diff_the_transition_tables_are_still_checked() -> None:
    with pytest.raises(ValueError, match="transition_lat_acc_mps2 must be at most 20"):
        EnvelopeConfig(steer_diff_rad=None, transition_lat_acc_mps2=Schedule.of(50.0))


def test_a_schedule_needs_one_value_per_reference_speed() -> None:
    with pytest.raises(ValueError, match="zip"):
        Schedule.of(1.0, 2.0)
    assert Schedule.of(1.0, 2.0, speeds=(0.0, 10.0)).points == ((0.0, 1.0), (10.0, 2.0))


def test_a_first_speed_it_cannot_read_is_standstill() -> None:
    # The gateway's measured speed starts at 0 and stays finite; should none ever be read, the
    # envelope starts from standstill (80 m/s^3 of jerk below 0.1 m/s), not from 1 m/s.
    env = Envelope(EnvelopeConfig(wheelbase_m=L))
    env.step(ack(), 0, Measured(math.nan), engaged=False)
    out, _ = env.step(ack(accel=-3.0), STEP, Measured(math.nan), engaged=True)
    assert out.longitudinal.acceleration == pytest.approx(-80 * 0.02)  # braking: nominal jerk


def test_a_value_that_lands_on_the_command_is_no_report() -> None:
    # The speed rises past the held angle; the stack asks exactly the new limit: the output
    # moves to it at once, and nothing was limited.
    cfg = EnvelopeConfig(wheelbase_m=L)
    env, clock = engaged(cfg, Measured(1.0))
    for _ in range(200):
        step(env, clock, ack(0.5), Measured(1.0))
    edge = math.atan(4.0 * L / 900.0)
    out, found = step(env, clock, ack(edge), Measured(30.0))
    assert out.lateral.steering_tire_angle == edge
    assert found == ()
