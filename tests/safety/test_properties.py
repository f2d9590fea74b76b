"""Invariants of the safety core, for any sequence of commands and reports of any value."""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from vigateway.messages import (
    AckermannControlCommand,
    Gear,
    Headlight,
    HighLevelControlCommand,
    VehicleControlCommand,
    VehicleStateCommand,
    VehicleStateReport,
    Wiper,
)
from vigateway.safety import (
    SafetyStateMachine,
    StateMachineReport,
)

from .strategies import (
    CFG,
    MS,
    Command,
    Report,
    check_control,
    controls,
    steps,
)

RUNNING = (Wiper.LOW, Wiper.HIGH)
FORWARD = (Gear.DRIVE, Gear.LOW)


def check_direction(out: object, gear: int) -> None:
    """The target speed never points against the reported gear."""
    match out:
        case AckermannControlCommand():
            speed = out.longitudinal.speed
        case VehicleControlCommand() | HighLevelControlCommand():
            speed = out.velocity_mps
        case _:
            return
    if gear in FORWARD:
        assert speed >= 0
    if gear == Gear.REVERSE:
        assert speed <= 0


@settings(max_examples=400, suppress_health_check=[HealthCheck.too_slow])
@given(steps)
def test_any_sequence_is_made_safe(sequence: list[Command | Report]) -> None:
    sm = SafetyStateMachine(CFG, on_violation="warn")
    # The test's own account of what the vehicle last said, independent of the machine's.
    velocity: float = 0.0
    gear: int = Gear.DRIVE
    for step in sequence:
        if isinstance(step, Report):
            sm.update(step.odometry, step.state)  # never raises in warn mode
            if step.odometry is not None:
                velocity = step.odometry.velocity_mps
            if step.state is not None and step.state.gear in (
                *FORWARD,
                Gear.REVERSE,
                Gear.PARK,
                Gear.NEUTRAL,
            ):
                gear = step.state.gear
            continue
        out = sm.compute_safe_commands(step.control, step.state)  # type: ignore[type-var]
        assert type(out.control) is type(step.control)
        check_control(out.control)
        check_direction(out.control, gear)
        for finding in sm.findings():
            assert finding.report in sm.reports()
        if out.state is None:
            continue
        moving = (
            not math.isfinite(velocity) or abs(velocity) > CFG.gear_shift_velocity_threshold_mps
        )
        if moving and out.state.gear != Gear.NO_COMMAND:
            # At speed only Drive <-> Low passes.
            assert out.state.gear in FORWARD
            assert gear in FORWARD
        if out.state.wiper in RUNNING:
            assert out.state.headlight in (Headlight.ON, Headlight.HIGH)
        for name in ("blinker", "headlight", "wiper", "gear", "mode"):
            assert isinstance(getattr(out.state, name), int)
        assert isinstance(out.state.horn, bool)
        assert isinstance(out.state.hand_brake, bool)
    timeout = sm.timeout_commands()
    check_control(timeout.control)


@given(st.lists(controls, max_size=30))
def test_timeout_command_is_always_within_limits(controls_: list[object]) -> None:
    sm = SafetyStateMachine(CFG)
    for c in controls_:
        sm.compute_safe_commands(c)  # type: ignore[type-var]
    out = sm.timeout_commands()
    assert abs(out.control.long_accel_mps2) <= CFG.timeout_accel_mps2
    assert out.control.front_wheel_angle_rad == 0.0


class RequestTracking(RuleBasedStateMachine):
    """Requests against a vehicle that may or may not follow: the timeout fires exactly once for
    each request that was never satisfied within the timeout, and never for a satisfied one."""

    def __init__(self) -> None:
        super().__init__()
        self.sm = SafetyStateMachine(CFG)
        self.now_ms = 0
        self.reported = Headlight.OFF
        self.pending: tuple[Headlight, int] | None = None  # (value, stamp of first request)
        self.fired = False
        self.sm.update(None, VehicleStateReport(stamp_ns=0, headlight=self.reported))

    @rule(value=st.sampled_from([Headlight.OFF, Headlight.ON, Headlight.HIGH]))
    def request(self, value: Headlight) -> None:
        self.sm.compute_safe_commands(
            VehicleControlCommand(),
            VehicleStateCommand(stamp_ns=self.now_ms * MS, headlight=value),
        )
        if value == self.reported:
            self.pending = None
        elif self.pending is None or self.pending[0] != value:
            self.pending = (value, self.now_ms)
            self.fired = False

    @rule(dt_ms=st.integers(0, 2500))
    def time_passes(self, dt_ms: int) -> None:
        self.now_ms += dt_ms
        self.report(self.reported)

    @precondition(lambda self: self.pending is not None)
    @rule()
    def vehicle_follows(self) -> None:
        assert self.pending is not None
        self.report(self.pending[0])

    @rule(value=st.sampled_from([Headlight.OFF, Headlight.ON, Headlight.HIGH]))
    def vehicle_changes_by_itself(self, value: Headlight) -> None:
        self.report(value)

    def report(self, value: Headlight) -> None:
        self.reported = value
        self.sm.update(None, VehicleStateReport(stamp_ns=self.now_ms * MS, headlight=value))
        timed_out = StateMachineReport.STATE_TRANSITION_TIMEOUT in self.sm.reports()
        expected = False
        if self.pending is not None:
            if self.pending[0] == value:
                self.pending = None
            elif not self.fired and self.now_ms - self.pending[1] > CFG.state_transition_timeout_ms:
                self.fired = True
                expected = True
        assert timed_out == expected

    @invariant()
    def belief_follows_the_vehicle(self) -> None:
        assert self.sm.state.headlight == self.reported


RequestTracking.TestCase.settings = settings(max_examples=200, stateful_step_count=40)
TestRequestTracking = RequestTracking.TestCase
