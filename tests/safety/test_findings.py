"""Every report says exactly what it is about: its field, the value asked for and the one used.

A stack reads these to learn why a command was changed; each is stated here as a literal.
"""

from __future__ import annotations

import math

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
from vigateway.safety import (
    DbwState,
    DbwStateMachine,
    Finding,
    Limits,
    LowPassFilter,
    SafetyStateMachine,
    SafetyViolation,
    StateMachineConfig,
    StateMachineReport,
    StopConfig,
    StopPhase,
    plan_smooth_stop,
)
from vigateway.safety.filters import HighFrequencyDetector
from vigateway.safety.supervisor import Motion, Phase, StopReason, Supervisor, SupervisorConfig

R = StateMachineReport
MS = 1_000_000


def ack(speed: float = 0.0, accel: float = 0.0, steer: float = 0.0, stamp: int = 0) -> object:
    return AckermannControlCommand(
        stamp,
        AckermannLateralCommand(stamp, steer, 0.0),
        LongitudinalCommand(stamp, speed, accel, 0.0),
    )


@pytest.fixture
def sm() -> SafetyStateMachine:
    return SafetyStateMachine(StateMachineConfig())


def test_a_new_machine_believes_drive_not_ready_and_has_found_nothing(
    sm: SafetyStateMachine,
) -> None:
    assert sm.state == VehicleStateReport(gear=Gear.DRIVE, mode=ReportedMode.NOT_READY)
    assert sm.findings() == ()
    assert sm.reports() == ()


def test_a_clamp_names_the_field_and_both_values(sm: SafetyStateMachine) -> None:
    sm.compute_safe_commands(ack(accel=9.0))  # type: ignore[type-var]
    assert sm.findings() == (Finding(R.CLAMP_PAST_THRESHOLD, "acceleration", 9.0, 3.0),)
    sm.compute_safe_commands(ack(speed=math.nan))  # type: ignore[type-var]
    (f,) = sm.findings()
    assert (f.report, f.field, f.applied) == (R.CLAMP_PAST_THRESHOLD, "speed", 0.0)
    assert math.isnan(f.requested)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("command", "field"),
    [
        (VehicleControlCommand(velocity_mps=-2.0), "velocity_mps"),
        (ack(speed=-2.0), "speed"),
        (HighLevelControlCommand(velocity_mps=-2.0), "velocity_mps"),
    ],
)
def test_a_speed_against_the_gear_names_its_field(
    sm: SafetyStateMachine, command: object, field: str
) -> None:
    sm.update(VehicleOdometry(velocity_mps=3.0), VehicleStateReport(gear=Gear.DRIVE))
    sm.compute_safe_commands(command)  # type: ignore[type-var]
    assert Finding(R.SPEED_AGAINST_GEAR, field, -2.0, 0.0) in sm.findings()


def test_state_findings_name_their_fields(sm: SafetyStateMachine) -> None:
    sm.update(VehicleOdometry(velocity_mps=10.0), VehicleStateReport(gear=Gear.DRIVE))
    sm.compute_safe_commands(
        VehicleControlCommand(),
        VehicleStateCommand(blinker=99, wiper=Wiper.LOW, gear=Gear.PARK, horn=2),  # type: ignore[arg-type]
    )
    assert sm.findings() == (
        Finding(R.BAD_STATE, "blinker", 99, Blinker.NO_COMMAND),
        Finding(R.BAD_STATE, "horn", 2, False),
        Finding(R.WIPERS_ON_HEADLIGHTS_ON, "headlight", Headlight.NO_COMMAND, Headlight.ON),
        Finding(R.REMOVE_GEAR_COMMAND, "gear", Gear.PARK, Gear.NO_COMMAND),
    )


def test_a_bad_mode_becomes_no_command() -> None:
    sm = SafetyStateMachine()
    out = sm.compute_safe_commands(VehicleControlCommand(), VehicleStateCommand(mode=7))
    assert out.state is not None
    assert out.state.mode == Mode.NO_COMMAND
    assert sm.findings() == (Finding(R.BAD_STATE, "mode", 7, Mode.NO_COMMAND),)


def test_report_findings_name_their_fields(sm: SafetyStateMachine) -> None:
    sm.update(VehicleOdometry(velocity_mps=2.0, front_wheel_angle_rad=0.1), None)
    sm.update(VehicleOdometry(velocity_mps=math.inf), VehicleStateReport(gear=99, horn=3))  # type: ignore[arg-type]
    found = sm.findings()
    assert Finding(R.BAD_STATE, "velocity_mps", math.inf, 2.0) in found
    assert Finding(R.BAD_STATE, "gear", 99, Gear.DRIVE) in found
    assert Finding(R.BAD_STATE, "horn", 3, False) in found


