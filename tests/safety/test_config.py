"""Limits and StateMachineConfig: invalid values are refused with the field named."""

from __future__ import annotations

import math

import pytest

from vigateway.safety import Limits, SafetyStateMachine, StateMachineConfig


def test_limits_clamp_and_threshold() -> None:
    lim = Limits(-1.0, 1.0, 0.5)
    assert lim.clamp(0.2) == (0.2, False)
    assert lim.clamp(1.4) == (1.0, False)
    assert lim.clamp(1.5) == (1.0, True)
    assert lim.clamp(-9.0) == (-1.0, True)
    assert lim.neutral() == 0.0
    assert Limits(2, 5, 1).neutral() == 2
    assert Limits(-5, -2, 1).neutral() == -2
    assert lim.contains(1.0)
    assert not lim.contains(math.nan)


@pytest.mark.parametrize(
    ("args", "error", "match"),
    [
        ((1.0, 1.0, 0.1), ValueError, r"Limits.min \(1.0\) must be below Limits.max \(1.0\)"),
        ((2.0, 1.0, 0.1), ValueError, "Limits.min"),
        ((0.0, 1.0, -0.1), ValueError, "Limits.threshold"),
        ((math.nan, 1.0, 0.1), ValueError, "Limits.min must be finite"),
        ((0.0, math.inf, 0.1), ValueError, "Limits.max must be finite"),
        (("0", 1.0, 0.1), ValueError, "Limits.min must be a number"),
        ((0.0, 1.0, True), ValueError, "Limits.threshold must be a number"),
    ],
)
def test_limits_rejects(args: tuple[object, object, object], error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        Limits(*args)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"gear_shift_velocity_threshold_mps": 0.0}, ValueError, "gear_shift_velocity_threshold"),
        ({"time_step_ms": -5}, ValueError, "time_step_ms"),
        ({"timeout_accel_mps2": 0.0}, ValueError, "timeout_accel_mps2"),
        ({"timeout_accel_mps2": 4.0}, ValueError, r"timeout_accel_mps2 \(4.0\) must lie in"),
        ({"state_transition_timeout_ms": 50}, ValueError, "state_transition_timeout_ms"),
        ({"auto_gear_shift_accel_deadzone_mps2": -1}, ValueError, "auto_gear_shift_accel"),
        ({"hf_cutoff_hz": math.nan}, ValueError, "hf_cutoff_hz"),
        ({"hf_window_ms": 50}, ValueError, r"hf_window_ms \(50\) must be >= time_step_ms"),
        ({"hf_accel_command_rms_mps2": math.inf}, ValueError, "hf_accel_command_rms_mps2"),
        ({"time_step_ms": "100"}, ValueError, "time_step_ms must be a number"),
        ({"accel_limits": (-3, 3, 1)}, ValueError, "accel_limits must be Limits"),
    ],
)
def test_config_rejects(kwargs: dict[str, object], error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        StateMachineConfig(**kwargs)  # type: ignore[arg-type]


def test_config_time_step_in_seconds() -> None:
    assert StateMachineConfig(time_step_ms=20, hf_window_ms=250).time_step_s == 0.02


def test_machine_rejects_unknown_violation_mode() -> None:
    with pytest.raises(ValueError, match="on_violation"):
        SafetyStateMachine(on_violation="ignore")  # type: ignore[arg-type]


def test_machine_exposes_config() -> None:
    cfg = StateMachineConfig(time_step_ms=50, hf_window_ms=250)
    assert SafetyStateMachine(cfg).config is cfg
    assert SafetyStateMachine().config == StateMachineConfig()
