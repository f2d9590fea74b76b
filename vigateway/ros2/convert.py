"""Autoware's messages to and from :mod:`vigateway.messages`: every translation in one place.

The enum codes differ: Autoware's ``GearCommand`` counts ``NONE 0, NEUTRAL 1, DRIVE 2 ...
DRIVE_18 19, REVERSE 20, REVERSE_2 21, PARK 22, LOW 23, LOW_2 24``, vigateway's :class:`Gear`
``DRIVE 1, REVERSE 2, PARK 3, LOW 4, NEUTRAL 5``; the turn indicators and the hazard lights are
two commands in Autoware and one blinker in vigateway. The tables below are the whole
translation; a code in none of them is refused (the caller counts it), never guessed.

Stamps: ``builtin_interfaces/Time`` is seconds and nanoseconds of the clock the gateway's
``node.stamp_clock`` names, the nanoseconds the intake takes.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    Blinker,
    Gear,
    LongitudinalCommand,
    Mode,
    ReportedMode,
    VehicleOdometry,
    VehicleStateCommand,
    VehicleStateReport,
)

_NS = 1_000_000_000
_MAX_SEC = 2**31 - 1
_FLOAT32_MAX = 3.4028234663852886e38

GEAR_COMMAND: dict[int, Gear] = {
    0: Gear.NO_COMMAND,
    1: Gear.NEUTRAL,
    **dict.fromkeys(range(2, 20), Gear.DRIVE),  # DRIVE .. DRIVE_18
    20: Gear.REVERSE,
    21: Gear.REVERSE,  # REVERSE_2
    22: Gear.PARK,
    23: Gear.LOW,
    24: Gear.LOW,  # LOW_2
}
"""Autoware ``GearCommand.command`` -> vigateway gear (a kit's extra gears are its main one)."""

GEAR_REPORT: dict[Gear, int] = {
    Gear.NO_COMMAND: 0,
    Gear.NEUTRAL: 1,
    Gear.DRIVE: 2,
    Gear.REVERSE: 20,
    Gear.PARK: 22,
    Gear.LOW: 23,
}
"""vigateway gear -> Autoware ``GearReport.report``."""

TURN_COMMAND: dict[int, Blinker] = {
    0: Blinker.NO_COMMAND,
    1: Blinker.OFF,  # DISABLE
    2: Blinker.LEFT,  # ENABLE_LEFT
    3: Blinker.RIGHT,  # ENABLE_RIGHT
}
"""Autoware ``TurnIndicatorsCommand.command`` -> vigateway blinker."""

HAZARD_NO_COMMAND, HAZARD_DISABLE, HAZARD_ENABLE = 0, 1, 2
HAZARD_COMMANDS = frozenset({HAZARD_NO_COMMAND, HAZARD_DISABLE, HAZARD_ENABLE})

TURN_REPORT: dict[Blinker, int] = {
    Blinker.OFF: 1,
    Blinker.LEFT: 2,
    Blinker.RIGHT: 3,
    Blinker.HAZARD: 1,  # the hazard lights are their own report
}
"""vigateway blinker -> Autoware ``TurnIndicatorsReport.report``."""

CONTROL_MODE_REPORT: dict[ReportedMode, int] = {
    ReportedMode.AUTONOMOUS: 1,
    ReportedMode.MANUAL: 4,
    ReportedMode.DISENGAGED: 5,
    ReportedMode.NOT_READY: 6,
}
"""vigateway reported mode -> Autoware ``ControlModeReport.mode``."""

MODE_REQUEST: dict[int, Mode] = {0: Mode.NO_COMMAND, 1: Mode.AUTONOMOUS, 4: Mode.MANUAL}
"""Autoware ``ControlModeCommand`` request mode -> vigateway mode; 2 and 3 (steering only,
velocity only) are not offered: refused."""


class RefusedError(ValueError):
    """A sample that has no vigateway meaning (an unknown code, a stamp out of range)."""

    def __init__(self, code: str, reason: str) -> None:
        super().__init__(reason)
        self.code = code
        self.reason = reason


def stamp_ns(time: Any) -> int:
    """Nanoseconds of a ``builtin_interfaces/Time`` (0 stays 0: unstamped).

    ``nanosec`` of a second or more is no time (``builtin_interfaces`` keeps it below 10^9).
    """
    if not 0 <= int(time.nanosec) < _NS:
        raise RefusedError("bad_stamp", f"a stamp's nanosec is {time.nanosec}, not below 10^9")
    return int(time.sec) * _NS + int(time.nanosec)


def to_time(types: SimpleNamespace, ns: int) -> Any:
    """A ``builtin_interfaces/Time`` of ``ns`` (clamped to the type's range)."""
    sec, nanosec = divmod(max(ns, 0), _NS)
    return types.Time(min(sec, _MAX_SEC), nanosec)


def _float32(name: str, value: float) -> float:
    value = _finite(name, value)
    if abs(value) > _FLOAT32_MAX:
        raise RefusedError("out_of_range", f"{name} is {value}, past float32")
    return value


def _finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise RefusedError("not_finite", f"{name} is {value}")
    return float(value)


def control(msg: Any) -> AckermannControlCommand:
    """An Autoware control command as vigateway's Ackermann command.

    A Universe ``Control`` whose ``is_defined_*`` flag is false has that value unset: 0.0, as
    a command that leaves it out of the UDP link. NaN or infinity is refused here: the intake
    would refuse it too, but Autoware's stack is told which field. A zero stamp is refused:
    Autoware stamps every control command, and an all-zero sample is an unset one.
    """
    stamp = stamp_ns(msg.stamp)
    if stamp == 0:
        raise RefusedError("unstamped", "Control.stamp is zero: an unset message, not a command")
    lat, lon = msg.lateral, msg.longitudinal
    rate = lat.steering_tire_rotation_rate
    if not getattr(lat, "is_defined_steering_tire_rotation_rate", True):
        rate = 0.0
    accel = lon.acceleration if getattr(lon, "is_defined_acceleration", True) else 0.0
    jerk = lon.jerk if getattr(lon, "is_defined_jerk", True) else 0.0
    speed = lon.velocity if hasattr(lon, "velocity") else lon.speed
    return AckermannControlCommand(
        stamp,
        AckermannLateralCommand(
            stamp_ns(lat.stamp),
            _finite("lateral.steering_tire_angle", lat.steering_tire_angle),
            _finite("lateral.steering_tire_rotation_rate", rate),
        ),
        LongitudinalCommand(
            stamp_ns(lon.stamp),
            _finite("longitudinal.velocity", speed),
            _finite("longitudinal.acceleration", accel),
            _finite("longitudinal.jerk", jerk),
        ),
    )


def gear_command(msg: Any) -> VehicleStateCommand:
    """A ``GearCommand`` as a state command that changes the gear only."""
    gear = GEAR_COMMAND.get(int(msg.command))
    if gear is None:
        raise RefusedError("unknown_gear", f"GearCommand.command {msg.command} is no Autoware gear")
    return VehicleStateCommand(stamp_ns(msg.stamp), gear=gear)


def blinker(turn: int, hazard: int) -> Blinker:
    """The one blinker of Autoware's latest turn-indicator and hazard-light commands.

    Hazards on win; hazards off leave the turn indicators' command (off when there is none).
    """
    if turn not in TURN_COMMAND:
        raise RefusedError(
            "unknown_turn_indicators", f"TurnIndicatorsCommand.command {turn} is unknown"
        )
    if hazard not in HAZARD_COMMANDS:
        raise RefusedError(
            "unknown_hazard_lights", f"HazardLightsCommand.command {hazard} is unknown"
        )
    if hazard == HAZARD_ENABLE:
        return Blinker.HAZARD
    chosen = TURN_COMMAND[turn]
    if hazard == HAZARD_DISABLE and chosen is Blinker.NO_COMMAND:
        return Blinker.OFF
    return chosen


def mode_request(mode: int) -> Mode:
    """The mode a ``ControlModeCommand`` asks for."""
    chosen = MODE_REQUEST.get(int(mode))
    if chosen is None:
        raise RefusedError("unsupported_mode", f"control mode {mode} is not offered (1 or 4)")
    return chosen


def engage(msg: Any) -> Mode:
    """An ``Engage`` as a mode request."""
    return Mode.AUTONOMOUS if msg.engage else Mode.MANUAL


def odometry_reports(
    types: SimpleNamespace, odometry: VehicleOdometry, stamp: int, *, auto: bool
) -> list[Any]:
    """The velocity and steering reports of an odometry (and Auto's ``VehicleOdometry``).

    ``VelocityReport`` is in frame ``base_link`` with no lateral speed (none is measured). A
    value that is not finite, or past float32's range (a DBC's float64 signal), is refused, not
    sent: an unknown speed is no speed of 0 (Autoware: an unknown status is not published).
    """
    speed = _float32("odometry.velocity_mps", odometry.velocity_mps)
    front = _float32("odometry.front_wheel_angle_rad", odometry.front_wheel_angle_rad)
    rear = _float32("odometry.rear_wheel_angle_rad", odometry.rear_wheel_angle_rad)
    time = to_time(types, stamp)
    out = [
        types.VelocityReport(types.Header(time, "base_link"), speed, 0.0, 0.0),
        types.SteeringReport(time, front),
    ]
    if auto:
        out.append(types.VehicleOdometry(time, speed, front, rear))
    return out


def state_reports(types: SimpleNamespace, report: VehicleStateReport, stamp: int) -> list[Any]:
    """The gear, turn-indicator, hazard-light and control-mode reports of a state report.

    A value with no Autoware code is left out.
    """
    time = to_time(types, stamp)
    out: list[Any] = []
    gear = _lookup(GEAR_REPORT, Gear, report.gear)
    if gear is not None:
        out.append(types.GearReport(time, gear))
    turn = _lookup(TURN_REPORT, Blinker, report.blinker)
    if turn is not None:
        out.append(types.TurnIndicatorsReport(time, turn))
        out.append(types.HazardLightsReport(time, 2 if report.blinker == Blinker.HAZARD else 1))
    mode = _lookup(CONTROL_MODE_REPORT, ReportedMode, report.mode)
    if mode is not None:
        out.append(types.ControlModeReport(time, mode))
    return out


def vehicle_state_report(types: SimpleNamespace, report: VehicleStateReport, stamp: int) -> Any:
    """The Auto generation's ``VehicleStateReport``: its codes are vigateway's own."""
    return types.VehicleStateReport(
        to_time(types, stamp),
        min(max(int(report.fuel), 0), 255),
        *(_code(getattr(report, k)) for k in ("blinker", "headlight", "wiper", "gear", "mode")),
        bool(report.hand_brake),
        bool(report.horn),
    )


def _code(value: int) -> int:
    """A uint8 code; one outside 0-255 (a kit's unknown value) is 0, never wrapped into another."""
    return int(value) if 0 <= int(value) <= 255 else 0


def _lookup(table: dict[Any, int], enum: type, value: int) -> int | None:
    try:
        return table.get(enum(value))
    except ValueError:
        return None