def test_high_frequency_findings_carry_the_value_and_the_rms(sm: SafetyStateMachine) -> None:
    for k in range(12):
        sign = 1 if k % 2 else -1
        sm.compute_safe_commands(ack(accel=2.0 * sign, steer=0.3 * sign, stamp=k * 10 * MS))  # type: ignore[type-var]
    found = {f.report: f for f in sm.findings()}
    accel = found[R.HIGH_FREQUENCY_ACCELERATION_COMMAND]
    steer = found[R.HIGH_FREQUENCY_STEER_COMMAND]
    assert (accel.field, accel.requested) == ("acceleration", 2.0)
    assert (steer.field, steer.requested) == ("steering", 0.3)
    assert isinstance(accel.applied, float)
    assert accel.applied > 1.0  # the RMS, above the threshold
    assert isinstance(steer.applied, float)
    assert steer.applied > 0.05


def test_high_frequency_report_findings_carry_the_value_and_the_rms(
    sm: SafetyStateMachine,
) -> None:
    for k in range(12):
        sign = 1 if k % 2 else -1
        sm.update(VehicleOdometry(k * 10 * MS, 5.0 + 1.0 * sign, 0.2 * sign, 0.0), None)
    found = {f.report: f for f in sm.findings()}
    velocity = found[R.HIGH_FREQUENCY_VELOCITY_REPORT]
    steer = found[R.HIGH_FREQUENCY_STEER_REPORT]
    assert (velocity.field, velocity.requested) == ("velocity_mps", 6.0)
    assert (steer.field, steer.requested) == ("front_wheel_angle_rad", 0.2)
    assert isinstance(velocity.applied, float)
    assert velocity.applied > 0.5
    assert isinstance(steer.applied, float)
    assert steer.applied > 0.05


def test_a_violation_says_what_it_is() -> None:
    sm = SafetyStateMachine(on_violation="raise")
    with pytest.raises(SafetyViolation) as info:
        sm.compute_safe_commands(ack(accel=9.0, steer=2.0))  # type: ignore[type-var]
    assert str(info.value) == "safety violation: clamp_past_threshold"
    sm2 = SafetyStateMachine(on_violation="raise")
    for k in range(11):
        sign = 1 if k % 2 else -1
        try:
            sm2.compute_safe_commands(ack(accel=2.0 * sign, stamp=k * 10 * MS))  # type: ignore[type-var]
        except SafetyViolation:
            break
    with pytest.raises(SafetyViolation) as info:
        sm2.compute_safe_commands(ack(accel=2.0, stamp=200 * MS))  # type: ignore[type-var]
    assert str(info.value) == "safety violation: high_frequency_acceleration_command"


def test_the_timeout_command_is_stamped(sm: SafetyStateMachine) -> None:
    out = sm.timeout_commands(stamp_ns=42)
    assert out.state == VehicleStateCommand(stamp_ns=42, blinker=Blinker.HAZARD)


def test_one_steering_wheel_whatever_the_command_kind(sm: SafetyStateMachine) -> None:
    sm.compute_safe_commands(VehicleControlCommand(front_wheel_angle_rad=0.2))
    out = sm.compute_safe_commands(ack(steer=math.nan))  # type: ignore[type-var]
    assert isinstance(out.control, AckermannControlCommand)
    assert out.control.lateral.steering_tire_angle == 0.2  # held, not released


def test_the_raw_brake_is_held_as_the_integer_sent(sm: SafetyStateMachine) -> None:
    sm.compute_safe_commands(RawControlCommand(brake=40.4))  # type: ignore[arg-type]
    out = sm.compute_safe_commands(RawControlCommand(brake=math.nan))  # type: ignore[arg-type]
    assert out.control.brake == 40
    assert type(out.control.brake) is int


@pytest.mark.parametrize(
    ("velocity", "accel", "gear"),
    [
        (0.0, 0.5, Gear.DRIVE),  # exactly the deadzone: shifts
        (0.0, -0.5, Gear.REVERSE),
        (0.0, 0.49, None),
        (0.1, 0.6, None),  # already moving that way
        (0.1, -0.6, None),  # v_next = 0.1 - 0.06 keeps the sign: no shift yet
        (0.05, -0.6, Gear.REVERSE),  # v_next = 0.05 - 0.06 crosses zero
    ],
)
def test_the_automatic_shift_at_its_boundaries(
    velocity: float, accel: float, gear: Gear | None
) -> None:
    sm = SafetyStateMachine(StateMachineConfig())
    report = Gear.REVERSE if accel > 0 else Gear.DRIVE
    sm.update(VehicleOdometry(velocity_mps=velocity), VehicleStateReport(gear=report))
    out = sm.compute_safe_commands(VehicleControlCommand(long_accel_mps2=accel))
    if gear is None:
        assert out.state is None
    else:
        assert out.state is not None
        assert out.state.gear == gear


