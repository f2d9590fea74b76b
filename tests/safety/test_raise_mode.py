"""on_violation="raise": problematic reports raise SafetyViolation, with the safe commands."""

from __future__ import annotations

import pytest

from vigateway.messages import (
    Gear,
    VehicleControlCommand,
    VehicleOdometry,
    VehicleStateCommand,
    VehicleStateReport,
    Wiper,
)
from vigateway.safety import (
    PROBLEMATIC_REPORTS,
    SafetyStateMachine,
    SafetyViolation,
    StateMachineReport,
)

R = StateMachineReport
MS = 1_000_000


def test_clamp_past_threshold_raises_with_safe_commands() -> None:
    sm = SafetyStateMachine(on_violation="raise")
    with pytest.raises(SafetyViolation) as info:
        sm.compute_safe_commands(VehicleControlCommand(stamp_ns=3, long_accel_mps2=9.0))
    err = info.value
    assert err.reports == (R.CLAMP_PAST_THRESHOLD,)
    assert err.commands is not None
    assert err.commands.control == VehicleControlCommand(stamp_ns=3, long_accel_mps2=3.0)
    assert err.findings[0].field == "long_accel_mps2"
    assert "clamp_past_threshold" in str(err)
    assert sm.reports() == (R.CLAMP_PAST_THRESHOLD,)


def test_benign_reports_do_not_raise() -> None:
    sm = SafetyStateMachine(on_violation="raise")
    sm.update(VehicleOdometry(velocity_mps=10.0), VehicleStateReport(gear=Gear.DRIVE))
    out = sm.compute_safe_commands(
        VehicleControlCommand(), VehicleStateCommand(gear=Gear.PARK, wiper=Wiper.LOW, blinker=9)
    )
    assert set(sm.reports()) == {R.REMOVE_GEAR_COMMAND, R.WIPERS_ON_HEADLIGHTS_ON, R.BAD_STATE}
    assert out.state is not None


def test_transition_timeout_raises_from_update_after_updating() -> None:
    sm = SafetyStateMachine(on_violation="raise")
    sm.update(None, VehicleStateReport(stamp_ns=0, gear=Gear.PARK))
    sm.compute_safe_commands(VehicleControlCommand(), VehicleStateCommand(gear=Gear.DRIVE))
    with pytest.raises(SafetyViolation) as info:
        sm.update(None, VehicleStateReport(stamp_ns=4000 * MS, gear=Gear.PARK))
    assert info.value.commands is None
    assert info.value.reports == (R.STATE_TRANSITION_TIMEOUT,)
    assert sm.state.stamp_ns == 4000 * MS  # the report was taken in before raising


def test_raise_on_is_a_parameter() -> None:
    sm = SafetyStateMachine(on_violation="raise", raise_on=frozenset({R.REMOVE_GEAR_COMMAND}))
    sm.compute_safe_commands(VehicleControlCommand(long_accel_mps2=9.0))  # clamp: no raise
    sm.update(VehicleOdometry(velocity_mps=10.0), VehicleStateReport(gear=Gear.DRIVE))
    with pytest.raises(SafetyViolation):
        sm.compute_safe_commands(VehicleControlCommand(), VehicleStateCommand(gear=Gear.REVERSE))


def test_warn_mode_never_raises_on_the_same_inputs() -> None:
    sm = SafetyStateMachine(on_violation="warn")
    sm.compute_safe_commands(VehicleControlCommand(long_accel_mps2=9.0))
    assert sm.reports() == (R.CLAMP_PAST_THRESHOLD,)


def test_problematic_set() -> None:
    assert R.CLAMP_PAST_THRESHOLD in PROBLEMATIC_REPORTS
    assert R.STATE_TRANSITION_TIMEOUT in PROBLEMATIC_REPORTS
    assert R.BAD_STATE not in PROBLEMATIC_REPORTS
    assert R.WIPERS_ON_HEADLIGHTS_ON not in PROBLEMATIC_REPORTS
    assert R.REMOVE_GEAR_COMMAND not in PROBLEMATIC_REPORTS
