"""The safety state machine: every command that reaches the vehicle passes through here.

Ported from the Autoware.Auto vehicle interface (``SafetyStateMachine``), with its behaviours:

1. While ``|v| > gear_shift_velocity_threshold_mps`` a gear change is removed
   (REMOVE_GEAR_COMMAND) unless it is between Drive and Low.
2. Wipers LOW/HIGH force the headlights on (WIPERS_ON_HEADLIGHTS_ON): a state command that
   runs the wipers, or that turns the lamps off while the vehicle reports its wipers running,
   commands the headlights ON.
3. Every control field is clamped to its configured range; a non-finite value is replaced by the
   field's safe value (see ``_FIELDS``) and reported as CLAMP_PAST_THRESHOLD.
4. A clamp that moves a value by ``threshold`` or more raises CLAMP_PAST_THRESHOLD.
5. High-frequency content in the accel and steering commands, and in the velocity and steering
   reports, raises HIGH_FREQUENCY_* (see :class:`~vigateway.safety.filters.HighFrequencyDetector`;
   the original declared these and never implemented them).
6. A state command whose effect is not reported within ``state_transition_timeout_ms`` raises
   STATE_TRANSITION_TIMEOUT once for that request; a satisfied request never does. Request and
   report stamps must be on one clock.
7. The sign of a target speed follows the gear (Autoware's convention: negative in reverse). With
   Drive or Low reported a negative target speed becomes 0, with Reverse reported a positive one
   does (SPEED_AGAINST_GEAR): the vehicle brakes to a stop instead of driving the other way. The
   automatic gear shift still sees the speed asked for.

Unknown enum values in a state command become NO_COMMAND with BAD_STATE; unknown values in a
report keep the last believed value of that field, with BAD_STATE. Near standstill the automatic
gear shift of the original chooses Drive or Reverse from the commanded acceleration.

Everything here is pure: time comes in as message stamps, nothing is logged or sent. Reports of
the most recent call are read with :meth:`SafetyStateMachine.reports` (the kinds) and
:meth:`SafetyStateMachine.findings` (each with its field and values). With
``on_violation="raise"``, a call that raised one of the ``raise_on`` kinds raises
:class:`SafetyViolation` after its state is updated, carrying the safe commands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, is_dataclass, replace
from enum import IntEnum, StrEnum
from typing import Any, Generic, Literal, TypeVar, assert_never, get_type_hints

from vigateway.messages import (
    NS_PER_MS,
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
from vigateway.safety.filters import HighFrequencyDetector, finite_float
from vigateway.safety.limits import Limits, StateMachineConfig

M = TypeVar(
    "M",
    VehicleControlCommand,
    AckermannControlCommand,
    AckermannLateralCommand,
    LongitudinalCommand,
    RawControlCommand,
    HighLevelControlCommand,
)
"""A command, or a message nested in one, whose fields the clamp table names."""
C = TypeVar(
    "C",
    VehicleControlCommand,
    AckermannControlCommand,
    RawControlCommand,
    HighLevelControlCommand,
)


class StateMachineReport(StrEnum):
    """What the state machine noticed; the values are stable names for logs and the wire."""

    CLAMP_PAST_THRESHOLD = "clamp_past_threshold"
    BAD_STATE = "bad_state"
    WIPERS_ON_HEADLIGHTS_ON = "wipers_on_headlights_on"
    REMOVE_GEAR_COMMAND = "remove_gear_command"
    HIGH_FREQUENCY_ACCELERATION_COMMAND = "high_frequency_acceleration_command"
    HIGH_FREQUENCY_STEER_COMMAND = "high_frequency_steer_command"
    HIGH_FREQUENCY_VELOCITY_REPORT = "high_frequency_velocity_report"
    HIGH_FREQUENCY_STEER_REPORT = "high_frequency_steer_report"
    STATE_TRANSITION_TIMEOUT = "state_transition_timeout"
    SPEED_AGAINST_GEAR = "speed_against_gear"


PROBLEMATIC_REPORTS: frozenset[StateMachineReport] = frozenset(
    {
        StateMachineReport.CLAMP_PAST_THRESHOLD,
        StateMachineReport.HIGH_FREQUENCY_ACCELERATION_COMMAND,
        StateMachineReport.HIGH_FREQUENCY_STEER_COMMAND,
        StateMachineReport.HIGH_FREQUENCY_VELOCITY_REPORT,
        StateMachineReport.HIGH_FREQUENCY_STEER_REPORT,
        StateMachineReport.STATE_TRANSITION_TIMEOUT,
    }
)
"""The kinds that raise in ``on_violation="raise"`` mode unless ``raise_on`` says otherwise."""


@dataclass(frozen=True, slots=True)
class Finding:
    """One report with its reason: the field concerned, the value asked for and the value used."""

    report: StateMachineReport
    field: str
    requested: object
    applied: object


@dataclass(frozen=True, slots=True)
class SafeCommands(Generic[C]):
    """A control command made safe, and the state command to send with it (if any)."""

    control: C
    state: VehicleStateCommand | None = None


class SafetyViolation(Exception):  # noqa: N818 (the original's name, kept for its users)
    """A report of a problematic kind in ``on_violation="raise"`` mode.

    ``commands`` holds the safe commands of the call that raised (None when it was ``update``),
    so a caller may still send them; ``reports`` and ``findings`` are those of the call.
    """

    def __init__(
        self,
        commands: SafeCommands[VehicleControlCommand]
        | SafeCommands[AckermannControlCommand]
        | SafeCommands[RawControlCommand]
        | SafeCommands[HighLevelControlCommand]
        | None,
        findings: tuple[Finding, ...],
    ) -> None:
        self.commands = commands
        self.findings = findings
        self.reports = _kinds(findings)
        super().__init__("safety violation: " + ", ".join(self.reports))


def _kinds(findings: tuple[Finding, ...]) -> tuple[StateMachineReport, ...]:
    return tuple(dict.fromkeys(f.report for f in findings))


class _Fallback(StrEnum):
    """What replaces a non-finite value: the value nearest zero, or the last safe value."""

    NEUTRAL = "neutral"
    HOLD = "hold"


_FIELDS: dict[str, tuple[str, _Fallback]] = {
    # field name -> (StateMachineConfig limits attribute, non-finite fallback)
    "long_accel_mps2": ("accel_limits", _Fallback.NEUTRAL),
    "velocity_mps": ("speed_limits", _Fallback.NEUTRAL),
    "front_wheel_angle_rad": ("front_wheel_limits", _Fallback.HOLD),
    "rear_wheel_angle_rad": ("rear_wheel_limits", _Fallback.HOLD),
    "steering_tire_angle": ("front_wheel_limits", _Fallback.HOLD),
    "steering_tire_rotation_rate": ("steer_rate_limits", _Fallback.NEUTRAL),
    "speed": ("speed_limits", _Fallback.NEUTRAL),
    "acceleration": ("accel_limits", _Fallback.NEUTRAL),
    "jerk": ("jerk_limits", _Fallback.NEUTRAL),
    "curvature": ("curvature_limits", _Fallback.HOLD),
    "throttle": ("raw_throttle_limits", _Fallback.NEUTRAL),
    "brake": ("raw_brake_limits", _Fallback.HOLD),
    "front_steer": ("raw_steer_limits", _Fallback.HOLD),
    "rear_steer": ("raw_steer_limits", _Fallback.HOLD),
}
"""Clamp table. Steering and brake hold their last safe value on bad input (no sudden wheel or
pedal release); longitudinal demands fall to the value nearest zero (no drive demand)."""

# The field of the last safe value that a held field shares (one steering wheel, whatever the
# command kind).
_HOLD_KEY = {"steering_tire_angle": "front_wheel_angle_rad"}

_COMMAND_ENUMS: dict[str, type[IntEnum]] = {
    "blinker": Blinker,
    "headlight": Headlight,
    "wiper": Wiper,
    "gear": Gear,
    "mode": Mode,
}
_REPORT_ENUMS: dict[str, type[IntEnum]] = {
    "blinker": Blinker,
    "headlight": Headlight,
    "wiper": Wiper,
    "gear": Gear,
    "mode": ReportedMode,
}
_REPORT_VALUES: dict[str, frozenset[int]] = {
    **{name: frozenset(enum) - {0} for name, enum in _REPORT_ENUMS.items()},
    "fuel": frozenset(range(101)),
}
_FLAGS = ("hand_brake", "horn")
_FORWARD = frozenset({Gear.DRIVE, Gear.LOW})


class _Field(StrEnum):
    """What :meth:`SafetyStateMachine._clamped` does with one field."""

    COPY = "copy"
    CLAMP = "clamp"
    NESTED = "nested"


# Run once, at import: no test can reach a mutant of it (mutmut switches mutants at call
# time), so tests/safety/test_tables.py states each kind's plan as literals instead.
# pragma: no mutate start
def _plan(kind: type) -> tuple[tuple[str, _Field], ...]:
    """Each field of a command kind, in its order, with what the clamp table says of it."""
    hints = get_type_hints(kind)

    def what(name: str) -> _Field:
        if name in _FIELDS:
            return _Field.CLAMP
        return _Field.NESTED if is_dataclass(hints[name]) else _Field.COPY

    return tuple((f.name, what(f.name)) for f in fields(kind))


# pragma: no mutate end


_PLANS = {
    kind: _plan(kind)
    for kind in (
        VehicleControlCommand,
        AckermannControlCommand,
        AckermannLateralCommand,
        LongitudinalCommand,
        RawControlCommand,
        HighLevelControlCommand,
    )
}
"""What :meth:`SafetyStateMachine._clamped` does with each field, per kind: worked out once."""


def _as_enum(value: object, enum: type[IntEnum]) -> IntEnum | None:
    if isinstance(value, bool) or not isinstance(value, int):
        return None
    try:
        return enum(value)
    except ValueError:
        return None


def _valid_report_value(name: str, value: object) -> bool:
    if isinstance(value, bool) or not isinstance(value, int):
        return False
    return value in _REPORT_VALUES[name]


def _raises(on_violation: object) -> bool:
    """Whether ``on_violation`` asks for exceptions; anything but the two modes is refused.

    The parameter is typed as a ``Literal``, but callers that are not type-checked (a config
    read at run time, a plugin) may pass any object, so the check takes it as one.
    """
    if on_violation not in ("warn", "raise"):
        msg = f"on_violation must be 'warn' or 'raise', got {on_violation!r}"
        raise ValueError(msg)
    return on_violation == "raise"


@dataclass(slots=True)
class _Request:
    value: int | bool
    stamp_ns: int
    fired: bool = False


class SafetyStateMachine:
    """Makes control and state commands safe, given what the vehicle last reported.

    ``on_violation``: ``"warn"`` (default) only records reports; ``"raise"`` raises
    :class:`SafetyViolation` for the kinds in ``raise_on`` (default :data:`PROBLEMATIC_REPORTS`).
    In warn mode no command or report of any value makes a call raise.
    """

    def __init__(
        self,
        config: StateMachineConfig | None = None,
        on_violation: Literal["warn", "raise"] = "warn",
        raise_on: frozenset[StateMachineReport] = PROBLEMATIC_REPORTS,
    ) -> None:
        self._config = config if config is not None else StateMachineConfig()
        self._raise = _raises(on_violation)
        self._raise_on = frozenset(raise_on)
        # Belief about the vehicle: the original starts in Drive, not ready, at rest.
        self._state = VehicleStateReport(gear=Gear.DRIVE)  # the report's default: NOT_READY
        self._odometry = VehicleOdometry()
        self._velocity_known = True
        self._requests: dict[str, _Request] = {}
        self._held: dict[str, float] = {}
        self._findings: list[Finding] = []
        cfg = self._config
        self._hf_accel = HighFrequencyDetector(
            cfg.hf_cutoff_hz, cfg.hf_window_ms, cfg.hf_accel_command_rms_mps2
        )
        self._hf_steer = HighFrequencyDetector(
            cfg.hf_cutoff_hz, cfg.hf_window_ms, cfg.hf_steer_command_rms_rad
        )
        self._hf_velocity_report = HighFrequencyDetector(
            cfg.hf_cutoff_hz, cfg.hf_window_ms, cfg.hf_velocity_report_rms_mps
        )
        self._hf_steer_report = HighFrequencyDetector(
            cfg.hf_cutoff_hz, cfg.hf_window_ms, cfg.hf_steer_report_rms_rad
        )

    # ----------------------------------------------------------------------------------------
    # Public API

    @property
    def config(self) -> StateMachineConfig:
        """The configuration this machine was built with."""
        return self._config

    @property
    def state(self) -> VehicleStateReport:
        """The believed vehicle state (the last valid value of each reported field)."""
        return self._state

    @property
    def odometry(self) -> VehicleOdometry:
        """The last odometry (non-finite fields keep their last finite value)."""
        return self._odometry

    def reports(self) -> tuple[StateMachineReport, ...]:
        """The kinds of report raised by the most recent call, each once, in order raised."""
        return _kinds(tuple(self._findings))

    def findings(self) -> tuple[Finding, ...]:
        """Every report of the most recent call, with its field and values."""
        return tuple(self._findings)

    def compute_safe_commands(
        self, control: C, state: VehicleStateCommand | None = None
    ) -> SafeCommands[C]:
        """Return ``control`` clamped and ``state`` sanitized, plus any automatic gear shift."""
        self._findings = []
        safe_control, shift_accel = self._safe_control(control)
        safe_state = self._safe_state(control.stamp_ns, state, shift_accel)
        result = SafeCommands(safe_control, safe_state)
        self._raise_if_needed(result)
        return result

    def update(
        self, odometry: VehicleOdometry | None, state_report: VehicleStateReport | None
    ) -> None:
        """Take in what the vehicle reported; either may be None when only one arrived."""
        self._findings = []
        if odometry is not None:
            self._update_odometry(odometry)
        if state_report is not None:
            self._update_state(state_report)
        self._raise_if_needed(None)

    def timeout_commands(self, stamp_ns: int = 0) -> SafeCommands[VehicleControlCommand]:
        """Commands for a stale stack: hazards on, wheels straight, stop within one time step.

        The acceleration is ``-v / time_step`` clamped to ``+/-timeout_accel_mps2`` and to the
        accel limits (the original's timeout command).
        """
        cfg = self._config
        lo = max(-cfg.timeout_accel_mps2, cfg.accel_limits.min)
        hi = min(cfg.timeout_accel_mps2, cfg.accel_limits.max)
        accel = min(max(lo, -self._odometry.velocity_mps / cfg.time_step_s), hi)
        control = VehicleControlCommand(stamp_ns=stamp_ns, long_accel_mps2=accel)
        return SafeCommands(control, VehicleStateCommand(stamp_ns=stamp_ns, blinker=Blinker.HAZARD))

    # ----------------------------------------------------------------------------------------
    # Control

    def _add(
        self, report: StateMachineReport, name: str, requested: object, applied: object
    ) -> None:
        self._findings.append(Finding(report, name, requested, applied))

    def _clamp(self, name: str, value: object) -> float:
        attr, fallback = _FIELDS[name]
        limits: Limits = getattr(self._config, attr)
        hold_key = _HOLD_KEY.get(name, name)
        x = finite_float(value)
        if x is None:
            if fallback is _Fallback.HOLD:
                safe = self._held.get(hold_key, limits.neutral())
            else:
                safe = limits.neutral()
            self._add(StateMachineReport.CLAMP_PAST_THRESHOLD, name, value, safe)
        else:
            safe, past = limits.clamp(x)
            if safe != x and past:
                self._add(StateMachineReport.CLAMP_PAST_THRESHOLD, name, value, safe)
        if fallback is _Fallback.HOLD:
            self._held[hold_key] = safe
        return safe

    def _clamp_raw(self, name: str, value: object) -> int:
        attr, _ = _FIELDS[name]
        limits: Limits = getattr(self._config, attr)
        safe = self._clamp(name, value)
        # Raw values are integers in platform units: round, then stay inside the range.
        result = min(max(math.ceil(limits.min), round(safe)), math.floor(limits.max))
        if name in self._held:
            self._held[name] = result
        return result

    def _clamped(self, message: M) -> M:
        """``message`` with every field of the clamp table clamped, nested messages included.

        Fields in their order (the findings and the held values follow it); raw commands in
        whole platform units.
        """
        kind = type(message)
        clamp = self._clamp_raw if kind is RawControlCommand else self._clamp
        values: dict[str, Any] = {}
        for name, what in _PLANS[kind]:
            value = getattr(message, name)
            if what is _Field.CLAMP:
                value = clamp(name, value)
            elif what is _Field.NESTED:
                value = self._clamped(value)
            values[name] = value
        return kind(**values)

    def _geared(self, message: M, name: str) -> M:
        """``message`` with its target speed ``name`` following the gear (itself, if it does)."""
        speed = getattr(message, name)
        geared: dict[str, Any] = {name: self._with_gear(name, speed)}
        return message if geared[name] == speed else replace(message, **geared)

    def _safe_control(self, control: C) -> tuple[C, float | None]:
        """Return the clamped command and the acceleration that drives the automatic shift."""
        safe = self._clamped(control)
        match safe:
            case VehicleControlCommand():
                self._check_command_frequency(
                    safe.stamp_ns, safe.long_accel_mps2, safe.front_wheel_angle_rad
                )
                return self._geared(safe, "velocity_mps"), safe.long_accel_mps2
            case AckermannControlCommand():
                lon = safe.longitudinal
                accel, speed = lon.acceleration, lon.speed
                self._check_command_frequency(
                    safe.stamp_ns, accel, safe.lateral.steering_tire_angle
                )
                # Direction comes from the target speed: a deceleration towards standstill
                # (speed 0) never selects a gear.
                shift = accel if accel * speed > 0 else 0.0
                geared = self._geared(lon, "speed")
                return (safe if geared is lon else replace(safe, longitudinal=geared)), shift
            case RawControlCommand():
                return safe, None
            case HighLevelControlCommand():
                # The acceleration that reaches the target speed in one step, as for Ackermann.
                accel, _ = self._config.accel_limits.clamp(
                    (safe.velocity_mps - self._odometry.velocity_mps) / self._config.time_step_s
                )
                shift = accel if accel * safe.velocity_mps > 0 else 0.0
                return self._geared(safe, "velocity_mps"), shift
            case _:  # pragma: no cover - the type checker proves this unreachable
                assert_never(safe)

    def _with_gear(self, name: str, speed: float) -> float:
        """A target speed whose sign disagrees with the reported gear becomes 0."""
        gear = self._state.gear
        if (gear in _FORWARD and speed < 0) or (gear == Gear.REVERSE and speed > 0):
            self._add(StateMachineReport.SPEED_AGAINST_GEAR, name, speed, 0.0)
            return 0.0
        return speed

    def _check_command_frequency(self, stamp_ns: int, accel: float, steer: float) -> None:
        if self._hf_accel.update(accel, stamp_ns):
            self._add(
                StateMachineReport.HIGH_FREQUENCY_ACCELERATION_COMMAND,
                "acceleration",
                accel,
                math.sqrt(self._hf_accel.mean_square()),
            )
        if self._hf_steer.update(steer, stamp_ns):
            self._add(
                StateMachineReport.HIGH_FREQUENCY_STEER_COMMAND,
                "steering",
                steer,
                math.sqrt(self._hf_steer.mean_square()),
            )

    # ----------------------------------------------------------------------------------------
    # State

    def _safe_state(
        self, stamp_ns: int, state: VehicleStateCommand | None, shift_accel: float | None
    ) -> VehicleStateCommand | None:
        current_gear = self._state.gear
        if state is None:
            requested = self._automatic_gear_shift(shift_accel, current_gear)
            if requested == current_gear:
                return None
            generated = VehicleStateCommand(stamp_ns=stamp_ns, gear=requested)
            self._cache_requests(generated)
            return generated
        safe = self._sanitize(state)
        headlight = self._headlight_for_wipers(safe)
        if headlight is not None:
            self._add(
                StateMachineReport.WIPERS_ON_HEADLIGHTS_ON, "headlight", safe.headlight, headlight
            )
            safe = replace(safe, headlight=headlight)
        requested = self._automatic_gear_shift(shift_accel, safe.gear)
        safe = replace(safe, gear=Gear.NO_COMMAND if requested == current_gear else requested)
        if self._bad_gear_shift(safe.gear):
            self._add(StateMachineReport.REMOVE_GEAR_COMMAND, "gear", safe.gear, Gear.NO_COMMAND)
            safe = replace(safe, gear=Gear.NO_COMMAND)
        self._cache_requests(safe)
        return safe

    def _sanitize(self, state: VehicleStateCommand) -> VehicleStateCommand:
        values: dict[str, object] = {}
        for name, enum in _COMMAND_ENUMS.items():
            raw = getattr(state, name)
            member = _as_enum(raw, enum)
            if member is None:
                self._add(StateMachineReport.BAD_STATE, name, raw, enum(0))
                member = enum(0)
            values[name] = member
        self._take_flags(state, values)
        return VehicleStateCommand(stamp_ns=state.stamp_ns, **values)  # type: ignore[arg-type]

    def _take_flags(
        self, source: VehicleStateCommand | VehicleStateReport, values: dict[str, object]
    ) -> None:
        """The on/off fields: a bool as it is; anything else is unknown (BAD_STATE).

        An unknown one keeps the vehicle's reported value.
        """
        for name in _FLAGS:
            raw = getattr(source, name)
            if isinstance(raw, bool):
                values[name] = raw
            else:
                values[name] = getattr(self._state, name)
                self._add(StateMachineReport.BAD_STATE, name, raw, values[name])

    def _headlight_for_wipers(self, state: VehicleStateCommand) -> Headlight | None:
        """Return the headlight to command so that running wipers have headlights, if needed."""
        wiper = state.wiper if state.wiper != Wiper.NO_COMMAND else self._state.wiper
        if wiper not in (Wiper.LOW, Wiper.HIGH):
            return None
        if state.headlight in (Headlight.ON, Headlight.HIGH):
            return None
        if (
            state.headlight == Headlight.NO_COMMAND
            and state.wiper == Wiper.NO_COMMAND
            and self._state.headlight in (Headlight.ON, Headlight.HIGH)
        ):
            return None  # nothing asked of wipers or lamps, and the lamps are already on
        return Headlight.ON

    def _moving(self) -> bool:
        """Whether the vehicle may be above the gear-shift speed (unknown speed counts)."""
        threshold = self._config.gear_shift_velocity_threshold_mps
        return not self._velocity_known or abs(self._odometry.velocity_mps) > threshold

    def _bad_gear_shift(self, gear: int) -> bool:
        if gear == Gear.NO_COMMAND or not self._moving():
            return False
        current = self._state.gear
        if (current in _FORWARD) != (gear in _FORWARD):
            return True
        # Drive <-> Low passes; the same gear as now is harmless; nothing else passes.
        return gear not in _FORWARD and gear != current

    def _automatic_gear_shift(self, accel: float | None, gear: int) -> int:
        """The original's automatic Drive/Reverse choice near standstill."""
        if accel is None or gear == Gear.PARK or self._moving():
            return gear
        if abs(accel) < self._config.auto_gear_shift_accel_deadzone_mps2:
            return gear
        velocity = self._odometry.velocity_mps
        # Already moving the way the acceleration points (the next speed keeps its sign), or
        # decelerating without reaching zero within a step: the gear stays.
        v_next = velocity + accel * self._config.time_step_ms / 1000.0
        if velocity != 0 and velocity * v_next >= 0:
            return gear
        return Gear.DRIVE if accel > 0 else Gear.REVERSE

    def _cache_requests(self, state: VehicleStateCommand) -> None:
        for name in (*_COMMAND_ENUMS, *_FLAGS):
            value = getattr(state, name)
            if name not in _FLAGS and value == 0:
                continue  # NO_COMMAND asks for nothing and leaves a pending request alone
            pending = self._requests.get(name)
            if value == getattr(self._state, name):
                self._requests.pop(name, None)  # already so: nothing to wait for
            elif pending is None or pending.value != value:
                self._requests[name] = _Request(value, state.stamp_ns)

    # ----------------------------------------------------------------------------------------
    # Reports

    def _update_odometry(self, odometry: VehicleOdometry) -> None:
        stamp = odometry.stamp_ns
        known = self._odometry
        values: dict[str, float] = {}
        for name in ("velocity_mps", "front_wheel_angle_rad", "rear_wheel_angle_rad"):
            raw = getattr(odometry, name)
            x = finite_float(raw)
            if x is None:
                x = getattr(known, name)
                self._add(StateMachineReport.BAD_STATE, name, raw, x)
            values[name] = x
        self._velocity_known = finite_float(odometry.velocity_mps) is not None
        self._odometry = VehicleOdometry(stamp_ns=stamp, **values)
        if self._velocity_known and self._hf_velocity_report.update(values["velocity_mps"], stamp):
            self._add(
                StateMachineReport.HIGH_FREQUENCY_VELOCITY_REPORT,
                "velocity_mps",
                values["velocity_mps"],
                math.sqrt(self._hf_velocity_report.mean_square()),
            )
        if self._hf_steer_report.update(odometry.front_wheel_angle_rad, stamp):
            self._add(
                StateMachineReport.HIGH_FREQUENCY_STEER_REPORT,
                "front_wheel_angle_rad",
                odometry.front_wheel_angle_rad,
                math.sqrt(self._hf_steer_report.mean_square()),
            )

    def _update_state(self, report: VehicleStateReport) -> None:
        values: dict[str, object] = {}
        for name in _REPORT_VALUES:
            raw = getattr(report, name)
            if _valid_report_value(name, raw):
                enum = _REPORT_ENUMS.get(name)
                values[name] = raw if enum is None else enum(raw)
            else:
                values[name] = getattr(self._state, name)
                self._add(StateMachineReport.BAD_STATE, name, raw, values[name])
        self._take_flags(report, values)
        self._state = VehicleStateReport(stamp_ns=report.stamp_ns, **values)  # type: ignore[arg-type]
        self._check_requests(report.stamp_ns)

    def _check_requests(self, stamp_ns: int) -> None:
        timeout_ns = self._config.state_transition_timeout_ms * NS_PER_MS
        for name, request in list(self._requests.items()):
            reported = getattr(self._state, name)
            if reported == request.value:
                del self._requests[name]  # satisfied: never a timeout
            elif not request.fired and stamp_ns - request.stamp_ns > timeout_ns:
                request.fired = True
                self._add(
                    StateMachineReport.STATE_TRANSITION_TIMEOUT, name, request.value, reported
                )

    def _raise_if_needed(
        self,
        commands: SafeCommands[VehicleControlCommand]
        | SafeCommands[AckermannControlCommand]
        | SafeCommands[RawControlCommand]
        | SafeCommands[HighLevelControlCommand]
        | None,
    ) -> None:
        if self._raise and any(f.report in self._raise_on for f in self._findings):
            raise SafetyViolation(commands, tuple(self._findings))