@pytest.mark.parametrize(
    ("velocity", "target", "shift"),
    [(0.0, 0.1, Gear.DRIVE), (0.0, -0.1, Gear.REVERSE), (0.0, 0.0, None), (0.3, 0.3, None)],
)
def test_the_high_level_shift_follows_the_target(
    velocity: float, target: float, shift: Gear | None
) -> None:
    sm = SafetyStateMachine(StateMachineConfig())
    sm.update(VehicleOdometry(velocity_mps=velocity), VehicleStateReport(gear=Gear.NEUTRAL))
    out = sm.compute_safe_commands(HighLevelControlCommand(velocity_mps=target))
    got = out.state.gear if out.state is not None else None
    assert got == shift


def test_limits_at_their_edges() -> None:
    assert Limits(-1.0, 1.0, 0.0).threshold == 0.0  # a zero threshold is allowed
    lim = Limits(-1.0, 1.0, 0.5)
    assert lim.contains(-1.0)
    assert lim.contains(1.0)
    assert not lim.contains(1.0000001)
    cfg = StateMachineConfig(time_step_ms=100, state_transition_timeout_ms=100, hf_window_ms=100)
    assert cfg.state_transition_timeout_ms == 100
    assert StateMachineConfig(gear_shift_velocity_threshold_mps=5.0)
    with pytest.raises(
        ValueError,
        match=r"^StateMachineConfig.gear_shift_velocity_threshold_mps must be at most 5, got 5.5$",
    ):
        StateMachineConfig(gear_shift_velocity_threshold_mps=5.5)
    with pytest.raises(
        ValueError, match=r"state_transition_timeout_ms \(50\) must be >= time_step_ms \(100\)"
    ):
        StateMachineConfig(state_transition_timeout_ms=50)


def test_the_high_frequency_detector_starts_from_its_first_sample() -> None:
    d = HighFrequencyDetector(5.0, 250, 1.0)
    d.update(0.0, 0)
    d.update(1.0, 1)  # one nanosecond later: counted
    after_1ns = d.mean_square()
    assert after_1ns > 0
    d.update(1.0, 10 * MS)
    assert d.mean_square() > after_1ns
    d.reset()
    assert d.mean_square() == 0
    assert not d.flagged
    d.update(3.0, 0)  # after a reset the first sample starts the filter again
    d.update(3.0, 10 * MS)
    assert d.mean_square() == 0


# --- the supervisor, the stop and the enable handshake at their edges ------------------------


def test_supervisor_edges() -> None:
    assert SupervisorConfig(resume_cycles=1).resume_cycles == 1
    sup = Supervisor(SupervisorConfig(command_timeout_ms=200, resume_cycles=3), 0)
    assert sup.reason is None
    assert sup.stop_plan is None
    sup.command(0)
    sup.stop(StopReason.STALE_COMMANDS, 0, Motion())
    sup.engage()
    t = 10 * MS
    for _ in range(2):  # commands exactly the timeout apart are still consecutive
        sup.command(t)
        t += 200 * MS
    state = {"stale_reports": False, "reports_seen": True, "bus_ok": True}
    assert sup.tick(t - 200 * MS, Motion(), **state) is not Phase.ACTIVE  # two of three
    sup.command(t)
    assert sup.tick(t + 200 * MS, Motion(), **state) is Phase.ACTIVE  # last one 200 ms ago


def test_a_plan_from_standstill_has_no_motion_and_holds_with_no_jerk() -> None:
    plan = plan_smooth_stop(
        StopConfig(), velocity_mps=0.0, accel_mps2=0.0, front_wheel_angle_rad=0.0, start_ns=0
    )
    assert (plan.speed_mps, plan.accel_mps2, plan.segments) == (0.0, 0.0, ())
    hold = plan.at(0)
    assert (hold.phase, hold.velocity_mps, hold.jerk_mps3) == (StopPhase.HOLDING, 0.0, 0.0)


