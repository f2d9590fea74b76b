"""The ROS 2 message types of Autoware's vehicle interface, as Cyclone DDS types.

Each is the DDS type that ``rosidl`` generates and ``rmw_cyclonedds`` puts on the wire: the type
name ``<package>::msg::dds_::<Name>_`` (``::srv::dds_::<Name>_Request_`` and ``_Response_`` for a
service), the fields of the ``.msg`` file in order, CDR little-endian. The layouts are those of
``autoware_msgs`` 1.1.0 to 1.12.0 (``autoware_control_msgs``, ``autoware_vehicle_msgs``: the
"universe" generation) and of ``autoware_auto_msgs`` (``autoware_auto_control_msgs``,
``autoware_auto_vehicle_msgs``: the "auto" generation), with ``tier4_vehicle_msgs`` for the
emergency request. Both generations share the vehicle messages' layouts; their control commands
differ (``Control`` carries ``control_time`` and the ``is_defined_*`` flags).

A service request and reply carry ``rmw_cyclonedds``' request header first: the client's writer
handle (``uint64``) and the request's sequence number (``int64``).

No ``from __future__ import annotations`` here: Cyclone DDS reads the field types from the
annotations, which must be the types themselves.
"""

from dataclasses import dataclass, field
from types import SimpleNamespace, new_class
from typing import Literal

from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t

Generation = Literal["universe", "auto"]

PACKAGES: dict[Generation, tuple[str, str]] = {
    "universe": ("autoware_control_msgs", "autoware_vehicle_msgs"),
    "auto": ("autoware_auto_control_msgs", "autoware_auto_vehicle_msgs"),
}
"""The control and the vehicle package of each generation."""


def _msg(package: str, name: str) -> str:
    return f"{package}::msg::dds_::{name}_"


@dataclass
class Time(IdlStruct, typename=_msg("builtin_interfaces", "Time")):
    """``builtin_interfaces/Time``."""

    sec: t.int32 = 0
    nanosec: t.uint32 = 0


@dataclass
class Header(IdlStruct, typename=_msg("std_msgs", "Header")):
    """``std_msgs/Header``."""

    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class String(IdlStruct, typename=_msg("std_msgs", "String")):
    """``std_msgs/String``: the gateway's own status and safety reports, as JSON."""

    data: str = ""


@dataclass
class VehicleEmergencyStamped(
    IdlStruct, typename=_msg("tier4_vehicle_msgs", "VehicleEmergencyStamped")
):
    """``tier4_vehicle_msgs/VehicleEmergencyStamped``."""

    stamp: Time = field(default_factory=Time)
    emergency: bool = False


def _universe_control(package: str) -> SimpleNamespace:
    @dataclass
    class Lateral(IdlStruct, typename=_msg(package, "Lateral")):
        stamp: Time = field(default_factory=Time)
        control_time: Time = field(default_factory=Time)
        steering_tire_angle: t.float32 = 0.0
        steering_tire_rotation_rate: t.float32 = 0.0
        is_defined_steering_tire_rotation_rate: bool = False

    @dataclass
    class Longitudinal(IdlStruct, typename=_msg(package, "Longitudinal")):
        stamp: Time = field(default_factory=Time)
        control_time: Time = field(default_factory=Time)
        velocity: t.float32 = 0.0
        acceleration: t.float32 = 0.0
        jerk: t.float32 = 0.0
        is_defined_acceleration: bool = False
        is_defined_jerk: bool = False

    @dataclass
    class Control(IdlStruct, typename=_msg(package, "Control")):
        stamp: Time = field(default_factory=Time)
        control_time: Time = field(default_factory=Time)
        lateral: Lateral = field(default_factory=Lateral)
        longitudinal: Longitudinal = field(default_factory=Longitudinal)

    return SimpleNamespace(Control=Control, Lateral=Lateral, Longitudinal=Longitudinal)


def _auto_control(package: str) -> SimpleNamespace:
    @dataclass
    class AckermannLateralCommand(IdlStruct, typename=_msg(package, "AckermannLateralCommand")):
        stamp: Time = field(default_factory=Time)
        steering_tire_angle: t.float32 = 0.0
        steering_tire_rotation_rate: t.float32 = 0.0

    @dataclass
    class LongitudinalCommand(IdlStruct, typename=_msg(package, "LongitudinalCommand")):
        stamp: Time = field(default_factory=Time)
        speed: t.float32 = 0.0
        acceleration: t.float32 = 0.0
        jerk: t.float32 = 0.0

    @dataclass
    class AckermannControlCommand(IdlStruct, typename=_msg(package, "AckermannControlCommand")):
        stamp: Time = field(default_factory=Time)
        lateral: AckermannLateralCommand = field(default_factory=AckermannLateralCommand)
        longitudinal: LongitudinalCommand = field(default_factory=LongitudinalCommand)

    return SimpleNamespace(
        Control=AckermannControlCommand,
        Lateral=AckermannLateralCommand,
        Longitudinal=LongitudinalCommand,
    )


def _stamped_code(package: str, name: str, code: str) -> type:
    """``builtin_interfaces/Time stamp`` and ``uint8 <code>``, as the DDS type ``name``."""

    def body(ns: dict[str, object]) -> None:
        ns["__annotations__"] = {"stamp": Time, code: t.uint8}
        ns["stamp"] = field(default_factory=Time)
        ns[code] = 0

    made = new_class(name, (IdlStruct,), {"typename": _msg(package, name)}, body)
    return dataclass(made)


