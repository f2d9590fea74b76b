"""The dynamics envelope: Autoware's numbers restated, each limit swept across its edge."""

from __future__ import annotations

import itertools
import math

import pytest

from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    HighLevelControlCommand,
    LongitudinalCommand,
    RawControlCommand,
    VehicleControlCommand,
)
from vigateway.safety.envelope import (
    LIMITS,
    MAX_POINTS,
    Envelope,
    EnvelopeConfig,
    Measured,
    Schedule,
)

MS = 1_000_000
CYCLE_NS = 20 * MS
L = 2.8
EPS = 1e-9


def ack(angle: float = 0.0, accel: float = 0.0, speed: float = 0.0) -> AckermannControlCommand:
    return AckermannControlCommand(
        0, AckermannLateralCommand(0, angle), LongitudinalCommand(0, speed, accel)
    )


class Rig:
    """An envelope stepped every 20 ms, engaged from the second step on."""

    def __init__(self, config: EnvelopeConfig | None = None, **measured: float | None) -> None:
        self.env = Envelope(config or EnvelopeConfig(wheelbase_m=L))
        self.now = 0
        self.measured = Measured(**measured)  # type: ignore[arg-type]
        self.env.step(ack(), self.now, self.measured, engaged=False)

    def step(self, command: object, *, engaged: bool = True, dt_ns: int = CYCLE_NS) -> object:
        self.now += dt_ns
        out, self.found = self.env.step(command, self.now, self.measured, engaged=engaged)  # type: ignore[arg-type]
        return out

    def angle(self, target: float, **kw: object) -> float:
        out = self.step(ack(target), **kw)  # type: ignore[arg-type]
        return out.lateral.steering_tire_angle  # type: ignore[attr-defined]

    def settle(self, command: object, steps: int = 400) -> object:
        out = None
        for _ in range(steps):
            out = self.step(command)
        return out


def lat_acc(angle: float, v: float) -> float:
    return v * v * math.tan(angle) / L


# --- Autoware's defaults, restated ----------------------------------------------------------

# vehicle_cmd_gate.param.yaml, nominal: reference speeds 0.1, 0.3, 20, 30 m/s.
NOMINAL = {
    "lon_acc_mps2": (5.0, 5.0, 5.0, 4.0),
    "lon_jerk_mps3": (80.0, 5.0, 5.0, 4.0),
    "lat_acc_mps2": (5.0, 5.0, 5.0, 4.0),
    "lat_jerk_mps3": (7.0, 7.0, 7.0, 6.0),
    "steer_rad": (1.0, 1.0, 1.0, 0.8),
    "steer_rate_rps": (1.0, 1.0, 1.0, 0.8),
    "steer_diff_rad": (1.0, 1.0, 1.0, 0.8),
}


@pytest.mark.parametrize("name", sorted(NOMINAL))
@pytest.mark.parametrize(
    ("speed", "index"),
    [(0.0, 0), (0.1, 0), (0.3, 1), (10.0, None), (20.0, 2), (25.0, None), (30.0, 3), (40.0, 3)],
)
def test_the_nominal_tables_are_autowares(name: str, speed: float, index: int | None) -> None:
    table = NOMINAL[name]
    value = getattr(EnvelopeConfig(), name).at(speed)
    if index is not None:
        assert value == pytest.approx(table[index])
    elif speed == 10.0:  # between 0.3 and 20 m/s
        assert value == pytest.approx(table[1] + (table[2] - table[1]) * (10 - 0.3) / 19.7)
    else:  # 25 m/s: half way between 20 and 30
        assert value == pytest.approx((table[2] + table[3]) / 2)
    assert getattr(EnvelopeConfig(), name).at(-speed) == value  # |speed|


def test_the_speed_limit_and_the_transition_tables_are_autowares() -> None:
    cfg = EnvelopeConfig()
    for speed in (0.0, 10.0, 40.0):
        assert cfg.speed_mps.at(speed) == 25.0
    # on_transition, at 20 and 30 m/s, held below 20.
    for name, (at20, at30) in {
        "transition_lon_acc_mps2": (1.0, 0.9),
        "transition_lon_jerk_mps3": (0.5, 0.4),
        "transition_lat_acc_mps2": (2.0, 1.8),
    }.items():
        table = getattr(cfg, name)
        assert table.at(0.0) == at20
        assert table.at(20.0) == at20
        assert table.at(25.0) == pytest.approx((at20 + at30) / 2)
        assert table.at(30.0) == at30
        assert table.at(50.0) == at30