@pytest.mark.parametrize(
    ("s0", "a0", "segments"),
    [
        (3.0, -3.0, ((2.0, 1.5),)),  # a0^2 / 2J == s0: ease out only
        (1.0, -2.0, ((2.0 / 1.5, 1.5),)),
        (0.5, 1.0, None),  # too slow for the full deceleration: two segments
    ],
)
def test_the_stop_profile_segments(
    s0: float, a0: float, segments: tuple[tuple[float, float], ...] | None
) -> None:
    config = StopConfig(decel_mps2=2.0, jerk_mps3=1.5)
    plan = plan_smooth_stop(
        config, velocity_mps=s0, accel_mps2=a0, front_wheel_angle_rad=0.0, start_ns=0
    )
    got = [x for s in plan.segments for x in (s.duration_s, s.jerk_mps3)]
    if segments is None:
        peak = math.sqrt(1.5 * s0 + a0 * a0 / 2)
        segments = (((a0 + peak) / 1.5, -1.5), (peak / 1.5, 1.5))
    assert got == pytest.approx([x for seg in segments for x in seg])


def test_the_stop_profile_at_exactly_the_full_deceleration() -> None:
    plan = plan_smooth_stop(
        StopConfig(decel_mps2=2.0, jerk_mps3=2.0),
        velocity_mps=2.0,  # peak = sqrt(J s0) = 2 = decel
        accel_mps2=0.0,
        front_wheel_angle_rad=0.0,
        start_ns=0,
    )
    got = [x for s in plan.segments for x in (s.duration_s, s.jerk_mps3)]
    assert got == pytest.approx([1.0, -2.0, 0.0, 0.0, 1.0, 2.0])


def test_the_enable_needs_both_first_commands_every_time() -> None:
    dbw = DbwStateMachine(0)
    for _ in range(2):  # the second time after a disengage, with everything reset
        dbw.user_request(True)
        dbw.state_cmd_sent()
        assert not dbw.enabled()
        dbw.control_cmd_sent()
        assert dbw.enabled()
        dbw.user_request(False)
        assert dbw.state is DbwState.DISABLED
    dbw.user_request(True)
    dbw.control_cmd_sent()
    assert not dbw.enabled()


def test_a_repeated_engage_keeps_the_first_commands_already_sent() -> None:
    dbw = DbwStateMachine(0)
    dbw.user_request(True)
    dbw.state_cmd_sent()
    dbw.control_cmd_sent()
    dbw.user_request(True)  # the stack repeats its engage while the request is out
    assert dbw.enabled()
    dbw.control_cmd_sent()
    assert dbw.state is DbwState.ENABLE_SENT


def test_a_low_pass_reset_starts_again_from_its_initial_value() -> None:
    f = LowPassFilter(1.0)
    f.update(5.0, 0)
    f.reset(initial=2.0)
    assert f.output == 2.0
    assert f.update(7.0, 10 * MS) == 7.0  # the first sample after a reset initialises it
    assert f.update(7.0, 20 * MS) == 7.0


def test_the_high_frequency_window_is_bounded_at_any_sample_rate() -> None:
    d = HighFrequencyDetector(5.0, 250, 1.0)
    for k in range(50_000):  # one sample a microsecond, alternating: 50 ms of it
        d.update(2.0 if k % 2 else -2.0, k * 1000)
    assert len(d._energy) <= 257
    assert d.flagged
    sparse = HighFrequencyDetector(5.0, 250, 1.0)
    for k in range(50):  # the same signal a sample a millisecond: the same verdict
        sparse.update(2.0 if k % 2 else -2.0, k * MS)
    assert sparse.flagged


# --- more edges: each of these a mutant survived without ---------------------------------------


def test_a_held_raw_value_is_reported_as_the_integer_sent(sm: SafetyStateMachine) -> None:
    sm.compute_safe_commands(RawControlCommand(brake=40.4))  # type: ignore[arg-type]
    sm.compute_safe_commands(RawControlCommand(brake=math.nan))  # type: ignore[arg-type]
    (f,) = sm.findings()
    assert (f.field, f.applied) == ("brake", 40)
    assert type(f.applied) is int


def test_reported_enums_are_enums(sm: SafetyStateMachine) -> None:
    sm.update(None, VehicleStateReport(gear=2, blinker=4, mode=1, fuel=50))
    assert type(sm.state.gear) is Gear
    assert type(sm.state.blinker) is Blinker
    assert type(sm.state.mode) is ReportedMode
    assert type(sm.state.fuel) is int


