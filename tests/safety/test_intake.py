"""Command intake: each admission rule with literal milliseconds, and its totality."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    Blinker,
    Gear,
    HighLevelControlCommand,
    LongitudinalCommand,
    Mode,
    ModeChangeRequest,
    RawControlCommand,
    VehicleControlCommand,
    VehicleOdometry,
    VehicleStateCommand,
    VehicleStateReport,
    ViFeature,
)
from vigateway.safety import (
    Limits,
    SafetyStateMachine,
    StateMachineConfig,
    StopCommand,
    StopPhase,
)
from vigateway.safety.intake import (
    Accepted,
    Intake,
    IntakeConfig,
    RejectCode,
    Rejected,
    curvature_for_tire_angle,
    state_features,
    tire_angle_for_curvature,
)
from vigateway.safety.state_machine import StateMachineReport

from .strategies import check_control, controls, states

MS = 1_000_000
NOW = 1_000_000 * MS  # a gateway that has run for 1000 s
ALL = frozenset(ViFeature)


def intake(**changes: object) -> Intake:
    return Intake(IntakeConfig(**changes), SafetyStateMachine())  # type: ignore[arg-type]


def ack(stamp: int, speed: float = 5.0, accel: float = 1.0, steer: float = 0.0) -> object:
    return AckermannControlCommand(
        stamp,
        AckermannLateralCommand(7, steer, 0.0),
        LongitudinalCommand(9, speed, accel, 0.0),
    )


def code(result: Accepted | Rejected) -> RejectCode | None:
    return result.code if isinstance(result, Rejected) else None


# --- stamps --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("offset_ms", "expected"),
    [
        (100, None),  # at the future bound
        (100.000001, RejectCode.FUTURE_STAMP),
        (10**12, RejectCode.FUTURE_STAMP),
        (0, None),
        (-500, None),  # at the age bound
        (-500.000001, RejectCode.OLD_DATA),
    ],
)
def test_stamps_are_bounded_on_both_sides(offset_ms: float, expected: RejectCode | None) -> None:
    i = intake()
    result = i.accept(ack(NOW + round(offset_ms * MS)), NOW)  # type: ignore[arg-type]
    assert code(result) == expected


def test_a_stamp_from_the_future_locks_nobody_out() -> None:
    i = intake()
    assert code(i.accept(ack(2**63 - 1), NOW)) == RejectCode.FUTURE_STAMP  # type: ignore[arg-type]
    assert code(i.accept(ack(NOW - 10 * MS), NOW)) is None  # type: ignore[arg-type]


def test_order_is_kept_among_control_commands() -> None:
    i = intake()
    assert code(i.accept(ack(NOW), NOW)) is None  # type: ignore[arg-type]
    assert code(i.accept(ack(NOW - 1), NOW + MS)) == RejectCode.OUT_OF_ORDER  # type: ignore[arg-type]
    assert code(i.accept(ack(NOW), NOW + MS)) is None  # type: ignore[arg-type]
    # State commands are not ordered against controls.
    assert code(i.accept(VehicleStateCommand(stamp_ns=NOW - 5 * MS), NOW + MS)) is None


def test_a_clock_stepped_back_is_out_of_order_only_until_it_catches_up() -> None:
    i = intake()
    i.accept(ack(NOW + 100 * MS), NOW)  # type: ignore[arg-type]  # the most the future allows
    assert code(i.accept(ack(NOW), NOW + 10 * MS)) == RejectCode.OUT_OF_ORDER  # type: ignore[arg-type]
    assert code(i.accept(ack(NOW + 101 * MS), NOW + 101 * MS)) is None  # type: ignore[arg-type]


def test_unstamped_commands_take_the_arrival_and_nested_stamps_follow() -> None:
    i = intake()
    result = i.accept(ack(0), NOW)  # type: ignore[arg-type]
    assert isinstance(result, Accepted)
    assert result.unstamped
    assert result.fresh
    control = result.control
    assert isinstance(control, AckermannControlCommand)
    assert control.stamp_ns == control.lateral.stamp_ns == control.longitudinal.stamp_ns == NOW


def test_realtime_stamps_are_moved_onto_the_monotonic_clock() -> None:
    i = intake()
    offset = 1_700_000_000 * 10**9
    result = i.accept(ack(NOW + offset - 20 * MS), NOW, clock_offset_ns=offset)  # type: ignore[arg-type]
    assert isinstance(result, Accepted)
    assert result.control is not None
    assert result.control.stamp_ns == NOW - 20 * MS
    assert code(i.accept(ack(NOW), NOW, clock_offset_ns=offset)) == RejectCode.OLD_DATA  # type: ignore[arg-type]


# --- kinds, features, modes, shutdown ---------------------------------------------------------


def test_only_the_configured_kind_is_taken() -> None:
    i = intake(control_kind="raw")
    result = i.accept(ack(NOW), NOW)  # type: ignore[arg-type]
    assert isinstance(result, Rejected)
    assert result.code == RejectCode.WRONG_CONTROL_KIND
    assert "raw_control_command" in result.reason
    assert isinstance(i.accept(RawControlCommand(NOW, 10, 0, 5, 0), NOW), Accepted)


@pytest.mark.parametrize(
    ("state", "feature"),
    [
        (VehicleStateCommand(gear=Gear.DRIVE), ViFeature.GEAR),
        (VehicleStateCommand(blinker=Blinker.HAZARD), ViFeature.HAZARD_LIGHTS),
        (VehicleStateCommand(blinker=Blinker.LEFT), ViFeature.TURN_INDICATORS),
        (VehicleStateCommand(headlight=2), ViFeature.HEADLIGHTS),
        (VehicleStateCommand(wiper=2), ViFeature.WIPERS),
        (VehicleStateCommand(horn=True), ViFeature.HORN),
        (VehicleStateCommand(hand_brake=True), ViFeature.HAND_BRAKE),
    ],
)
def test_a_state_command_needs_its_features(state: VehicleStateCommand, feature: ViFeature) -> None:
    assert state_features(state) == {feature}
    without = intake(features=ALL - {feature}).accept(state, NOW)
    assert isinstance(without, Rejected)
    assert without.code == RejectCode.FEATURE_NOT_ENABLED
    assert str(feature) in without.reason
    assert isinstance(intake(features=frozenset({feature})).accept(state, NOW), Accepted)


def test_a_state_command_goes_with_the_last_control() -> None:
    i = intake(features=ALL)
    assert i.control is None
    first = i.accept(VehicleStateCommand(blinker=Blinker.LEFT), NOW)
    assert isinstance(first, Accepted)
    assert first.control == AckermannControlCommand()  # neutral before any control
    assert not first.fresh
    i.accept(ack(NOW, speed=3.0), NOW)  # type: ignore[arg-type]
    second = i.accept(VehicleStateCommand(stamp_ns=NOW + MS, blinker=Blinker.RIGHT), NOW + MS)
    assert isinstance(second, Accepted)
    assert isinstance(second.control, AckermannControlCommand)
    assert second.control.longitudinal.speed == 3.0
    assert i.state.blinker == Blinker.RIGHT
    assert i.state.stamp_ns == NOW + MS
    bad = i.accept(VehicleStateCommand(stamp_ns=NOW + 200 * MS, blinker=Blinker.LEFT), NOW)
    assert code(bad) == RejectCode.FUTURE_STAMP


def test_mode_changes_pass_and_nothing_passes_after_close() -> None:
    i = intake(features=ALL)
    assert i.accept(ModeChangeRequest(Mode.AUTONOMOUS), NOW) == Accepted(mode=Mode.AUTONOMOUS)
    assert not i.closed
    i.close()
    assert i.closed
    for message in (
        ModeChangeRequest(Mode.AUTONOMOUS),
        ack(NOW),
        VehicleStateCommand(blinker=Blinker.LEFT),
    ):
        assert code(i.accept(message, NOW)) == RejectCode.SHUTTING_DOWN  # type: ignore[arg-type]


def test_a_violation_is_refused_and_keeps_the_last_safe_command() -> None:
    i = Intake(IntakeConfig(), SafetyStateMachine(on_violation="raise"))
    assert isinstance(i.accept(ack(NOW, accel=1.0), NOW), Accepted)  # type: ignore[arg-type]
    before = i.control
    result = i.accept(ack(NOW + MS, accel=9.0), NOW + MS)  # type: ignore[arg-type]
    assert isinstance(result, Rejected)
    assert result.code == RejectCode.SAFETY_VIOLATION
    assert "clamp_past_threshold" in result.reason
    assert i.control == before
    assert any(f.report is StateMachineReport.CLAMP_PAST_THRESHOLD for f in i.findings)
    # Order is kept among the commands looked at, a violation included.
    assert code(i.accept(ack(NOW), NOW + MS)) == RejectCode.OUT_OF_ORDER  # type: ignore[arg-type]
    assert i.findings == ()


# --- shaping ---------------------------------------------------------------------------------


def test_the_high_level_law() -> None:
    i = intake(control_kind="high_level", high_level_gain_per_s=0.5, wheelbase_m=2.0)
    i.machine.update(VehicleOdometry(NOW, velocity_mps=4.0), None)
    result = i.accept(HighLevelControlCommand(NOW, velocity_mps=6.0, curvature=0.1), NOW)
    assert isinstance(result, Accepted)
    out = result.control
    assert isinstance(out, AckermannControlCommand)
    assert out.longitudinal.speed == 6.0
    assert out.longitudinal.acceleration == pytest.approx(1.0)  # 0.5/s * (6 - 4) m/s
    assert out.lateral.steering_tire_angle == pytest.approx(math.atan(0.2))
    assert tire_angle_for_curvature(0.1, 2.0) == pytest.approx(math.atan(0.2))


@given(
    curvature=st.floats(-1.0, 1.0, allow_nan=False),
    wheelbase=st.floats(0.5, 20.0, allow_nan=False),
)
def test_curvature_and_tire_angle_are_inverse(curvature: float, wheelbase: float) -> None:
    # A kit that steers by curvature gets back the curvature of a high-level command.
    angle = tire_angle_for_curvature(curvature, wheelbase)
    assert abs(angle) < math.pi / 2
    assert curvature_for_tire_angle(angle, wheelbase) == pytest.approx(curvature, abs=1e-12)


def test_the_high_level_law_with_values_out_of_range() -> None:
    i = intake(control_kind="high_level")
    for velocity, curvature in ((math.nan, math.inf), (99.0, -5.0)):
        result = i.accept(HighLevelControlCommand(0, velocity, curvature), NOW)
        assert isinstance(result, Accepted)
        check_control(result.control)


def test_the_low_pass_filters_follow_the_stamps() -> None:
    i = intake(accel_filter_hz=1.0, steer_filter_hz=1.0)
    i.accept(ack(NOW, accel=0.0, steer=0.0), NOW)  # type: ignore[arg-type]
    result = i.accept(ack(NOW + 100 * MS, accel=2.0, steer=0.2), NOW + 100 * MS)  # type: ignore[arg-type]
    assert isinstance(result, Accepted)
    assert isinstance(result.control, AckermannControlCommand)
    alpha = 1 - math.exp(-0.1 * 2 * math.pi)
    assert result.control.longitudinal.acceleration == pytest.approx(2.0 * alpha)
    assert result.control.lateral.steering_tire_angle == pytest.approx(0.2 * alpha)
    basic = intake(control_kind="basic", accel_filter_hz=1.0)
    basic.accept(VehicleControlCommand(NOW, 0.0, 0.0, 0.0), NOW)
    out = basic.accept(VehicleControlCommand(NOW + 100 * MS, 2.0, 0.0, 0.2), NOW + 100 * MS)
    assert isinstance(out, Accepted)
    assert isinstance(out.control, VehicleControlCommand)
    assert out.control.long_accel_mps2 == pytest.approx(2.0 * alpha)
    assert out.control.front_wheel_angle_rad == pytest.approx(0.2)  # no steering filter
    raw = intake(control_kind="raw", accel_filter_hz=1.0)
    out = raw.accept(RawControlCommand(NOW, 50, 0, 10, 0), NOW)
    assert isinstance(out, Accepted)
    assert out.control == RawControlCommand(NOW, 50, 0, 10, 0)


# --- the stop in each kind -------------------------------------------------------------------

STOP = StopCommand(StopPhase.DECELERATING, 3.0, -1.5, -1.0, 0.1)


def test_stop_commands_of_each_kind() -> None:
    a = intake()
    control, state = a.stop_commands(STOP, NOW, hazard=True)
    assert control == AckermannControlCommand(
        NOW, AckermannLateralCommand(NOW, 0.1, 0.0), LongitudinalCommand(NOW, 3.0, -1.5, -1.0)
    )
    assert state == VehicleStateCommand(stamp_ns=NOW, blinker=Blinker.HAZARD)
    _, state = a.stop_commands(STOP, NOW, hazard=False)
    assert state.blinker == Blinker.NO_COMMAND
    basic, _ = intake(control_kind="basic").stop_commands(STOP, NOW, hazard=True)
    assert basic == VehicleControlCommand(NOW, -1.5, 3.0, 0.1, 0.0)
    high, _ = intake(control_kind="high_level").stop_commands(STOP, NOW, hazard=True)
    assert isinstance(high, AckermannControlCommand)


def test_the_raw_stop_brakes_in_proportion_and_holds_the_wheel() -> None:
    r = intake(control_kind="raw")
    control, _ = r.stop_commands(STOP, NOW, hazard=True)
    assert control == RawControlCommand(NOW, 0, 50, 0, 0)  # 1.5 of 3 m/s^2: half the brake
    r.accept(RawControlCommand(NOW, 20, 0, -30, 0), NOW)
    control, _ = r.stop_commands(
        StopCommand(StopPhase.DECELERATING, 1.0, -6.0, 0.0, 0.0), NOW, hazard=True
    )
    assert control == RawControlCommand(NOW, 0, 100, -30, 0)  # full brake at most; wheel held


@pytest.mark.parametrize(
    ("gear", "velocity", "sent"),
    [(Gear.DRIVE, -0.4, 0.0), (Gear.REVERSE, 0.4, 0.0), (Gear.REVERSE, -0.4, -0.4)],
)
def test_a_stop_never_targets_motion_against_the_gear(
    gear: Gear, velocity: float, sent: float
) -> None:
    i = intake()
    i.machine.update(None, VehicleStateReport(gear=gear))
    stop = StopCommand(StopPhase.DECELERATING, velocity, 0.5, 0.0, 0.0)
    control, _ = i.stop_commands(stop, NOW, hazard=True)
    assert isinstance(control, AckermannControlCommand)
    assert control.longitudinal.speed == sent


def test_a_config_is_validated() -> None:
    for changes in (
        {"control_kind": "teleport"},
        {"max_age_ms": 0},
        {"max_future_ms": math.nan},
        {"wheelbase_m": -1.0},
        {"high_level_gain_per_s": math.inf},
    ):
        with pytest.raises(ValueError, match="IntakeConfig"):
            IntakeConfig(**changes)  # type: ignore[arg-type]


# --- totality --------------------------------------------------------------------------------

arrivals = st.one_of(st.integers(0, 10**15), st.integers(), st.just(2**63 - 1))
offsets = st.none() | st.integers()
messages = st.one_of(
    controls, states, st.builds(ModeChangeRequest, st.sampled_from([Mode.AUTONOMOUS, Mode.MANUAL]))
)


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from(["ackermann", "basic", "raw", "high_level"]),
    st.booleans(),
    st.lists(st.tuples(messages, arrivals, offsets), max_size=30),
)
def test_no_message_of_any_value_makes_the_intake_raise(
    kind: str, filters: bool, sequence: list[tuple[object, int, int | None]]
) -> None:
    hz = 2.0 if filters else None
    i = Intake(
        IntakeConfig(
            control_kind=kind,  # type: ignore[arg-type]
            features=ALL,
            accel_filter_hz=hz,
            steer_filter_hz=hz,
        ),
        SafetyStateMachine(StateMachineConfig()),
    )
    for message, arrived, offset in sequence:
        result = i.accept(message, arrived, clock_offset_ns=offset)  # type: ignore[arg-type]
        if isinstance(result, Accepted) and result.control is not None:
            check_control(result.control)
    if i.control is not None:
        check_control(i.control)
    for stop in (STOP, StopCommand(StopPhase.HOLDING, 0.0, -1.0, 0.0, 0.0)):
        control, _ = i.stop_commands(stop, 0, hazard=True)
        assert control is not None


# --- exact answers (what the stack reads back) -------------------------------------------------


def test_every_rejection_says_exactly_why() -> None:
    i = intake(features=frozenset())
    assert i.accept(ack(NOW + 101 * MS), NOW) == Rejected(  # type: ignore[arg-type]
        RejectCode.FUTURE_STAMP, "stamp more than 100 ms ahead of the gateway's clock"
    )
    assert i.accept(ack(NOW - 501 * MS), NOW) == Rejected(  # type: ignore[arg-type]
        RejectCode.OLD_DATA, "stamp older than max_command_age_ms"
    )
    i.accept(ack(NOW), NOW)  # type: ignore[arg-type]
    assert i.accept(ack(NOW - 1), NOW) == Rejected(  # type: ignore[arg-type]
        RejectCode.OUT_OF_ORDER, "stamp older than the newest accepted"
    )
    assert i.accept(VehicleStateCommand(gear=1, horn=True), NOW) == Rejected(
        RejectCode.FEATURE_NOT_ENABLED, "not enabled here: gear, horn"
    )
    assert intake(control_kind="basic").accept(ack(NOW), NOW) == Rejected(  # type: ignore[arg-type]
        RejectCode.WRONG_CONTROL_KIND, "this gateway takes vehicle_control_command"
    )
    i.close()
    assert i.accept(ack(NOW), NOW) == Rejected(  # type: ignore[arg-type]
        RejectCode.SHUTTING_DOWN, "the gateway is shutting down"
    )
    strict = Intake(IntakeConfig(), SafetyStateMachine(on_violation="raise"))
    strict.machine.update(None, VehicleStateReport(gear=Gear.DRIVE))
    answer = strict.accept(ack(NOW, speed=80.0, accel=9.0), NOW)  # type: ignore[arg-type]
    assert answer == Rejected(RejectCode.SAFETY_VIOLATION, "clamp_past_threshold")


def test_a_fresh_intake_has_sent_nothing() -> None:
    i = intake()
    assert i.control is None
    assert i.state == VehicleStateCommand()
    assert i.findings == ()
    assert i.closed is False


def test_an_accepted_state_command_carries_its_stamp_and_flags() -> None:
    i = intake(features=ALL)
    first = i.accept(VehicleStateCommand(blinker=Blinker.LEFT), NOW)
    assert isinstance(first, Accepted)
    assert first.fresh is False
    assert first.unstamped is True
    assert first.state == VehicleStateCommand(stamp_ns=NOW, blinker=Blinker.LEFT)
    assert i.state.stamp_ns == NOW
    offset = 10**18
    stamped = i.accept(
        VehicleStateCommand(NOW - MS + offset, blinker=2), NOW, clock_offset_ns=offset
    )
    assert isinstance(stamped, Accepted)
    assert stamped.unstamped is False
    assert stamped.state is not None
    assert stamped.state.stamp_ns == NOW - MS
    assert i.findings == i.machine.findings()
    control = i.accept(ack(NOW + MS), NOW + MS)  # type: ignore[arg-type]
    assert isinstance(control, Accepted)
    assert control.fresh is True
    assert control.unstamped is False
    assert control.state is None
    assert isinstance(i.findings, tuple)


def test_basic_commands_are_restamped_and_both_filters_apply() -> None:
    i = intake(control_kind="basic", accel_filter_hz=1.0, steer_filter_hz=1.0)
    offset = 10**18
    i.accept(VehicleControlCommand(NOW + offset, 0.0, 0.0, 0.0), NOW, clock_offset_ns=offset)
    out = i.accept(
        VehicleControlCommand(NOW + 100 * MS + offset, 2.0, 0.0, 0.2),
        NOW + 100 * MS,
        clock_offset_ns=offset,
    )
    assert isinstance(out, Accepted)
    assert isinstance(out.control, VehicleControlCommand)
    alpha = 1 - math.exp(-0.1 * 2 * math.pi)
    assert out.control.stamp_ns == NOW + 100 * MS
    assert out.control.front_wheel_angle_rad == pytest.approx(0.2 * alpha)
    assert out.control.long_accel_mps2 == pytest.approx(2.0 * alpha)


def test_the_high_level_law_exactly() -> None:
    i = intake(control_kind="high_level")
    first = i.accept(HighLevelControlCommand(NOW, math.nan, math.nan), NOW)
    second = i.accept(HighLevelControlCommand(NOW + MS, 2.0, 0.0), NOW + MS)
    assert first == Accepted(
        AckermannControlCommand(
            NOW, AckermannLateralCommand(NOW, 0.0, 0.0), LongitudinalCommand(NOW, 0.0, 0.0, 0.0)
        ),
        fresh=True,
    )
    assert isinstance(second, Accepted)
    assert second.control == AckermannControlCommand(
        NOW + MS,
        AckermannLateralCommand(NOW + MS, 0.0, 0.0),
        LongitudinalCommand(NOW + MS, 2.0, 2.0, 0.0),  # gain 1/s * (2 - 0) m/s
    )
    fast = intake(control_kind="high_level")
    fast.machine.update(VehicleOdometry(NOW, velocity_mps=1e308), None)
    out = fast.accept(HighLevelControlCommand(NOW, 5.0, 0.0), NOW)
    assert isinstance(out, Accepted)
    assert isinstance(out.control, AckermannControlCommand)
    assert out.control.longitudinal.acceleration == -3.0  # an absurd speed: brake at the limit


@pytest.mark.parametrize(
    ("gear", "velocity", "sent"),
    [
        (Gear.DRIVE, 0.4, 0.4),
        (Gear.LOW, -0.4, 0.0),
        (Gear.REVERSE, 0.0, 0.0),
        (Gear.NEUTRAL, -0.4, -0.4),
        (Gear.PARK, 0.4, 0.4),
    ],
)
def test_the_stop_keeps_a_target_that_agrees_with_the_gear(
    gear: Gear, velocity: float, sent: float
) -> None:
    i = intake(control_kind="basic")
    i.machine.update(None, VehicleStateReport(gear=gear))
    stop = StopCommand(StopPhase.DECELERATING, velocity, -0.5, 0.02, 0.1)
    control, _ = i.stop_commands(stop, NOW, hazard=True)
    assert control == VehicleControlCommand(NOW, -0.5, sent, 0.1, 0.0)


def test_the_raw_stop_brake_follows_the_braking_limit() -> None:
    cfg = StateMachineConfig(
        accel_limits=Limits(-4.0, 2.0, 1.0),
        timeout_accel_mps2=2.0,
        raw_brake_limits=Limits(0, 80, 20),
    )
    r = Intake(IntakeConfig(control_kind="raw"), SafetyStateMachine(cfg))
    control, _ = r.stop_commands(
        StopCommand(StopPhase.DECELERATING, 1.0, -1.0, 0, 0), 0, hazard=True
    )
    assert control == RawControlCommand(0, 0, 20, 0, 0)  # 1 of 4 m/s^2: a quarter of 80
    with pytest.raises(ValueError, match="must allow braking"):
        StateMachineConfig(accel_limits=Limits(0.0, 3.0, 1.0))


def test_a_violation_names_every_kind_it_found() -> None:
    i = Intake(IntakeConfig(features=ALL), SafetyStateMachine(on_violation="raise"))
    i.machine.update(VehicleOdometry(velocity_mps=10.0), VehicleStateReport(gear=Gear.DRIVE))
    i.accept(ack(NOW, accel=9.0), NOW)  # type: ignore[arg-type]
    answer = i.accept(VehicleStateCommand(NOW, wiper=2), NOW)
    assert answer == Rejected(
        RejectCode.SAFETY_VIOLATION, "clamp_past_threshold, wipers_on_headlights_on"
    )