def test_lon_jerk_at_0_2_mps_is_between_80_and_5() -> None:
    # The low-speed entry lets the pedals act quickly at stop and start.
    assert EnvelopeConfig().lon_jerk_mps3.at(0.2) == pytest.approx(42.5)


# --- schedules and config: validated, the field named ------------------------------------------


@pytest.mark.parametrize(
    ("points", "message"),
    [
        ((), "1 to 16"),
        (tuple((float(i), 1.0) for i in range(MAX_POINTS + 1)), "1 to 16"),
        (((0.0, 1.0), (0.0, 2.0)), "must increase"),
        (((5.0, 1.0), (1.0, 2.0)), "must increase"),
        (((math.nan, 1.0),), "speeds must be finite"),
        (((-1.0, 1.0),), "speeds must be finite and >= 0"),
        (((math.inf, 1.0),), "speeds must be finite"),
        (((0.0, 0.0),), "values must be finite and > 0"),
        (((0.0, -1.0),), "values must be finite and > 0"),
        (((0.0, math.inf),), "values must be finite"),
        (((0.0, math.nan),), "values must be finite"),
    ],
)
def test_a_bad_schedule_is_refused(points: tuple[tuple[float, float], ...], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Schedule(points)


def test_a_schedule_of_sixteen_points_is_taken() -> None:
    Schedule(tuple((float(i), 1.0) for i in range(MAX_POINTS)))


def test_a_schedule_interpolates_and_holds_at_the_ends() -> None:
    s = Schedule(((1.0, 2.0), (3.0, 6.0), (5.0, 4.0)))
    assert [s.at(v) for v in (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 9.0)] == [2, 2, 4, 6, 5, 4, 4]
    assert s.peak() == 6.0
    assert Schedule.of(3.0).points == ((0.0, 3.0),)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("lat_acc_mps2", Schedule.of(20.5), "lat_acc_mps2 must be at most 20"),
        ("lat_acc_mps2", 3.0, "lat_acc_mps2 must be a Schedule"),
        ("steer_rad", Schedule.of(1.6), "steer_rad must be at most 1.5"),
        ("speed_mps", Schedule.of(100.5), "speed_mps must be at most 100"),
        ("steer_diff_rad", Schedule.of(2.0), "steer_diff_rad must be at most 1.5"),
        ("wheelbase_m", 0.0, "wheelbase_m must be finite, from 0.1 to 20"),
        ("wheelbase_m", math.inf, "wheelbase_m must be finite"),
        ("wheelbase_m", 20.5, "from 0.1 to 20"),
        ("wheelbase_m", True, "wheelbase_m must be a number"),
        ("transition_ms", math.nan, "transition_ms must be finite"),
        ("raw_steer_rate_per_s", 0.0, "raw_steer_rate_per_s must be finite, from 0.001"),
        ("transition_above_mps", -0.1, "transition_above_mps must be finite, from 0 to 100"),
    ],
)
def test_a_bad_envelope_config_names_its_field(field: str, value: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        EnvelopeConfig(**{field: value})  # type: ignore[arg-type]


def test_the_limits_at_their_maxima_and_no_steer_diff_are_taken() -> None:
    EnvelopeConfig(
        lat_acc_mps2=Schedule.of(20.0),
        steer_rad=Schedule.of(1.5),
        wheelbase_m=20.0,
        steer_diff_rad=None,
        transition_ms=600_000,
    )


# --- each limit swept from just under to just over it ----------------------------------------

LOOSE = {
    "steer_rate_rps": Schedule.of(10.0),
    "lat_jerk_mps3": Schedule.of(200.0),
    "lon_jerk_mps3": Schedule.of(200.0),
    "transition_ms": 1.0,
}
"""Rates that do not bind, so that an absolute limit shows alone (after settling)."""


@pytest.mark.parametrize("speed", [10.0, 20.0, 25.0, 30.0, 40.0])
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_the_lateral_acceleration_limit(speed: float, side: float) -> None:
    limit = EnvelopeConfig().lat_acc_mps2.at(speed)
    edge = math.atan(limit * L / speed**2)
    for scale in (0.98, 0.999, 1.001, 1.02):
        rig = Rig(EnvelopeConfig(wheelbase_m=L, **LOOSE), speed_mps=speed)  # type: ignore[arg-type]
        out = rig.settle(ack(side * edge * scale))
        angle = out.lateral.steering_tire_angle  # type: ignore[attr-defined]
        should_pass = scale < 1
        assert angle == pytest.approx(side * edge * (scale if should_pass else 1.0))
        assert abs(lat_acc(angle, speed)) <= limit + EPS
        limits = {f.limit for f in rig.found}
        assert ("lateral_acceleration" in limits) == (not should_pass)


@pytest.mark.parametrize("speed", [0.0, 0.1, 1.0, 30.0, 40.0])
def test_the_tire_angle_limit(speed: float) -> None:
    # A long wheelbase and loose lateral limits let the angle limit govern at every speed (at
    # 30 m/s it is tightened to 0.2 rad, under the 0.42 rad the lateral limit leaves there).
    steer = Schedule.of(1.0, 1.0, 1.0, 0.2)
    loose = EnvelopeConfig(
        wheelbase_m=20.0,
        lat_acc_mps2=Schedule.of(20.0),
        steer_rad=steer,
        **LOOSE,  # type: ignore[arg-type]
    )
    limit = steer.at(speed)
    for target in (limit - 0.01, limit + 0.01):
        rig = Rig(loose, speed_mps=speed)
        out = rig.settle(ack(target))
        assert out.lateral.steering_tire_angle == pytest.approx(min(target, limit))  # type: ignore[attr-defined]
        assert ("steer_limit" in {f.limit for f in rig.found}) == (target > limit)


@pytest.mark.parametrize("speed", [0.0, 0.3, 20.0, 30.0])
def test_the_angle_rate_limit(speed: float) -> None:
    rate = EnvelopeConfig().steer_rate_rps.at(speed)
    step = rate * 0.02
    # A long wheelbase puts the lateral limits out of the way at speed.
    loose = EnvelopeConfig(
        wheelbase_m=20.0, lat_acc_mps2=Schedule.of(20.0), lat_jerk_mps3=Schedule.of(200.0)
    )
    for scale in (0.99, 1.01):
        rig = Rig(loose, speed_mps=speed)
        angle = rig.angle(step * scale)
        assert angle == pytest.approx(step * min(scale, 1.0))
        assert ("angle_rate" in {f.limit for f in rig.found}) == (scale > 1)


def test_the_angle_moves_at_the_rate_whatever_the_commands_rate_field() -> None:
    rig = Rig(speed_mps=0.0)
    command = AckermannControlCommand(
        0, AckermannLateralCommand(0, 0.3, steering_tire_rotation_rate=5.0), LongitudinalCommand()
    )
    angles = [rig.step(command).lateral.steering_tire_angle for _ in range(20)]  # type: ignore[attr-defined]
    assert angles[:3] == pytest.approx([0.02, 0.04, 0.06])
    assert angles[-1] == pytest.approx(0.3)
    assert rig.step(command).lateral.steering_tire_rotation_rate == 5.0  # type: ignore[attr-defined]


@pytest.mark.parametrize("speed", [10.0, 25.0, 30.0])
def test_the_lateral_jerk_limit(speed: float) -> None:
    jerk = EnvelopeConfig().lat_jerk_mps3.at(speed)
    cfg = EnvelopeConfig(wheelbase_m=L, steer_rate_rps=Schedule.of(10.0), transition_ms=1.0)
    edge = math.atan(jerk * 0.02 * L / speed**2)  # the angle of one step's allowed change
    for scale in (0.99, 1.01):
        rig = Rig(cfg, speed_mps=speed)
        angle = rig.angle(edge * scale)
        assert angle == pytest.approx(edge * min(scale, 1.0))
        assert abs(lat_acc(angle, speed)) / 0.02 <= jerk + 1e-6
        assert ("lateral_jerk" in {f.limit for f in rig.found}) == (scale > 1)


@pytest.mark.parametrize("speed", [0.0, 0.2, 20.0, 30.0])
def test_the_longitudinal_jerk_and_acceleration_limits(speed: float) -> None:
    cfg = EnvelopeConfig(wheelbase_m=L, transition_ms=1.0)
    jerk, top = cfg.lon_jerk_mps3.at(speed), cfg.lon_acc_mps2.at(speed)
    rig = Rig(cfg, speed_mps=speed)
    rig.settle(ack(), steps=5)  # out of the transition
    for target in (-jerk * 0.02 * 0.99, -jerk * 0.02 * 1.01):
        rig.settle(ack(), steps=50)
        out = rig.step(ack(accel=target)).longitudinal.acceleration  # type: ignore[attr-defined]
        assert out == pytest.approx(max(target, -jerk * 0.02))
    for target in (top * 0.99, top * 1.01, -top * 1.01):
        out = rig.settle(ack(accel=target)).longitudinal.acceleration  # type: ignore[attr-defined]
        assert out == pytest.approx(max(min(target, top), -top))


def test_the_speed_field_is_held_within_the_speed_limit() -> None:
    rig = Rig(speed_mps=5.0)
    for target, sent in ((24.9, 24.9), (25.1, 25.0), (-30.0, -25.0)):
        assert rig.step(ack(speed=target)).longitudinal.speed == sent  # type: ignore[attr-defined]
    assert "speed_limit" in {f.limit for f in rig.found}


# --- the stack with a bug ------------------------------------------------------------


def test_at_25_mps_0_3_then_minus_0_3_rad_stays_in_the_envelope() -> None:
    rig = Rig(speed_mps=25.0)
    lats = []
    for k in range(400):
        angle = rig.angle(0.3 if k < 200 else -0.3)
        lats.append(lat_acc(angle, 25.0))
    assert max(abs(a) for a in lats) <= 4.5 + EPS  # nominal at 25 m/s
    assert max(abs(a) for a in lats) == pytest.approx(4.5)  # reached, after the transition
    changes = [abs(b - a) / 0.02 for a, b in itertools.pairwise(lats)]
    assert max(changes) <= 6.5 + 1e-6  # the lateral jerk at 25 m/s


def test_a_high_level_curvature_at_35_mps_stays_within_4_mps2() -> None:
    # 0.2 1/m at 35 m/s would be 245 m/s^2: the intake made it a tire angle of atan(L k).
    rig = Rig(speed_mps=35.0)
    out = rig.settle(ack(math.atan(L * 0.2)))
    assert lat_acc(out.lateral.steering_tire_angle, 35.0) == pytest.approx(4.0)  # type: ignore[attr-defined]


# --- engage: bumpless, then the transition -------------------------------------------------------


def test_not_engaged_the_command_passes_and_the_filter_follows_the_vehicle() -> None:
    rig = Rig(speed_mps=1.0, tire_angle_rad=0.25, accel_mps2=-1.0)
    assert rig.step(ack(0.0, 2.0), engaged=False) == ack(0.0, 2.0)
    assert rig.found == ()
    out = rig.step(ack(0.0, 2.0))
    assert out.lateral.steering_tire_angle == pytest.approx(0.25 - 0.02)  # type: ignore[attr-defined]
    # From the measured -1 m/s^2, at the transition's jerk (0.5 m/s^3) as it rises.
    assert out.longitudinal.acceleration == pytest.approx(-1.0 + 0.5 * 0.02)  # type: ignore[attr-defined]


def test_without_a_measured_state_the_filter_starts_from_its_last_output() -> None:
    rig = Rig(speed_mps=0.0)
    rig.settle(ack(0.2), steps=50)
    rig.step(ack(), engaged=False)
    assert rig.angle(0.2) == pytest.approx(0.2)  # no measured angle: held, not reset to 0
    rig.measured = Measured(0.0, math.nan, math.nan, math.inf)
    rig.step(ack(), engaged=False)
    assert rig.angle(0.2) == pytest.approx(0.2)


def test_an_engage_at_standstill_has_no_transition() -> None:
    rig = Rig(speed_mps=0.3)
    out = rig.step(ack(accel=2.0)).longitudinal.acceleration  # type: ignore[attr-defined]
    assert out == pytest.approx(5.0 * 0.02)  # the nominal jerk at 0.3 m/s, not the transition's
    assert not rig.env.in_transition
    rig = Rig(speed_mps=0.31)
    rig.step(ack(accel=2.0))
    assert rig.env.in_transition
    rig = Rig(speed_mps=math.nan)
    rig.step(ack(accel=2.0))
    assert rig.env.in_transition  # a speed it cannot read counts as moving


def test_the_transition_holds_back_acceleration_never_braking() -> None:
    cfg = EnvelopeConfig(wheelbase_m=L)
    rig = Rig(cfg, speed_mps=10.0)
    up = rig.step(ack(accel=2.0)).longitudinal.acceleration  # type: ignore[attr-defined]
    assert up == pytest.approx(0.5 * 0.02)
    assert rig.env.in_transition
    rig = Rig(cfg, speed_mps=10.0)
    down = rig.step(ack(accel=-2.0)).longitudinal.acceleration  # type: ignore[attr-defined]
    assert down == pytest.approx(-5.0 * 0.02)  # the nominal jerk
    braking = rig.settle(ack(accel=-4.5), steps=200).longitudinal.acceleration  # type: ignore[attr-defined]
    assert braking == pytest.approx(-4.5)  # beyond the transition's 1 m/s^2
    assert rig.settle(ack(accel=3.0), steps=5).longitudinal.acceleration < 0  # type: ignore[attr-defined]


def test_the_transition_ends_after_its_time_once_the_rates_stop_acting() -> None:
    cfg = EnvelopeConfig(wheelbase_m=L, transition_ms=100)
    rig = Rig(cfg, speed_mps=25.0)
    rig.step(ack(0.3))
    assert rig.env.in_transition
    for _ in range(4):
        rig.step(ack(0.3))
    assert rig.env.in_transition  # 100 ms, but the lateral jerk still acts
    out = rig.settle(ack(0.3), steps=100)
    assert not rig.env.in_transition
    assert lat_acc(out.lateral.steering_tire_angle, 25.0) == pytest.approx(4.5)  # type: ignore[attr-defined]
    rig.step(ack(), engaged=False)
    rig.step(ack())
    assert rig.env.in_transition  # a new engage, a new transition


def test_an_engage_with_nothing_to_catch_up_ends_the_transition_on_time() -> None:
    rig = Rig(EnvelopeConfig(wheelbase_m=L, transition_ms=40), speed_mps=5.0)
    states = []
    for _ in range(4):
        rig.step(ack())
        states.append(rig.env.in_transition)
    assert states == [True, True, False, False]


# --- near the vehicle ---------------------------------------------------------------------------


def test_the_output_stays_near_the_measured_angle() -> None:
    cfg = EnvelopeConfig(wheelbase_m=L, steer_diff_rad=Schedule.of(0.1))
    rig = Rig(cfg, speed_mps=0.0, tire_angle_rad=0.0)
    for target in (0.099, 0.101, -0.2):
        out = rig.settle(ack(target), steps=50)
        assert out.lateral.steering_tire_angle == pytest.approx(max(min(target, 0.1), -0.1))  # type: ignore[attr-defined]
    assert {f.limit for f in rig.found} == {"steer_diff"}


def test_a_vehicle_beyond_reach_is_approached_at_the_rate() -> None:
    cfg = EnvelopeConfig(wheelbase_m=L, steer_diff_rad=Schedule.of(0.1))
    rig = Rig(cfg, speed_mps=0.0, tire_angle_rad=0.0)
    rig.step(ack())
    rig.measured = Measured(0.0, 0.5)  # the wheel moved away (a driver's hand)
    assert rig.angle(0.0) == pytest.approx(0.02)  # toward it, at the rate, not a jump
    assert [f.limit for f in rig.found] == ["steer_diff"]
    rig.measured = Measured(0.0, -0.5)
    assert rig.angle(0.3) == pytest.approx(0.0)
    assert [f.limit for f in rig.found] == ["steer_diff"]


def test_no_steer_diff_where_the_platform_reports_no_angle() -> None:
    rig = Rig(EnvelopeConfig(wheelbase_m=L, steer_diff_rad=None), speed_mps=0.0, tire_angle_rad=0.0)
    assert rig.settle(ack(0.9), steps=100).lateral.steering_tire_angle == pytest.approx(0.9)  # type: ignore[attr-defined]


def test_a_speed_that_rises_past_the_held_angle_is_met_at_once() -> None:
    # The absolute limit at the new speed wins over the rate: the output moves as little as it
    # must.
    rig = Rig(speed_mps=1.0)
    rig.settle(ack(0.5), steps=200)
    assert not rig.env.in_transition
    rig.measured = Measured(30.0)
    angle = rig.angle(0.5)
    assert lat_acc(angle, 30.0) == pytest.approx(4.0)
    assert [f.limit for f in rig.found] == ["lateral_acceleration"]


# --- time -----------------------------------------------------------------------------------


def test_a_stalled_cycle_buys_no_more_than_100_ms_and_time_going_back_none() -> None:
    rig = Rig(speed_mps=0.0)
    assert rig.angle(0.5, dt_ns=5_000 * MS) == pytest.approx(0.1)
    assert rig.angle(0.5, dt_ns=-50 * MS) == pytest.approx(0.1)


def test_the_first_step_ever_has_no_length() -> None:
    env = Envelope(EnvelopeConfig(wheelbase_m=L))
    out, found = env.step(ack(0.3), 123, Measured(0.0, 0.0), engaged=True)
    assert out.lateral.steering_tire_angle == 0.0  # type: ignore[attr-defined]
    assert [f.limit for f in found] == ["angle_rate"]


# --- the other kinds ---------------------------------------------------------------------------


def test_basic_commands_front_and_rear_together_keep_the_lateral_limit() -> None:
    cfg = EnvelopeConfig(wheelbase_m=L, **LOOSE)  # type: ignore[arg-type]
    rig = Rig(cfg, speed_mps=20.0)
    command = VehicleControlCommand(0, 1.0, 22.0, 0.05, -0.05)  # opposite rear steer: more turn
    out = rig.settle(command)
    curvature = (math.tan(out.front_wheel_angle_rad) - math.tan(out.rear_wheel_angle_rad)) / L  # type: ignore[attr-defined]
    assert 400 * abs(curvature) == pytest.approx(5.0)
    assert out.long_accel_mps2 == 1.0  # type: ignore[attr-defined]
    assert out.velocity_mps == 22.0  # type: ignore[attr-defined]


def test_basic_commands_lateral_jerk_counts_both_axles() -> None:
    cfg = EnvelopeConfig(wheelbase_m=L, steer_rate_rps=Schedule.of(10.0), transition_ms=1.0)
    rig = Rig(cfg, speed_mps=20.0)
    out = rig.step(VehicleControlCommand(0, 0.0, 20.0, 0.05, -0.05))
    f, r = out.front_wheel_angle_rad, out.rear_wheel_angle_rad  # type: ignore[attr-defined]
    change = 400 * abs(math.tan(f) - math.tan(r)) / L / 0.02
    assert change == pytest.approx(7.0 * 1.0)  # the front took it all; the rear had none left
    assert r == pytest.approx(0.0)


def test_the_rear_axle_is_kept_near_its_measured_angle() -> None:
    cfg = EnvelopeConfig(wheelbase_m=L, steer_diff_rad=Schedule.of(0.05))
    rig = Rig(cfg, speed_mps=0.0, rear_angle_rad=0.0)
    out = rig.settle(VehicleControlCommand(0, 0.0, 0.0, 0.0, 0.2), steps=50)
    assert out.rear_wheel_angle_rad == pytest.approx(0.05)  # type: ignore[attr-defined]


def test_raw_steering_moves_at_its_rate_in_whole_units() -> None:
    cfg = EnvelopeConfig(wheelbase_m=L, raw_steer_rate_per_s=110.0)  # 2.2 units a cycle
    rig = Rig(cfg, speed_mps=30.0)
    steps = [rig.step(RawControlCommand(0, 10, 0, 50, -3)) for _ in range(3)]
    assert [s.front_steer for s in steps] == [2, 4, 6]  # type: ignore[attr-defined]
    assert [s.rear_steer for s in steps] == [-2, -3, -3]  # type: ignore[attr-defined]
    assert steps[0].throttle == 10  # type: ignore[attr-defined]
    assert {(f.limit, f.field) for f in rig.found} == {("angle_rate", "front_steer")}


def test_high_level_commands_pass_as_they_are() -> None:
    rig = Rig(speed_mps=30.0)
    command = HighLevelControlCommand(0, 30.0, 0.2)
    assert rig.step(command) == command


def test_the_acting_limits_are_told_once_per_change() -> None:
    rig = Rig(speed_mps=0.0)
    rig.step(ack(0.5))
    assert rig.env.acting_changed(rig.found) == frozenset({"angle_rate"})
    rig.step(ack(0.5))
    assert rig.env.acting_changed(rig.found) is None
    rig.settle(ack(0.5), steps=50)
    assert rig.env.acting_changed(rig.found) == frozenset()


def test_every_limit_name_is_listed() -> None:
    assert len(set(LIMITS)) == 8