def _vehicle(package: str) -> SimpleNamespace:
    def srv(name: str, part: str) -> str:
        return f"{package}::srv::dds_::{name}_{part}_"

    # A stamp and one code: the commands and reports of the gear, the turn indicators, the
    # hazard lights, and the control mode's report.
    coded = {
        f"{thing}{kind}": _stamped_code(package, f"{thing}{kind}", kind.lower())
        for thing in ("Gear", "TurnIndicators", "HazardLights")
        for kind in ("Command", "Report")
    }
    coded["ControlModeReport"] = _stamped_code(package, "ControlModeReport", "mode")

    @dataclass
    class Engage(IdlStruct, typename=_msg(package, "Engage")):
        stamp: Time = field(default_factory=Time)
        engage: bool = False

    @dataclass
    class VelocityReport(IdlStruct, typename=_msg(package, "VelocityReport")):
        header: Header = field(default_factory=Header)
        longitudinal_velocity: t.float32 = 0.0
        lateral_velocity: t.float32 = 0.0
        heading_rate: t.float32 = 0.0

    @dataclass
    class SteeringReport(IdlStruct, typename=_msg(package, "SteeringReport")):
        stamp: Time = field(default_factory=Time)
        steering_tire_angle: t.float32 = 0.0

    @dataclass
    class ControlModeCommandRequest(IdlStruct, typename=srv("ControlModeCommand", "Request")):
        guid: t.uint64 = 0
        seq: t.int64 = 0
        stamp: Time = field(default_factory=Time)
        mode: t.uint8 = 0

    @dataclass
    class ControlModeCommandResponse(IdlStruct, typename=srv("ControlModeCommand", "Response")):
        guid: t.uint64 = 0
        seq: t.int64 = 0
        success: bool = False

    @dataclass
    class VehicleOdometry(IdlStruct, typename=_msg(package, "VehicleOdometry")):
        """Auto generation only."""

        stamp: Time = field(default_factory=Time)
        velocity_mps: t.float32 = 0.0
        front_wheel_angle_rad: t.float32 = 0.0
        rear_wheel_angle_rad: t.float32 = 0.0

    @dataclass
    class VehicleStateReport(IdlStruct, typename=_msg(package, "VehicleStateReport")):
        """Auto generation only."""

        stamp: Time = field(default_factory=Time)
        fuel: t.uint8 = 0
        blinker: t.uint8 = 0
        headlight: t.uint8 = 0
        wiper: t.uint8 = 0
        gear: t.uint8 = 0
        mode: t.uint8 = 0
        hand_brake: bool = False
        horn: bool = False

    made = {k: v for k, v in locals().items() if isinstance(v, type)}
    return SimpleNamespace(**made, **coded)


@dataclass
class Heartbeat(IdlStruct, typename=_msg("tier4_external_api_msgs", "Heartbeat")):
    """``tier4_external_api_msgs/Heartbeat``: the external emergency watcher is alive."""

    stamp: Time = field(default_factory=Time)


@dataclass
class TriggerRequest(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Request_"):
    """``std_srvs/Trigger`` request (empty: ROS gives it one placeholder byte)."""

    guid: t.uint64 = 0
    seq: t.int64 = 0
    structure_needs_at_least_one_member: t.uint8 = 0


@dataclass
class TriggerResponse(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Response_"):
    """``std_srvs/Trigger`` response."""

    guid: t.uint64 = 0
    seq: t.int64 = 0
    success: bool = False
    message: str = ""


@dataclass
class KeyValue(IdlStruct, typename=_msg("diagnostic_msgs", "KeyValue")):
    """``diagnostic_msgs/KeyValue``."""

    key: str = ""
    value: str = ""


@dataclass
class DiagnosticStatus(IdlStruct, typename=_msg("diagnostic_msgs", "DiagnosticStatus")):
    """``diagnostic_msgs/DiagnosticStatus``: OK 0, WARN 1, ERROR 2, STALE 3."""

    level: t.byte = 0
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: t.sequence[KeyValue] = field(default_factory=list)  # type: ignore[type-arg, assignment]


@dataclass
class DiagnosticArray(IdlStruct, typename=_msg("diagnostic_msgs", "DiagnosticArray")):
    """``diagnostic_msgs/DiagnosticArray``."""

    header: Header = field(default_factory=Header)
    status: t.sequence[DiagnosticStatus] = field(default_factory=list)  # type: ignore[type-arg, assignment]


def types_of(generation: Generation) -> SimpleNamespace:
    """The message types of one generation, by their short names.

    ``Control`` is the generation's control command: ``autoware_control_msgs/Control`` or
    ``autoware_auto_control_msgs/AckermannControlCommand``.
    """
    if generation not in _CACHE:
        control, vehicle = PACKAGES[generation]
        made = _universe_control(control) if generation == "universe" else _auto_control(control)
        _CACHE[generation] = SimpleNamespace(
            **vars(made),
            **vars(_vehicle(vehicle)),
            Time=Time,
            Header=Header,
            String=String,
            VehicleEmergencyStamped=VehicleEmergencyStamped,
            Heartbeat=Heartbeat,
            TriggerRequest=TriggerRequest,
            TriggerResponse=TriggerResponse,
            KeyValue=KeyValue,
            DiagnosticStatus=DiagnosticStatus,
            DiagnosticArray=DiagnosticArray,
        )
    return _CACHE[generation]


_CACHE: dict[str, SimpleNamespace] = {}