def test_a_state_transition_times_out_strictly_after_the_timeout(sm: SafetyStateMachine) -> None:
    sm.update(None, VehicleStateReport(stamp_ns=0, headlight=Headlight.OFF))
    sm.compute_safe_commands(VehicleControlCommand(), VehicleStateCommand(0, headlight=2))
    sm.update(None, VehicleStateReport(stamp_ns=3000 * MS, headlight=Headlight.OFF))
    assert sm.findings() == ()
    sm.update(None, VehicleStateReport(stamp_ns=3000 * MS + 1, headlight=Headlight.OFF))
    assert sm.findings() == (
        Finding(R.STATE_TRANSITION_TIMEOUT, "headlight", Headlight.ON, Headlight.OFF),
    )


def test_the_automatic_shift_uses_the_step_in_seconds() -> None:
    sm = SafetyStateMachine(StateMachineConfig())
    sm.update(VehicleOdometry(velocity_mps=0.05997), VehicleStateReport(gear=Gear.DRIVE))
    out = sm.compute_safe_commands(VehicleControlCommand(long_accel_mps2=-0.6))
    assert out.state is not None  # 0.05997 - 0.6 * 0.1 < 0: it stops within the step
    assert out.state.gear == Gear.REVERSE


def test_the_high_level_shift_uses_the_measured_speed() -> None:
    sm = SafetyStateMachine(StateMachineConfig())
    sm.update(VehicleOdometry(velocity_mps=0.2), VehicleStateReport(gear=Gear.DRIVE))
    out = sm.compute_safe_commands(HighLevelControlCommand(stamp_ns=7, velocity_mps=-0.2))
    assert out.state is not None
    assert out.state.gear == Gear.REVERSE  # (-0.2 - 0.2) / 0.1 s brakes through zero
    assert out.control.stamp_ns == 7


def test_a_violation_lists_every_kind() -> None:
    sm = SafetyStateMachine(on_violation="raise")
    sm.update(VehicleOdometry(velocity_mps=10.0), VehicleStateReport(gear=Gear.DRIVE))
    with pytest.raises(SafetyViolation) as info:
        sm.compute_safe_commands(
            VehicleControlCommand(long_accel_mps2=9.0),
            VehicleStateCommand(wiper=Wiper.LOW),
        )
    assert str(info.value) == "safety violation: clamp_past_threshold, wipers_on_headlights_on"


def test_filter_settings_are_named_in_their_errors() -> None:
    with pytest.raises(ValueError, match=r"^cutoff_hz must be finite and > 0, got 0$"):
        LowPassFilter(0)
    with pytest.raises(ValueError, match=r"^window_ms must be finite and > 0, got 0$"):
        HighFrequencyDetector(5.0, 0, 1.0)
    with pytest.raises(ValueError, match=r"^rms_threshold must be finite and > 0, got -1$"):
        HighFrequencyDetector(5.0, 250, -1)


def test_a_low_pass_takes_a_sample_one_nanosecond_later_and_survives_overflow() -> None:
    f = LowPassFilter(1.0)
    f.update(0.0, 0)
    assert f.update(1e6, 1) > 0
    g = LowPassFilter(1.0)
    g.update(1e308, 0)
    assert g.update(-1e308, 1000 * 10**9) == -1e308  # the step overflowed: start over there


def test_the_high_frequency_window_and_buckets_at_their_edges() -> None:
    d = HighFrequencyDetector(5.0, 1, 1.0)  # a 1 ms window, 3906 ns buckets
    d.update(0.0, 0)
    d.update(1.0, 100_000)
    d.update(1.0, 1_100_000)  # exactly one window after the first entry: it expires
    assert len(d._energy) == 1
    b = HighFrequencyDetector(5.0, 256, 1.0)  # 1 ms buckets
    b.update(0.0, 0)
    b.update(1.0, MS)
    b.update(1.0, 2 * MS)  # exactly one bucket after the entry: a new entry
    assert len(b._energy) == 2


@pytest.mark.parametrize(
    ("s0", "a0"),
    [(1.0, -1.0), (0.05, 0.5), (2.0, -2.0)],  # not the ease-out case, each for another reason
)
def test_only_hard_braking_near_standstill_is_the_ease_out(s0: float, a0: float) -> None:
    plan = plan_smooth_stop(
        StopConfig(decel_mps2=2.0, jerk_mps3=1.5),
        velocity_mps=s0,
        accel_mps2=a0,
        front_wheel_angle_rad=0.0,
        start_ns=0,
    )
    assert len(plan.segments) >= 2
    assert all(s.duration_s >= 0 for s in plan.segments)


def test_defaults_of_reset_and_the_timeout_command(sm: SafetyStateMachine) -> None:
    f = LowPassFilter(1.0)
    f.update(5.0, 0)
    f.reset()
    assert f.output == 0.0
    assert sm.timeout_commands().control.stamp_ns == 0
