"""Commands into and reports out of the vehicle interface.

The values are those of the autoware_auto_msgs IDL, so a stack that speaks Autoware.Auto finds
the numbers it knows. Every message is an immutable value; enum fields are typed ``int`` and
accept plain ints as well as the IntEnums below (an IntEnum compares equal to its int), because a
value off the wire may be unknown and the safety core must be able to see, report and replace it.

Units are in the field names: ``_ns`` nanoseconds, ``_mps`` m/s, ``_mps2`` m/s^2, ``_rad``
radians (left positive). ``stamp_ns`` is a time in nanoseconds on the sender's clock; commands and
reports that are compared with one another must be stamped on one clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum, StrEnum
from typing import Literal

NS_PER_MS = 1_000_000
"""Nanoseconds per millisecond: stamps are ns, settings ms."""

ControlKind = Literal["ackermann", "basic", "raw", "high_level"]
"""The control command kinds (basic = VehicleControlCommand); a gateway accepts one."""


class ViFeature(StrEnum):
    """Optional vehicle features; a platform declares which it supports."""

    GEAR = "gear"
    HEADLIGHTS = "headlights"
    HORN = "horn"
    WIPERS = "wipers"
    HAND_BRAKE = "hand_brake"
    HAZARD_LIGHTS = "hazard_lights"
    TURN_INDICATORS = "turn_indicators"


class Blinker(IntEnum):
    """Turn signal command and report values."""

    NO_COMMAND = 0
    OFF = 1
    LEFT = 2
    RIGHT = 3
    HAZARD = 4


class Headlight(IntEnum):
    """Headlight command and report values."""

    NO_COMMAND = 0
    OFF = 1
    ON = 2
    HIGH = 3


class Wiper(IntEnum):
    """Wiper command and report values."""

    NO_COMMAND = 0
    OFF = 1
    LOW = 2
    HIGH = 3
    CLEAN = 14


class Gear(IntEnum):
    """Gear command and report values (a report never carries NO_COMMAND)."""

    NO_COMMAND = 0
    DRIVE = 1
    REVERSE = 2
    PARK = 3
    LOW = 4
    NEUTRAL = 5


class Mode(IntEnum):
    """Mode requested by a state command or a mode change request."""

    NO_COMMAND = 0
    AUTONOMOUS = 1
    MANUAL = 2


class ReportedMode(IntEnum):
    """Mode reported by the vehicle."""

    AUTONOMOUS = 1
    MANUAL = 2
    DISENGAGED = 3
    NOT_READY = 4


@dataclass(frozen=True, slots=True)
class VehicleControlCommand:
    """Basic control command (deprecated in Autoware.Auto in favour of Ackermann)."""

    stamp_ns: int = 0
    long_accel_mps2: float = 0.0
    velocity_mps: float = 0.0
    front_wheel_angle_rad: float = 0.0
    rear_wheel_angle_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class AckermannLateralCommand:
    """Steering part of an Ackermann command: tire angle [rad, left +] and its rate [rad/s]."""

    stamp_ns: int = 0
    steering_tire_angle: float = 0.0
    steering_tire_rotation_rate: float = 0.0


@dataclass(frozen=True, slots=True)
class LongitudinalCommand:
    """Longitudinal part of an Ackermann command: speed [m/s], acceleration, jerk [m/s^3]."""

    stamp_ns: int = 0
    speed: float = 0.0
    acceleration: float = 0.0
    jerk: float = 0.0


@dataclass(frozen=True, slots=True)
class AckermannControlCommand:
    """Control command of the Autoware control stack: lateral and longitudinal parts."""

    stamp_ns: int = 0
    lateral: AckermannLateralCommand = field(default_factory=AckermannLateralCommand)
    longitudinal: LongitudinalCommand = field(default_factory=LongitudinalCommand)


@dataclass(frozen=True, slots=True)
class RawControlCommand:
    """Actuator command in platform units (for example percent pedal, steering-wheel counts)."""

    stamp_ns: int = 0
    throttle: int = 0
    brake: int = 0
    front_steer: int = 0
    rear_steer: int = 0


@dataclass(frozen=True, slots=True)
class HighLevelControlCommand:
    """Target velocity [m/s] and path curvature [1/m, left +]."""

    stamp_ns: int = 0
    velocity_mps: float = 0.0
    curvature: float = 0.0


ControlCommand = (
    VehicleControlCommand | AckermannControlCommand | RawControlCommand | HighLevelControlCommand
)
"""Any of the four control command kinds."""


@dataclass(frozen=True, slots=True)
class VehicleStateCommand:
    """Body and drivetrain command; NO_COMMAND (0) leaves a field as it is."""

    stamp_ns: int = 0
    blinker: int = Blinker.NO_COMMAND
    headlight: int = Headlight.NO_COMMAND
    wiper: int = Wiper.NO_COMMAND
    gear: int = Gear.NO_COMMAND
    mode: int = Mode.NO_COMMAND
    hand_brake: bool = False
    horn: bool = False


@dataclass(frozen=True, slots=True)
class ModeChangeRequest:
    """Engage (AUTONOMOUS) or disengage (MANUAL) the drive-by-wire system."""

    mode: Mode


@dataclass(frozen=True, slots=True)
class EmergencyRequest:
    """The stack or an operator asks for an emergency stop (``emergency=False``: asks no more).

    The stop holds until an :class:`EmergencyClear`; the end of the request does not end it.
    """

    stamp_ns: int = 0
    emergency: bool = True


@dataclass(frozen=True, slots=True)
class EmergencyClear:
    """The explicit end of a held emergency stop (refused while the request still stands)."""

    stamp_ns: int = 0


@dataclass(frozen=True, slots=True)
class EmergencyHeartbeat:
    """The external emergency watcher is alive (``[emergency] heartbeat_timeout_ms``)."""

    stamp_ns: int = 0


Emergency = EmergencyRequest | EmergencyClear | EmergencyHeartbeat
"""The emergency stop's messages (done by the node, never by the intake)."""
EMERGENCY_MESSAGES = (EmergencyRequest, EmergencyClear, EmergencyHeartbeat)


@dataclass(frozen=True, slots=True)
class VehicleStateReport:
    """Body and drivetrain state as the vehicle reports it; fuel in percent (0-100)."""

    stamp_ns: int = 0
    fuel: int = 0
    blinker: int = Blinker.OFF
    headlight: int = Headlight.OFF
    wiper: int = Wiper.OFF
    gear: int = Gear.PARK
    mode: int = ReportedMode.NOT_READY
    hand_brake: bool = False
    horn: bool = False


@dataclass(frozen=True, slots=True)
class VehicleOdometry:
    """Measured vehicle speed [m/s, forward +] and wheel angles [rad, left +]."""

    stamp_ns: int = 0
    velocity_mps: float = 0.0
    front_wheel_angle_rad: float = 0.0
    rear_wheel_angle_rad: float = 0.0
