"""Command intake: every decision that admits a command, before it reaches the vehicle.

The link (or any other source) decodes a message and hands it here with the time it arrived on
the gateway's monotonic clock. :meth:`Intake.accept` answers :class:`Accepted` (the safe commands
to send from now on) or :class:`Rejected` (a code from :class:`RejectCode` and a reason), and
changes nothing when it rejects. In order:

1. After :meth:`Intake.close` (the gateway is shutting down) everything is ``shutting_down``:
   an engage during the orderly stop cannot undo it.
2. A mode change is accepted as it is (the platform's enable handshake acts on it).
3. A control command of another kind than the configured one is ``wrong_control_kind``; a state
   command that uses a feature the gateway does not have live is ``feature_not_enabled``.
4. Stamps: 0 means "now" (the arrival, counted as unstamped); a realtime stamp is moved onto the
   monotonic clock with the offset of the moment it arrived. Then, on the gateway's clock,
   a stamp more than ``max_future_ms`` after the arrival is ``future_stamp`` (one command from
   the far future would otherwise make every later command look out of order), one more than
   ``max_age_ms`` before it is ``old_data`` and, for control commands, one older than the newest
   accepted is ``out_of_order``. The nested stamps of an Ackermann command take the admitted one.
5. ``high_level``: the curvature becomes a tire angle (the wheelbase), the target speed an
   acceleration (a proportional law on the measured speed, within the limits).
6. The optional low-pass filters on acceleration and steering (stamp-driven).
7. :class:`~vigateway.safety.state_machine.SafetyStateMachine` makes the command safe; in raise
   mode a violation is ``safety_violation`` and the last safe commands stay.

A state command is made safe together with the last admitted control command (or a neutral one).
:meth:`Intake.stop_commands` turns a point of the smooth stop into the configured control kind.
Pure and total: no value of any field (ints of any size, every float) makes a call raise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Any

from vigateway.messages import (
    NS_PER_MS,
    AckermannControlCommand,
    AckermannLateralCommand,
    Blinker,
    ControlCommand,
    ControlKind,
    Gear,
    HighLevelControlCommand,
    LongitudinalCommand,
    Mode,
    ModeChangeRequest,
    RawControlCommand,
    VehicleControlCommand,
    VehicleStateCommand,
    ViFeature,
)
from vigateway.safety.filters import LowPassFilter, finite_float
from vigateway.safety.limits import Limits
from vigateway.safety.state_machine import (
    Finding,
    SafeCommands,
    SafetyStateMachine,
    SafetyViolation,
)
from vigateway.safety.stop import StopCommand

KINDS: dict[str, type[ControlCommand]] = {
    "ackermann": AckermannControlCommand,
    "basic": VehicleControlCommand,
    "raw": RawControlCommand,
    "high_level": HighLevelControlCommand,
}

_MESSAGE_NAMES = {
    "ackermann": "ackermann_control_command",
    "basic": "vehicle_control_command",
    "raw": "raw_control_command",
    "high_level": "high_level_control_command",
}


class RejectCode(StrEnum):
    """Why a command was not admitted (the link's ``error`` codes)."""

    SHUTTING_DOWN = "shutting_down"
    WRONG_CONTROL_KIND = "wrong_control_kind"
    FEATURE_NOT_ENABLED = "feature_not_enabled"
    FUTURE_STAMP = "future_stamp"
    OLD_DATA = "old_data"
    OUT_OF_ORDER = "out_of_order"
    SAFETY_VIOLATION = "safety_violation"
    BUSY = "busy"
    """Not the intake's: the gateway's budget for all senders together was spent."""
    EMERGENCY_HELD = "emergency_held"
    """Not the intake's: a clear of the emergency stop that may not clear it yet."""


@dataclass(frozen=True, slots=True)
class IntakeConfig:
    """What the intake admits; see the module's docstring for each rule."""

    control_kind: ControlKind = "ackermann"
    features: frozenset[ViFeature] = frozenset()
    max_age_ms: float = 500
    max_future_ms: float = 100
    accel_filter_hz: float | None = None
    steer_filter_hz: float | None = None
    high_level_gain_per_s: float = 1.0
    wheelbase_m: float = 2.7

    def __post_init__(self) -> None:
        if self.control_kind not in KINDS:
            msg = f"IntakeConfig.control_kind must be one of {sorted(KINDS)}"
            raise ValueError(msg)
        for name in ("max_age_ms", "max_future_ms", "high_level_gain_per_s", "wheelbase_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                msg = f"IntakeConfig.{name} must be finite and > 0, got {value!r}"
                raise ValueError(msg)


@dataclass(frozen=True, slots=True)
class Accepted:
    """An admitted message: the safe commands to send from now on (or the mode asked for)."""

    control: ControlCommand | None = None
    """The safe control command, None for a mode change."""
    state: VehicleStateCommand | None = None
    mode: Mode | None = None
    fresh: bool = False
    """A control command: the stack is alive (the command watchdog is fed)."""
    unstamped: bool = False


@dataclass(frozen=True, slots=True)
class Rejected:
    """A message that changed nothing."""

    code: RejectCode
    reason: str


Message = ControlCommand | VehicleStateCommand | ModeChangeRequest
"""What the intake takes."""


def tire_angle_for_curvature(curvature: float, wheelbase_m: float) -> float:
    """The front tire angle of a path curvature [1/m] (kinematic bicycle: tan = L * k)."""
    return math.atan(wheelbase_m * curvature)


def curvature_for_tire_angle(tire_angle_rad: float, wheelbase_m: float) -> float:
    """The path curvature [1/m] a front tire angle drives (the inverse of the above)."""
    return math.tan(tire_angle_rad) / wheelbase_m


def state_features(state: VehicleStateCommand) -> set[ViFeature]:
    """The optional features a state command uses."""
    used: set[ViFeature] = set()
    if state.gear != Gear.NO_COMMAND:
        used.add(ViFeature.GEAR)
    if state.blinker == Blinker.HAZARD:
        used.add(ViFeature.HAZARD_LIGHTS)
    elif state.blinker in (Blinker.LEFT, Blinker.RIGHT):
        used.add(ViFeature.TURN_INDICATORS)
    if state.headlight != 0:
        used.add(ViFeature.HEADLIGHTS)
    if state.wiper != 0:
        used.add(ViFeature.WIPERS)
    if state.horn:
        used.add(ViFeature.HORN)
    if state.hand_brake:
        used.add(ViFeature.HAND_BRAKE)
    return used


class Intake:
    """Admits commands for one gateway; owns the low-pass filters and the last safe commands."""

    def __init__(self, config: IntakeConfig, machine: SafetyStateMachine) -> None:
        self.config = config
        self.machine = machine
        self._max_age_ns = round(config.max_age_ms * NS_PER_MS)
        self._max_future_ns = round(config.max_future_ms * NS_PER_MS)
        self._accel_filter = (
            LowPassFilter(config.accel_filter_hz) if config.accel_filter_hz else None
        )
        self._steer_filter = (
            LowPassFilter(config.steer_filter_hz) if config.steer_filter_hz else None
        )
        self._newest_stamp_ns: int | None = None
        self._last_input: ControlCommand | None = None
        self._closed = False
        self.control: ControlCommand | None = None
        """The latest safe control command (None before the first)."""
        self.state = VehicleStateCommand()
        """The latest safe state command."""
        self.findings: tuple[Finding, ...] = ()
        """The safety state machine's findings of the last call (empty if it was not run)."""

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    def close(self) -> None:
        """The gateway is shutting down: refuse everything from now on."""
        self._closed = True

    def neutral(self) -> ControlCommand:
        """A command of the configured kind that asks for nothing."""
        return KINDS[self.config.control_kind]()

    def accept(
        self, message: Message, arrived_ns: int, *, clock_offset_ns: int | None = None
    ) -> Accepted | Rejected:
        """Admit ``message``, which arrived at ``arrived_ns`` (monotonic).

        ``clock_offset_ns``: realtime minus monotonic at the arrival, when the stack stamps on
        CLOCK_REALTIME; None when it stamps on the monotonic clock.
        """
        self.findings = ()
        if self._closed:
            return Rejected(RejectCode.SHUTTING_DOWN, "the gateway is shutting down")
        if isinstance(message, ModeChangeRequest):
            return Accepted(mode=message.mode)
        if isinstance(message, VehicleStateCommand):
            return self._state(message, arrived_ns, clock_offset_ns)
        return self._control(message, arrived_ns, clock_offset_ns)

    # --- admission ------------------------------------------------------------------------------

    def _stamp(
        self, stamp_ns: int, arrived_ns: int, clock_offset_ns: int | None
    ) -> tuple[int, bool] | Rejected:
        """The stamp on the gateway's clock and whether it was unstamped, or a rejection."""
        if stamp_ns == 0:
            return arrived_ns, True
        stamp = stamp_ns if clock_offset_ns is None else stamp_ns - clock_offset_ns
        if stamp - arrived_ns > self._max_future_ns:
            return Rejected(
                RejectCode.FUTURE_STAMP,
                f"stamp more than {self.config.max_future_ms:g} ms ahead of the gateway's clock",
            )
        if arrived_ns - stamp > self._max_age_ns:
            return Rejected(RejectCode.OLD_DATA, "stamp older than max_command_age_ms")
        return stamp, False

    def _state(
        self, state: VehicleStateCommand, arrived_ns: int, clock_offset_ns: int | None
    ) -> Accepted | Rejected:
        missing = state_features(state) - self.config.features
        if missing:
            names = ", ".join(sorted(missing))
            return Rejected(RejectCode.FEATURE_NOT_ENABLED, f"not enabled here: {names}")
        stamped = self._stamp(state.stamp_ns, arrived_ns, clock_offset_ns)
        if isinstance(stamped, Rejected):
            return stamped
        stamp, unstamped = stamped
        control = self._last_input or self.neutral()
        return self._make_safe(
            control, replace(state, stamp_ns=stamp), fresh=False, unstamped=unstamped
        )

    def _control(
        self, command: ControlCommand, arrived_ns: int, clock_offset_ns: int | None
    ) -> Accepted | Rejected:
        kind = KINDS[self.config.control_kind]
        if not isinstance(command, kind):
            name = _MESSAGE_NAMES[self.config.control_kind]
            return Rejected(RejectCode.WRONG_CONTROL_KIND, f"this gateway takes {name}")
        stamped = self._stamp(command.stamp_ns, arrived_ns, clock_offset_ns)
        if isinstance(stamped, Rejected):
            return stamped
        stamp, unstamped = stamped
        if self._newest_stamp_ns is not None and stamp < self._newest_stamp_ns:
            return Rejected(RejectCode.OUT_OF_ORDER, "stamp older than the newest accepted")
        command = _restamped(command, stamp)
        result = self._make_safe(command, None, fresh=True, unstamped=unstamped)
        # Order is kept among the commands that were looked at, violations included.
        self._newest_stamp_ns = stamp
        self._last_input = command
        return result

    def _make_safe(
        self,
        control: ControlCommand,
        state: VehicleStateCommand | None,
        *,
        fresh: bool,
        unstamped: bool,
    ) -> Accepted | Rejected:
        control = self._filter(self._high_level(control))
        try:
            safe: SafeCommands[Any] = self.machine.compute_safe_commands(control, state)
        except SafetyViolation as err:
            self.findings = err.findings
            return Rejected(RejectCode.SAFETY_VIOLATION, ", ".join(err.reports))
        self.findings = self.machine.findings()
        self.control = safe.control
        if safe.state is not None:
            self.state = safe.state
        return Accepted(safe.control, safe.state, fresh=fresh, unstamped=unstamped)

    # --- shaping --------------------------------------------------------------------------------

    def _high_level(self, command: ControlCommand) -> ControlCommand:
        """high_level: curvature -> tire angle (wheelbase), speed -> accel (a P controller)."""
        if not isinstance(command, HighLevelControlCommand):
            return command
        limits = self.machine.config
        speed = _clamped(limits.speed_limits, command.velocity_mps)
        # The measured speed is finite (the state machine keeps the last finite one), so the
        # law's value is finite or, for an absurd measured speed, infinite: clamped either way.
        measured = self.machine.odometry.velocity_mps
        accel, _ = limits.accel_limits.clamp(self.config.high_level_gain_per_s * (speed - measured))
        curvature = _clamped(limits.curvature_limits, command.curvature)
        steer, _ = limits.front_wheel_limits.clamp(
            tire_angle_for_curvature(curvature, self.config.wheelbase_m)
        )
        stamp = command.stamp_ns
        return AckermannControlCommand(
            stamp,
            AckermannLateralCommand(stamp, steer),
            LongitudinalCommand(stamp, speed, accel),
        )

    def _filter(self, command: ControlCommand) -> ControlCommand:
        accel_f, steer_f = self._accel_filter, self._steer_filter
        stamp = command.stamp_ns

        def smooth(f: LowPassFilter | None, value: float) -> float:
            return value if f is None else f.update(value, stamp)

        match command:
            case AckermannControlCommand():
                lat, lon = command.lateral, command.longitudinal
                return replace(
                    command,
                    lateral=replace(
                        lat, steering_tire_angle=smooth(steer_f, lat.steering_tire_angle)
                    ),
                    longitudinal=replace(lon, acceleration=smooth(accel_f, lon.acceleration)),
                )
            case VehicleControlCommand():
                return replace(
                    command,
                    long_accel_mps2=smooth(accel_f, command.long_accel_mps2),
                    front_wheel_angle_rad=smooth(steer_f, command.front_wheel_angle_rad),
                )
            case _:
                return command

    # --- the smooth stop in the configured kind --------------------------------------------------

    def stop_commands(
        self, stop: StopCommand, now_ns: int, *, hazard: bool
    ) -> tuple[ControlCommand, VehicleStateCommand]:
        """The control and state commands that carry one point of the smooth stop.

        Hazards on when the vehicle has them. ``raw``: no throttle, the brake in proportion to
        the deceleration asked for (full brake at the accel limit's minimum), the steering held.
        """
        state = VehicleStateCommand(
            stamp_ns=now_ns, blinker=Blinker.HAZARD if hazard else Blinker.NO_COMMAND
        )
        a, v, steer = stop.accel_mps2, stop.velocity_mps, stop.front_wheel_angle_rad
        # Rolling against the gear: the target is standstill, never the other way.
        gear = self.machine.state.gear
        if gear in (Gear.DRIVE, Gear.LOW):
            v = max(v, 0.0)
        elif gear == Gear.REVERSE:
            v = min(v, 0.0)
        limits = self.machine.config
        match self.config.control_kind:
            case "basic":
                return VehicleControlCommand(now_ns, a, v, steer), state
            case "raw":
                full = -limits.accel_limits.min  # above zero: the config guarantees braking
                brake = round(limits.raw_brake_limits.max * min(1.0, abs(a) / full))
                last = self.control
                held = last.front_steer if isinstance(last, RawControlCommand) else 0
                return RawControlCommand(now_ns, 0, brake, held), state
            case _:
                return (
                    AckermannControlCommand(
                        now_ns,
                        AckermannLateralCommand(now_ns, steer),
                        LongitudinalCommand(now_ns, v, a, stop.jerk_mps3),
                    ),
                    state,
                )


def _clamped(limits: Limits, value: float) -> float:
    """``value`` within ``limits``; the neutral value when it is not a finite number."""
    x = finite_float(value)
    return limits.neutral() if x is None else limits.clamp(x)[0]


def _restamped(command: ControlCommand, stamp: int) -> ControlCommand:
    """The command on the gateway's clock, nested stamps included."""
    if isinstance(command, AckermannControlCommand):
        return replace(
            command,
            stamp_ns=stamp,
            lateral=replace(command.lateral, stamp_ns=stamp),
            longitudinal=replace(command.longitudinal, stamp_ns=stamp),
        )
    return replace(command, stamp_ns=stamp)
