"""The original's test tables, restated with literal numbers (clamps, state, gears, timeouts)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    Blinker,
    Gear,
    Headlight,
    HighLevelControlCommand,
    LongitudinalCommand,
    Mode,
    RawControlCommand,
    ReportedMode,
    VehicleControlCommand,
    VehicleOdometry,
    VehicleStateCommand,
    VehicleStateReport,
    Wiper,
)
from vigateway.safety import Limits, SafetyStateMachine, StateMachineConfig, StateMachineReport

R = StateMachineReport
EPS = 1.1920929e-07  # the original's float epsilon
VCC = VehicleControlCommand


@pytest.fixture
def sm() -> SafetyStateMachine:
    return SafetyStateMachine(StateMachineConfig())


def test_defaults_are_the_originals() -> None:
    cfg = StateMachineConfig()
    assert cfg.gear_shift_velocity_threshold_mps == 0.5
    assert (cfg.accel_limits.min, cfg.accel_limits.max, cfg.accel_limits.threshold) == (
        -3.0,
        3.0,
        1.0,
    )
    assert (cfg.front_wheel_limits.min, cfg.front_wheel_limits.max) == (-0.331, 0.331)
    assert cfg.front_wheel_limits.threshold == 0.3
    assert cfg.time_step_ms == 100
    assert cfg.timeout_accel_mps2 == 3.0
    assert cfg.state_transition_timeout_ms == 3000
    assert cfg.auto_gear_shift_accel_deadzone_mps2 == 0.5


# --- clamps --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("accel", "steer", "warn"),
    [
        (3.0, 0.0, False),
        (3.0 + EPS, 0.0, False),
        (3.0 + EPS + 1.0, 0.0, True),
        (-3.0, 0.0, False),
        (-3.0 - EPS, 0.0, False),
        (-3.0 - EPS - 1.0, 0.0, True),
        (0.0, 0.331, False),
        (0.0, 0.331 + EPS, False),
        (0.0, 0.331 + EPS + 0.3, True),
        (0.0, -0.331, False),
        (0.0, -0.331 - EPS, False),
        (0.0, -0.331 - EPS - 0.3, True),
    ],
)
def test_clamp(sm: SafetyStateMachine, accel: float, steer: float, warn: bool) -> None:
    cmd = sm.compute_safe_commands(VCC(long_accel_mps2=accel, front_wheel_angle_rad=steer))
    if accel >= 0:
        assert cmd.state is None
    assert -3.0 <= cmd.control.long_accel_mps2 <= 3.0
    assert -0.331 <= cmd.control.front_wheel_angle_rad <= 0.331
    if warn:
        assert R.CLAMP_PAST_THRESHOLD in sm.reports()
    else:
        assert R.CLAMP_PAST_THRESHOLD not in sm.reports()


def test_clamp_finding_names_field_and_values(sm: SafetyStateMachine) -> None:
    sm.compute_safe_commands(VCC(front_wheel_angle_rad=1.0))
    (finding,) = sm.findings()
    assert finding.report is R.CLAMP_PAST_THRESHOLD
    assert finding.field == "front_wheel_angle_rad"
    assert (finding.requested, finding.applied) == (1.0, 0.331)


def test_ackermann_every_field_clamped(sm: SafetyStateMachine) -> None:
    cmd = AckermannControlCommand(
        stamp_ns=5,
        lateral=AckermannLateralCommand(
            stamp_ns=6, steering_tire_angle=-2.0, steering_tire_rotation_rate=9.0
        ),
        longitudinal=LongitudinalCommand(stamp_ns=7, speed=99.0, acceleration=-9.0, jerk=50.0),
    )
    out = sm.compute_safe_commands(cmd).control
    assert out == AckermannControlCommand(
        stamp_ns=5,
        lateral=AckermannLateralCommand(
            stamp_ns=6, steering_tire_angle=-0.331, steering_tire_rotation_rate=0.6
        ),
        longitudinal=LongitudinalCommand(stamp_ns=7, speed=35.0, acceleration=-3.0, jerk=10.0),
    )
    assert {f.field for f in sm.findings()} == {
        "steering_tire_angle",
        "steering_tire_rotation_rate",
        "speed",
        "acceleration",
        "jerk",
    }


def test_raw_clamped_and_rounded(sm: SafetyStateMachine) -> None:
    out = sm.compute_safe_commands(
        RawControlCommand(throttle=150, brake=-5, front_steer=-300, rear_steer=42)
    ).control
    assert out == RawControlCommand(throttle=100, brake=0, front_steer=-100, rear_steer=42)
    assert sm.reports() == (R.CLAMP_PAST_THRESHOLD,)
    # A float slipped into a raw field is rounded, never sent as a float.
    out = sm.compute_safe_commands(RawControlCommand(throttle=12.6)).control  # type: ignore[arg-type]
    assert out.throttle == 13
    assert type(out.throttle) is int


def test_high_level_clamped(sm: SafetyStateMachine) -> None:
    out = sm.compute_safe_commands(HighLevelControlCommand(velocity_mps=80.0, curvature=-1.0))
    assert out.control == HighLevelControlCommand(velocity_mps=35.0, curvature=-0.2)
    assert R.CLAMP_PAST_THRESHOLD in sm.reports()


def test_vcc_velocity_and_rear_wheel_clamped(sm: SafetyStateMachine) -> None:
    sm.update(None, VehicleStateReport(gear=Gear.REVERSE))
    out = sm.compute_safe_commands(VCC(velocity_mps=-20.0, rear_wheel_angle_rad=0.5)).control
    assert out.velocity_mps == -5.0
    assert out.rear_wheel_angle_rad == 0.331


# --- the sign of the target speed follows the gear (negative in reverse) --------------------
@pytest.mark.parametrize(
    ("gear", "speed", "sent"),
    [
        (Gear.DRIVE, 3.0, 3.0),
        (Gear.DRIVE, -3.0, 0.0),
        (Gear.LOW, -0.5, 0.0),
        (Gear.LOW, 2.0, 2.0),
        (Gear.REVERSE, -3.0, -3.0),
        (Gear.REVERSE, 3.0, 0.0),
        (Gear.REVERSE, 0.5, 0.0),
        (Gear.REVERSE, 0.0, 0.0),
        (Gear.NEUTRAL, -3.0, -3.0),
        (Gear.PARK, 3.0, 3.0),
    ],
)
def test_speed_sign_follows_the_gear(gear: Gear, speed: float, sent: float) -> None:
    for make, read in (
        (lambda v: VCC(velocity_mps=v), lambda c: c.velocity_mps),
        (
            lambda v: AckermannControlCommand(longitudinal=LongitudinalCommand(speed=v)),
            lambda c: c.longitudinal.speed,
        ),
        (lambda v: HighLevelControlCommand(velocity_mps=v), lambda c: c.velocity_mps),
    ):
        sm = SafetyStateMachine(StateMachineConfig())
        sm.update(VehicleOdometry(velocity_mps=2.0), VehicleStateReport(gear=gear))
        out = sm.compute_safe_commands(make(speed)).control
        assert read(out) == sent
        assert (R.SPEED_AGAINST_GEAR in sm.reports()) == (sent != speed)


# --- non-finite values ---------------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, None, "1.0", 10**400])
def test_non_finite_control_never_passes(sm: SafetyStateMachine, bad: object) -> None:
    sm.compute_safe_commands(VCC(front_wheel_angle_rad=0.2))
    out = sm.compute_safe_commands(
        VCC(long_accel_mps2=bad, velocity_mps=bad, front_wheel_angle_rad=bad)  # type: ignore[arg-type]
    ).control
    assert out.long_accel_mps2 == 0.0  # no drive demand
    assert out.velocity_mps == 0.0
    assert out.front_wheel_angle_rad == 0.2  # steering held, not snapped straight
    assert [f.field for f in sm.findings()] == [
        "long_accel_mps2",
        "velocity_mps",
        "front_wheel_angle_rad",
    ]
    assert sm.reports() == (R.CLAMP_PAST_THRESHOLD,)


def test_non_finite_ackermann_steer_holds_the_same_wheel(sm: SafetyStateMachine) -> None:
    lat = AckermannLateralCommand(steering_tire_angle=0.1)
    sm.compute_safe_commands(AckermannControlCommand(lateral=lat))
    out = sm.compute_safe_commands(
        AckermannControlCommand(lateral=AckermannLateralCommand(steering_tire_angle=math.nan))
    ).control
    assert out.lateral.steering_tire_angle == 0.1


def test_non_finite_raw_brake_is_held(sm: SafetyStateMachine) -> None:
    sm.compute_safe_commands(RawControlCommand(brake=40))
    out = sm.compute_safe_commands(RawControlCommand(brake=math.nan, throttle=math.inf))  # type: ignore[arg-type]
    assert out.control.brake == 40
    assert out.control.throttle == 0


def test_neutral_respects_a_range_without_zero() -> None:
    cfg = StateMachineConfig(raw_throttle_limits=Limits(10, 90, 5))
    out = SafetyStateMachine(cfg).compute_safe_commands(RawControlCommand(throttle=math.nan))  # type: ignore[arg-type]
    assert out.control.throttle == 10


# --- bad state values ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("blinker", 5),
        ("blinker", 255),
        ("headlight", 4),
        ("wiper", 4),
        ("wiper", 13),
        ("wiper", 15),
        ("gear", 6),
        ("gear", 200),
        ("mode", 3),
        ("mode", -1),
    ],
)
def test_bad_state_becomes_no_command(sm: SafetyStateMachine, field: str, value: int) -> None:
    state = VehicleStateCommand(**{field: value})  # type: ignore[arg-type]
    out = sm.compute_safe_commands(VCC(), state)
    assert out.state is not None
    assert getattr(out.state, field) == 0
    assert R.BAD_STATE in sm.reports()


def test_bad_flag_keeps_reported_state(sm: SafetyStateMachine) -> None:
    sm.update(VehicleOdometry(), VehicleStateReport(gear=Gear.DRIVE, hand_brake=True))
    out = sm.compute_safe_commands(VCC(), VehicleStateCommand(hand_brake=7, horn=None))  # type: ignore[arg-type]
    assert out.state is not None
    assert out.state.hand_brake is True
    assert out.state.horn is False
    assert sm.reports() == (R.BAD_STATE,)


def test_good_state_passes_unchanged(sm: SafetyStateMachine) -> None:
    state = VehicleStateCommand(
        stamp_ns=3, blinker=Blinker.LEFT, headlight=Headlight.HIGH, wiper=Wiper.CLEAN, horn=True
    )
    out = sm.compute_safe_commands(VCC(), state)
    assert out.state == state
    assert sm.reports() == ()


def test_bad_report_values_keep_belief(sm: SafetyStateMachine) -> None:
    sm.update(VehicleOdometry(), VehicleStateReport(gear=Gear.REVERSE, fuel=50))
    sm.update(
        VehicleOdometry(velocity_mps=math.nan),
        VehicleStateReport(gear=0, fuel=101, blinker=9, horn=2),  # type: ignore[arg-type]
    )
    assert sm.state.gear == Gear.REVERSE
    assert sm.state.fuel == 50
    assert sm.state.blinker == Blinker.OFF
    assert sm.state.horn is False
    assert {f.field for f in sm.findings()} == {"velocity_mps", "gear", "fuel", "blinker", "horn"}
    assert sm.reports() == (R.BAD_STATE,)


def test_unknown_speed_refuses_gear_changes(sm: SafetyStateMachine) -> None:
    sm.update(VehicleOdometry(velocity_mps=0.0), VehicleStateReport(gear=Gear.DRIVE))
    sm.update(VehicleOdometry(velocity_mps=math.inf), None)
    out = sm.compute_safe_commands(VCC(), VehicleStateCommand(gear=Gear.PARK))
    assert out.state is not None
    assert out.state.gear == Gear.NO_COMMAND
    assert R.REMOVE_GEAR_COMMAND in sm.reports()
    # Once the speed is known again, the shift passes.
    sm.update(VehicleOdometry(velocity_mps=0.0), None)
    out = sm.compute_safe_commands(VCC(), VehicleStateCommand(gear=Gear.PARK))
    assert out.state is not None
    assert out.state.gear == Gear.PARK


# --- wipers and headlights -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("wiper", "headlight", "result"),
    [
        (Wiper.LOW, Headlight.NO_COMMAND, Headlight.ON),
        (Wiper.LOW, Headlight.OFF, Headlight.ON),
        (Wiper.LOW, Headlight.ON, Headlight.ON),
        (Wiper.LOW, Headlight.HIGH, Headlight.HIGH),
        (Wiper.HIGH, Headlight.NO_COMMAND, Headlight.ON),
        (Wiper.HIGH, Headlight.OFF, Headlight.ON),
        (Wiper.HIGH, Headlight.ON, Headlight.ON),
        (Wiper.HIGH, Headlight.HIGH, Headlight.HIGH),
    ],
)
def test_wipers_on_headlights_on(
    sm: SafetyStateMachine, wiper: Wiper, headlight: Headlight, result: Headlight
) -> None:
    state = VehicleStateCommand(wiper=wiper, headlight=headlight)
    out = sm.compute_safe_commands(VCC(), state)
    assert out.control == VCC()
    assert out.state is not None
    assert out.state.headlight == result
    assert out.state.wiper == wiper
    assert (R.WIPERS_ON_HEADLIGHTS_ON in sm.reports()) == (result != headlight)


@pytest.mark.parametrize("wiper", [Wiper.LOW, Wiper.HIGH])
@pytest.mark.parametrize("lamp", [Headlight.ON, Headlight.HIGH])
@pytest.mark.parametrize("command", [Headlight.NO_COMMAND, Headlight.OFF, Headlight.HIGH])
def test_wipers_off_headlight_no_change(
    sm: SafetyStateMachine, wiper: Wiper, lamp: Headlight, command: Headlight
) -> None:
    sm.update(VehicleOdometry(), VehicleStateReport(gear=Gear.DRIVE, wiper=wiper, headlight=lamp))
    state = VehicleStateCommand(wiper=Wiper.OFF, headlight=command)
    out = sm.compute_safe_commands(VCC(), state)
    assert out.state == state
    assert sm.reports() == ()


def test_headlights_stay_on_while_reported_wipers_run(sm: SafetyStateMachine) -> None:
    report = VehicleStateReport(gear=Gear.DRIVE, wiper=Wiper.LOW, headlight=Headlight.ON)
    sm.update(VehicleOdometry(), report)
    out = sm.compute_safe_commands(VCC(), VehicleStateCommand(headlight=Headlight.OFF))
    assert out.state is not None
    assert out.state.headlight == Headlight.ON
    assert sm.reports() == (R.WIPERS_ON_HEADLIGHTS_ON,)
    # With no headlight command and the lamps already on, nothing is added.
    out = sm.compute_safe_commands(VCC(), VehicleStateCommand())
    assert out.state == VehicleStateCommand()


# --- gear shifts at speed ------------------------------------------------------------------

D, R_, P, L, N = Gear.DRIVE, Gear.REVERSE, Gear.PARK, Gear.LOW, Gear.NEUTRAL
NC = Gear.NO_COMMAND


@pytest.mark.parametrize(
    ("start", "target", "velocity", "result"),
    [
        (D, P, 1.5, NC),
        (D, P, 0.5, P),
        (D, R_, 1.5, NC),
        (D, R_, 0.5, R_),
        (L, R_, 1.5, NC),
        (L, R_, 0.5, R_),
        (L, P, 1.5, NC),
        (L, P, 0.5, P),
        (R_, P, -1.5, NC),
        (R_, P, 0.5, P),
        (R_, D, -1.5, NC),
        (R_, D, 0.5, D),
        (R_, L, -1.5, NC),
        (R_, L, 0.5, L),
        # Only Drive <-> Low passes at speed; Neutral is no exception.
        (D, L, 1.5, L),
        (L, D, 1.5, D),
        (D, L, -1.5, L),
        (D, N, 1.5, NC),
        (N, D, 1.5, NC),
        (N, R_, -1.5, NC),
        (R_, N, -1.5, NC),
        (N, P, 1.5, NC),
        (P, D, 1.5, NC),
        (P, N, -1.5, NC),
        (D, N, 0.5, N),
        (D, N, -0.5, N),
    ],
)
def test_gear_shift_velocity(
    sm: SafetyStateMachine, start: Gear, target: Gear, velocity: float, result: Gear
) -> None:
    sm.update(VehicleOdometry(velocity_mps=velocity), VehicleStateReport(gear=start))
    state = VehicleStateCommand(gear=target, blinker=Blinker.LEFT)
    out = sm.compute_safe_commands(VCC(), state)
    assert out.control == VCC()
    assert out.state is not None
    assert out.state.gear == result
    assert out.state.blinker == Blinker.LEFT
    if result != target:
        assert R.REMOVE_GEAR_COMMAND in sm.reports()
    else:
        assert sm.reports() == ()


def test_same_gear_as_reported_is_no_command(sm: SafetyStateMachine) -> None:
    sm.update(VehicleOdometry(velocity_mps=10.0), VehicleStateReport(gear=Gear.REVERSE))
    out = sm.compute_safe_commands(VCC(), VehicleStateCommand(gear=Gear.REVERSE))
    assert out.state is not None
    assert out.state.gear == Gear.NO_COMMAND
    assert sm.reports() == ()


# --- automatic gear shift ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("velocity", "accel", "prior", "command", "expected"),
    [
        # forward driving: nothing
        (10.0, 3.0, D, NC, NC),
        (1.0, 3.0, D, NC, NC),
        (0.0, 3.0, D, NC, NC),
        (10.0, 0.0, D, NC, NC),
        (1.0, 0.0, D, NC, NC),
        (0.0, 0.0, D, NC, NC),
        (0.0, -0.1, D, NC, NC),
        # reverse driving: nothing
        (-10.0, -3.0, R_, NC, NC),
        (-1.0, -3.0, R_, NC, NC),
        (0.0, -3.0, R_, NC, NC),
        (-10.0, 0.0, R_, NC, NC),
        (-1.0, 0.0, R_, NC, NC),
        (-0.0, 0.0, R_, NC, NC),
        (-0.0, 0.1, R_, NC, NC),
        # forward deceleration through zero
        (10.0, -3.0, D, NC, NC),
        (0.3, -3.0, D, NC, NC),
        (0.2, -3.0, D, NC, R_),
        (0.0, -3.0, D, NC, R_),
        # backward deceleration through zero
        (-10.0, 3.0, R_, NC, NC),
        (-0.3, 3.0, R_, NC, NC),
        (-0.2, 3.0, R_, NC, D),
        (-0.0, 3.0, R_, NC, D),
        # an explicit Park request is respected
        (0.0, 3.0, R_, P, P),
    ],
)
def test_auto_gear_shift(
    sm: SafetyStateMachine,
    velocity: float,
    accel: float,
    prior: Gear,
    command: Gear,
    expected: Gear,
) -> None:
    sm.update(VehicleOdometry(velocity_mps=velocity), VehicleStateReport(gear=prior))
    control = VCC(long_accel_mps2=accel)
    out = sm.compute_safe_commands(control, VehicleStateCommand(gear=command))
    assert out.control == control
    assert out.state is not None
    assert out.state.gear == expected
    assert sm.reports() == ()


def test_auto_gear_shift_without_state_command(sm: SafetyStateMachine) -> None:
    sm.update(VehicleOdometry(velocity_mps=0.0), VehicleStateReport(gear=Gear.DRIVE))
    out = sm.compute_safe_commands(VCC(stamp_ns=9, long_accel_mps2=-2.0))
    assert out.state == VehicleStateCommand(stamp_ns=9, gear=Gear.REVERSE)
    assert sm.compute_safe_commands(VCC(long_accel_mps2=2.0)).state is None
    # No automatic shift out of Park.
    sm.update(VehicleOdometry(velocity_mps=0.0), VehicleStateReport(gear=Gear.PARK))
    assert sm.compute_safe_commands(VCC(long_accel_mps2=2.0)).state is None


@pytest.mark.parametrize(
    ("speed", "accel", "prior", "expected"),
    [
        (-1.0, -1.0, D, R_),  # start backwards
        (1.0, 1.0, R_, D),  # start forwards
        (0.0, -1.5, D, None),  # brake hold at standstill never selects Reverse
        (0.0, -1.5, R_, None),
        (1.0, -1.0, D, None),  # easing off towards a forward speed
    ],
)
def test_ackermann_auto_gear_follows_target_speed(
    sm: SafetyStateMachine, speed: float, accel: float, prior: Gear, expected: Gear | None
) -> None:
    sm.update(VehicleOdometry(velocity_mps=0.0), VehicleStateReport(gear=prior))
    cmd = AckermannControlCommand(longitudinal=LongitudinalCommand(speed=speed, acceleration=accel))
    out = sm.compute_safe_commands(cmd)
    assert (out.state.gear if out.state else None) == expected


@pytest.mark.parametrize(
    ("target", "prior", "expected"),
    [(-1.0, D, R_), (1.0, R_, D), (0.0, D, None), (0.0, R_, None), (0.02, D, None)],
)
def test_high_level_auto_gear_follows_target_velocity(
    sm: SafetyStateMachine, target: float, prior: Gear, expected: Gear | None
) -> None:
    sm.update(VehicleOdometry(velocity_mps=0.0), VehicleStateReport(gear=prior))
    out = sm.compute_safe_commands(HighLevelControlCommand(velocity_mps=target))
    assert (out.state.gear if out.state else None) == expected


def test_raw_never_shifts_automatically(sm: SafetyStateMachine) -> None:
    sm.update(VehicleOdometry(velocity_mps=0.0), VehicleStateReport(gear=Gear.NEUTRAL))
    assert sm.compute_safe_commands(RawControlCommand(throttle=100)).state is None


# --- timeout commands ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("velocity", "accel"),
    [(0.0, 0.0), (10.0, -3.0), (0.1, -1.0), (-10.0, 3.0), (-0.1, 1.0)],
)
def test_timeout_commands(sm: SafetyStateMachine, velocity: float, accel: float) -> None:
    sm.update(VehicleOdometry(velocity_mps=velocity), VehicleStateReport())
    cmd = sm.timeout_commands()
    assert cmd.state is not None
    assert cmd.state.blinker == Blinker.HAZARD
    assert cmd.control.long_accel_mps2 == pytest.approx(accel)
    assert cmd.control.front_wheel_angle_rad == 0.0
    assert cmd.control.rear_wheel_angle_rad == 0.0


def test_timeout_accel_bounds_the_timeout_command() -> None:
    sm = SafetyStateMachine(StateMachineConfig(timeout_accel_mps2=1.5))
    sm.update(VehicleOdometry(velocity_mps=10.0), None)
    assert sm.timeout_commands(stamp_ns=4).control == VCC(stamp_ns=4, long_accel_mps2=-1.5)


# --- state transition timeouts -------------------------------------------------------------

T0 = 1_700_000_000_000_000_000
MS = 1_000_000

TRANSITIONS: list[tuple[VehicleStateReport, VehicleStateCommand]] = [
    *[
        (VehicleStateReport(gear=a), VehicleStateCommand(gear=b))
        for a in (P, D, N, L)
        for b in (P, D, N, R_, L)
        if a != b
    ],
    *[
        (VehicleStateReport(headlight=a), VehicleStateCommand(headlight=b))
        for a in (Headlight.OFF, Headlight.ON, Headlight.HIGH)
        for b in (Headlight.OFF, Headlight.ON, Headlight.HIGH)
        if a != b
    ],
    *[
        (VehicleStateReport(blinker=a), VehicleStateCommand(blinker=b))
        for a in (Blinker.OFF, Blinker.LEFT, Blinker.RIGHT, Blinker.HAZARD)
        for b in (Blinker.OFF, Blinker.LEFT, Blinker.RIGHT, Blinker.HAZARD)
        if a != b
    ],
    *[
        (VehicleStateReport(wiper=a), VehicleStateCommand(wiper=b, headlight=Headlight.ON))
        for a in (Wiper.OFF, Wiper.LOW, Wiper.HIGH, Wiper.CLEAN)
        for b in (Wiper.OFF, Wiper.LOW, Wiper.HIGH, Wiper.CLEAN)
        if a != b
    ],
    (VehicleStateReport(mode=ReportedMode.MANUAL), VehicleStateCommand(mode=Mode.AUTONOMOUS)),
    (VehicleStateReport(mode=ReportedMode.AUTONOMOUS), VehicleStateCommand(mode=Mode.MANUAL)),
    (VehicleStateReport(horn=False), VehicleStateCommand(horn=True)),
    (VehicleStateReport(hand_brake=True), VehicleStateCommand(hand_brake=False)),
    (
        VehicleStateReport(
            wiper=Wiper.CLEAN, blinker=Blinker.HAZARD, headlight=Headlight.HIGH, gear=D
        ),
        VehicleStateCommand(wiper=Wiper.OFF, blinker=Blinker.OFF, headlight=Headlight.OFF, gear=L),
    ),
]


def _stamped_report(report: VehicleStateReport, stamp_ns: int) -> VehicleStateReport:
    return replace(report, stamp_ns=stamp_ns)


@pytest.mark.parametrize(("start", "command"), TRANSITIONS)
def test_no_state_change_times_out_once(
    sm: SafetyStateMachine, start: VehicleStateReport, command: VehicleStateCommand
) -> None:
    sm.update(VehicleOdometry(stamp_ns=T0), _stamped_report(start, T0))
    sm.compute_safe_commands(VCC(stamp_ns=T0 + MS), replace(command, stamp_ns=T0 + MS))
    # Not yet: 2.9 s after the request.
    sm.update(VehicleOdometry(stamp_ns=T0 + 2900 * MS), _stamped_report(start, T0 + 2900 * MS))
    assert R.STATE_TRANSITION_TIMEOUT not in sm.reports()
    # The stack repeats its command every cycle: the request keeps its first stamp.
    sm.compute_safe_commands(
        VCC(stamp_ns=T0 + 2950 * MS), replace(command, stamp_ns=T0 + 2950 * MS)
    )
    sm.update(VehicleOdometry(stamp_ns=T0 + 10_000 * MS), _stamped_report(start, T0 + 10_000 * MS))
    assert R.STATE_TRANSITION_TIMEOUT in sm.reports()
    # Once per request, however long the vehicle stays as it was.
    for t in (11_000, 12_000, 20_000):
        sm.update(VehicleOdometry(stamp_ns=T0 + t * MS), _stamped_report(start, T0 + t * MS))
        assert R.STATE_TRANSITION_TIMEOUT not in sm.reports()


@pytest.mark.parametrize(("start", "command"), TRANSITIONS)
def test_satisfied_request_never_times_out(
    sm: SafetyStateMachine, start: VehicleStateReport, command: VehicleStateCommand
) -> None:
    sm.update(VehicleOdometry(stamp_ns=T0), _stamped_report(start, T0))
    out = sm.compute_safe_commands(VCC(stamp_ns=T0 + MS), replace(command, stamp_ns=T0 + MS))
    assert out.state is not None
    done = {
        "gear": out.state.gear or start.gear,
        "headlight": out.state.headlight or start.headlight,
        "blinker": out.state.blinker or start.blinker,
        "wiper": out.state.wiper or start.wiper,
        "mode": out.state.mode or start.mode,
        "horn": out.state.horn,
        "hand_brake": out.state.hand_brake,
    }
    end = replace(start, **done)  # type: ignore[arg-type]
    sm.update(VehicleOdometry(stamp_ns=T0 + 500 * MS), _stamped_report(end, T0 + 500 * MS))
    assert sm.reports() == ()
    for t in (5_000, 10_000, 60_000):
        sm.update(VehicleOdometry(stamp_ns=T0 + t * MS), _stamped_report(end, T0 + t * MS))
        assert sm.reports() == ()


def test_new_request_value_restarts_its_clock(sm: SafetyStateMachine) -> None:
    sm.update(None, VehicleStateReport(stamp_ns=T0, blinker=Blinker.OFF))
    sm.compute_safe_commands(VCC(), VehicleStateCommand(stamp_ns=T0, blinker=Blinker.LEFT))
    sm.compute_safe_commands(
        VCC(), VehicleStateCommand(stamp_ns=T0 + 2000 * MS, blinker=Blinker.RIGHT)
    )
    sm.update(None, VehicleStateReport(stamp_ns=T0 + 4000 * MS, blinker=Blinker.OFF))
    assert sm.reports() == ()
    sm.update(None, VehicleStateReport(stamp_ns=T0 + 5001 * MS, blinker=Blinker.OFF))
    (finding,) = sm.findings()
    assert (finding.report, finding.field, finding.requested) == (
        R.STATE_TRANSITION_TIMEOUT,
        "blinker",
        Blinker.RIGHT,
    )


def test_a_repeated_request_keeps_its_clock(sm: SafetyStateMachine) -> None:
    # A stack repeating its request every cycle must not push the timeout away forever.
    sm.update(None, VehicleStateReport(stamp_ns=T0, blinker=Blinker.OFF))
    sm.compute_safe_commands(VCC(), VehicleStateCommand(stamp_ns=T0, blinker=Blinker.LEFT))
    sm.compute_safe_commands(
        VCC(), VehicleStateCommand(stamp_ns=T0 + 2000 * MS, blinker=Blinker.LEFT)
    )
    sm.update(None, VehicleStateReport(stamp_ns=T0 + 3001 * MS, blinker=Blinker.OFF))
    (finding,) = sm.findings()
    assert (finding.report, finding.field) == (R.STATE_TRANSITION_TIMEOUT, "blinker")


def test_withdrawn_request_never_times_out(sm: SafetyStateMachine) -> None:
    sm.update(None, VehicleStateReport(stamp_ns=T0, headlight=Headlight.OFF))
    sm.compute_safe_commands(VCC(), VehicleStateCommand(stamp_ns=T0, headlight=Headlight.ON))
    sm.compute_safe_commands(VCC(), VehicleStateCommand(stamp_ns=T0, headlight=Headlight.OFF))
    sm.update(None, VehicleStateReport(stamp_ns=T0 + 9000 * MS, headlight=Headlight.OFF))
    assert sm.reports() == ()


def test_generated_gear_shift_is_tracked(sm: SafetyStateMachine) -> None:
    sm.update(VehicleOdometry(stamp_ns=T0), VehicleStateReport(stamp_ns=T0, gear=Gear.DRIVE))
    out = sm.compute_safe_commands(VCC(stamp_ns=T0, long_accel_mps2=-2.0))
    assert out.state is not None
    assert out.state.gear == Gear.REVERSE
    sm.update(None, VehicleStateReport(stamp_ns=T0 + 3001 * MS, gear=Gear.DRIVE))
    assert sm.reports() == (R.STATE_TRANSITION_TIMEOUT,)


def test_two_requests_timing_out_together_are_two_findings(sm: SafetyStateMachine) -> None:
    sm.update(None, VehicleStateReport(stamp_ns=T0))
    sm.compute_safe_commands(
        VCC(), VehicleStateCommand(stamp_ns=T0, blinker=Blinker.LEFT, horn=True)
    )
    sm.update(None, VehicleStateReport(stamp_ns=T0 + 3001 * MS))
    assert sm.reports() == (R.STATE_TRANSITION_TIMEOUT,)
    assert sorted(f.field for f in sm.findings()) == ["blinker", "horn"]


@pytest.mark.parametrize("value", [True, 1.0, "1", None])
def test_non_int_state_values_are_bad_state(sm: SafetyStateMachine, value: object) -> None:
    out = sm.compute_safe_commands(VCC(), VehicleStateCommand(blinker=value))  # type: ignore[arg-type]
    assert out.state is not None
    assert out.state.blinker == Blinker.NO_COMMAND
    assert sm.reports() == (R.BAD_STATE,)
    sm.update(None, VehicleStateReport(gear=value))  # type: ignore[arg-type]
    assert sm.state.gear == Gear.DRIVE
    assert sm.reports() == (R.BAD_STATE,)


def test_non_finite_odometry_keeps_last_finite_values(sm: SafetyStateMachine) -> None:
    sm.update(VehicleOdometry(stamp_ns=1, velocity_mps=4.0, front_wheel_angle_rad=0.1), None)
    sm.update(
        VehicleOdometry(stamp_ns=2, velocity_mps=math.nan, rear_wheel_angle_rad=-math.inf), None
    )
    assert sm.odometry == VehicleOdometry(stamp_ns=2, velocity_mps=4.0, front_wheel_angle_rad=0.0)
    assert [f.field for f in sm.findings()] == ["velocity_mps", "rear_wheel_angle_rad"]


def test_the_clamp_plan_of_each_kind() -> None:
    """What the state machine does with each field of each command kind, stated as literals.

    The plan is worked out once from the field table and the message model, at import; this
    holds it to what it must be (a field left out would go out unclamped).
    """
    from vigateway.safety.state_machine import _PLANS  # noqa: PLC0415 (the private table)

    def plan(kind: type) -> list[tuple[str, str]]:
        return [(name, str(what)) for name, what in _PLANS[kind]]

    assert plan(VehicleControlCommand) == [
        ("stamp_ns", "copy"),
        ("long_accel_mps2", "clamp"),
        ("velocity_mps", "clamp"),
        ("front_wheel_angle_rad", "clamp"),
        ("rear_wheel_angle_rad", "clamp"),
    ]
    assert plan(AckermannControlCommand) == [
        ("stamp_ns", "copy"),
        ("lateral", "nested"),
        ("longitudinal", "nested"),
    ]
    assert plan(AckermannLateralCommand) == [
        ("stamp_ns", "copy"),
        ("steering_tire_angle", "clamp"),
        ("steering_tire_rotation_rate", "clamp"),
    ]
    assert plan(LongitudinalCommand) == [
        ("stamp_ns", "copy"),
        ("speed", "clamp"),
        ("acceleration", "clamp"),
        ("jerk", "clamp"),
    ]
    assert plan(RawControlCommand) == [
        ("stamp_ns", "copy"),
        ("throttle", "clamp"),
        ("brake", "clamp"),
        ("front_steer", "clamp"),
        ("rear_steer", "clamp"),
    ]
    assert plan(HighLevelControlCommand) == [
        ("stamp_ns", "copy"),
        ("velocity_mps", "clamp"),
        ("curvature", "clamp"),
    ]
