"""Limits and the configuration of the safety state machine, as plain validated data.

Everything here is a value: construct it, and it is either valid or a ``ValueError`` that names
the field. Defaults are the Autoware.Auto numbers where the original had one, otherwise
conservative values for a passenger car, documented beside each field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields


@dataclass(frozen=True, slots=True)
class Limits:
    """A closed range ``[min, max]`` and the clamp distance that is worth a warning.

    ``clamp`` moves a value into the range; a move of at least ``threshold`` is "past threshold"
    (the original's ``clamp_warn``). A non-finite value cannot be clamped: callers replace it with
    the field's safe value and always report it.
    """

    min: float
    max: float
    threshold: float

    def __post_init__(self) -> None:
        for name in ("min", "max", "threshold"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                msg = f"Limits.{name} must be a number, got {value!r}"
                raise ValueError(msg)
            if not math.isfinite(value):
                msg = f"Limits.{name} must be finite, got {value!r}"
                raise ValueError(msg)
        if self.min >= self.max:
            msg = f"Limits.min ({self.min}) must be below Limits.max ({self.max})"
            raise ValueError(msg)
        if self.threshold < 0:
            msg = f"Limits.threshold must be >= 0, got {self.threshold}"
            raise ValueError(msg)

    def clamp(self, value: float) -> tuple[float, bool]:
        """Return ``value`` moved into the range, and whether it moved by ``threshold`` or more.

        ``value`` must be finite.
        """
        clamped = min(max(self.min, value), self.max)
        return clamped, abs(clamped - value) >= self.threshold

    def neutral(self) -> float:
        """Return the value nearest to zero inside the range (the safe value of a rate or pedal)."""
        return min(max(self.min, 0), self.max)

    def contains(self, value: float) -> bool:
        """Return whether ``value`` lies in the closed range (False for NaN)."""
        return self.min <= value <= self.max


_MAXIMA: dict[str, float] = {
    # A value past these turns a rule off in all but name (a shift "at speed" above 1e300 m/s).
    "gear_shift_velocity_threshold_mps": 5.0,
    "time_step_ms": 10_000,
    "timeout_accel_mps2": 20.0,
    "state_transition_timeout_ms": 600_000,
    "auto_gear_shift_accel_deadzone_mps2": 20.0,
    "hf_cutoff_hz": 1_000,
    "hf_window_ms": 60_000,
    "hf_accel_command_rms_mps2": 100.0,
    "hf_steer_command_rms_rad": 10.0,
    "hf_velocity_report_rms_mps": 100.0,
    "hf_steer_report_rms_rad": 10.0,
}
"""The largest value each scalar setting may take."""


def _positive(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        msg = f"StateMachineConfig.{name} must be a number, got {value!r}"
        raise ValueError(msg)
    if not (math.isfinite(value) and value > 0):
        msg = f"StateMachineConfig.{name} must be finite and > 0, got {value!r}"
        raise ValueError(msg)
    if value > _MAXIMA[name]:
        msg = f"StateMachineConfig.{name} must be at most {_MAXIMA[name]:g}, got {value!r}"
        raise ValueError(msg)


@dataclass(frozen=True, slots=True)
class StateMachineConfig:
    """Configuration of :class:`~vigateway.safety.state_machine.SafetyStateMachine`.

    The first seven fields are those of the original ``StateMachineConfig`` with its defaults.
    The rest extend the clamps to every control field and set the high-frequency detector.

    High-frequency detection (``hf_*``): each checked channel is passed through a first-order
    high-pass filter with corner ``hf_cutoff_hz`` (the complement of the node's low-pass filter),
    and the mean square of its output over the last ``hf_window_ms`` (integrated over the stamps,
    divided by the full window) is compared with the channel's threshold squared. The defaults
    flag an alternating +/-2 m/s^2 command at 100 Hz within 8 samples and never a smooth ramp; a
    single step of the whole accel range (-3 -> +3 m/s^2) is also flagged, a step of half of it
    is not. Thresholds are RMS values in the channel's unit.
    """

    gear_shift_velocity_threshold_mps: float = 0.5
    accel_limits: Limits = field(default_factory=lambda: Limits(-3.0, 3.0, 1.0))
    front_wheel_limits: Limits = field(default_factory=lambda: Limits(-0.331, 0.331, 0.3))
    time_step_ms: float = 100
    timeout_accel_mps2: float = 3.0
    state_transition_timeout_ms: float = 3000
    auto_gear_shift_accel_deadzone_mps2: float = 0.5
    # Further clamps: one per control field.
    rear_wheel_limits: Limits = field(default_factory=lambda: Limits(-0.331, 0.331, 0.3))
    steer_rate_limits: Limits = field(default_factory=lambda: Limits(-0.6, 0.6, 0.3))
    """Steering tire rotation rate [rad/s]."""
    speed_limits: Limits = field(default_factory=lambda: Limits(-5.0, 35.0, 5.0))
    """Commanded speed [m/s]; negative is reverse."""
    jerk_limits: Limits = field(default_factory=lambda: Limits(-10.0, 10.0, 5.0))
    """Commanded jerk [m/s^3]."""
    curvature_limits: Limits = field(default_factory=lambda: Limits(-0.2, 0.2, 0.1))
    """Path curvature [1/m] of a high-level command."""
    raw_throttle_limits: Limits = field(default_factory=lambda: Limits(0, 100, 20))
    raw_brake_limits: Limits = field(default_factory=lambda: Limits(0, 100, 20))
    raw_steer_limits: Limits = field(default_factory=lambda: Limits(-100, 100, 20))
    """Raw actuator ranges in platform units (percent by default)."""
    # High-frequency detection.
    hf_cutoff_hz: float = 5.0
    hf_window_ms: float = 250
    hf_accel_command_rms_mps2: float = 1.0
    hf_steer_command_rms_rad: float = 0.05
    hf_velocity_report_rms_mps: float = 0.5
    hf_steer_report_rms_rad: float = 0.05

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name.endswith("_limits"):
                if not isinstance(value, Limits):
                    msg = f"StateMachineConfig.{f.name} must be Limits, got {value!r}"
                    raise ValueError(msg)
            else:
                _positive(f.name, value)
        accel = self.accel_limits
        if accel.min >= 0:
            msg = f"StateMachineConfig.accel_limits must allow braking (min < 0), got {accel.min}"
            raise ValueError(msg)
        if not accel.contains(self.timeout_accel_mps2):
            msg = (
                f"StateMachineConfig.timeout_accel_mps2 ({self.timeout_accel_mps2}) must lie in "
                f"accel_limits [{accel.min}, {accel.max}]"
            )
            raise ValueError(msg)
        if self.state_transition_timeout_ms < self.time_step_ms:
            timeout = self.state_transition_timeout_ms
            msg = (
                f"StateMachineConfig.state_transition_timeout_ms ({timeout}) must be >= "
                f"time_step_ms ({self.time_step_ms})"
            )
            raise ValueError(msg)
        if self.hf_window_ms < self.time_step_ms:
            msg = (
                f"StateMachineConfig.hf_window_ms ({self.hf_window_ms}) must be >= time_step_ms "
                f"({self.time_step_ms})"
            )
            raise ValueError(msg)

    @property
    def time_step_s(self) -> float:
        """Characteristic control period in seconds."""
        return self.time_step_ms / 1000.0
