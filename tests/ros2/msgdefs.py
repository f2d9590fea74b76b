"""Autoware's message definitions as their upstream ``.msg`` files state them (fields only).

From autowarefoundation/autoware_msgs 1.12.0 (the layouts are those of 1.1.0 on),
tier4/autoware_auto_msgs and tier4/tier4_autoware_msgs. The tests build their own types from
these texts (``rosbags`` for the reference CDR, :func:`dds_types` for the stand-in Autoware node)
and never use vigateway's.
"""

from __future__ import annotations

import dataclasses
import types
from typing import Any

from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t

TIME = "int32 sec\nuint32 nanosec"
HEADER = "builtin_interfaces/Time stamp\nstring frame_id"
STAMP = "builtin_interfaces/Time stamp\n"

UNIVERSE_CONTROL = {
    "Lateral": STAMP + "builtin_interfaces/Time control_time\nfloat32 steering_tire_angle\n"
    "float32 steering_tire_rotation_rate\nbool is_defined_steering_tire_rotation_rate",
    "Longitudinal": STAMP + "builtin_interfaces/Time control_time\nfloat32 velocity\n"
    "float32 acceleration\nfloat32 jerk\nbool is_defined_acceleration\nbool is_defined_jerk",
    "Control": STAMP + "builtin_interfaces/Time control_time\nLateral lateral\n"
    "Longitudinal longitudinal",
}
AUTO_CONTROL = {
    "AckermannLateralCommand": STAMP
    + "float32 steering_tire_angle\nfloat32 steering_tire_rotation_rate",
    "LongitudinalCommand": STAMP + "float32 speed\nfloat32 acceleration\nfloat32 jerk",
    "AckermannControlCommand": STAMP
    + "AckermannLateralCommand lateral\nLongitudinalCommand longitudinal",
}
VEHICLE = {
    "GearCommand": STAMP + "uint8 command",
    "GearReport": STAMP + "uint8 report",
    "TurnIndicatorsCommand": STAMP + "uint8 command",
    "TurnIndicatorsReport": STAMP + "uint8 report",
    "HazardLightsCommand": STAMP + "uint8 command",
    "HazardLightsReport": STAMP + "uint8 report",
    "Engage": STAMP + "bool engage",
    "VelocityReport": "std_msgs/Header header\nfloat32 longitudinal_velocity\n"
    "float32 lateral_velocity\nfloat32 heading_rate",
    "SteeringReport": STAMP + "float32 steering_tire_angle",
    "ControlModeReport": STAMP + "uint8 mode",
}
AUTO_ONLY = {
    "VehicleOdometry": STAMP
    + "float32 velocity_mps\nfloat32 front_wheel_angle_rad\nfloat32 rear_wheel_angle_rad",
    "VehicleStateReport": STAMP + "uint8 fuel\nuint8 blinker\nuint8 headlight\nuint8 wiper\n"
    "uint8 gear\nuint8 mode\nbool hand_brake\nbool horn",
}
SERVICE_REQUEST = STAMP + "uint8 mode"
SERVICE_RESPONSE = "bool success"
EMERGENCY = STAMP + "bool emergency"
HEARTBEAT = "builtin_interfaces/Time stamp"
DIAGNOSTICS = {
    "diagnostic_msgs/msg/KeyValue": "string key\nstring value",
    "diagnostic_msgs/msg/DiagnosticStatus": "byte level\nstring name\nstring message\n"
    "string hardware_id\nKeyValue[] values",
    "diagnostic_msgs/msg/DiagnosticArray": "std_msgs/Header header\nDiagnosticStatus[] status",
}
TRIGGER_REQUEST = "uint8 structure_needs_at_least_one_member"
TRIGGER_RESPONSE = "bool success\nstring message"

PACKAGES = {
    "universe": ("autoware_control_msgs", "autoware_vehicle_msgs", UNIVERSE_CONTROL),
    "auto": ("autoware_auto_control_msgs", "autoware_auto_vehicle_msgs", AUTO_CONTROL),
}


def definitions(generation: str) -> dict[str, str]:
    """Every ROS type of a generation (``pkg/msg/Name``) with its ``.msg`` text."""
    control_pkg, vehicle_pkg, control = PACKAGES[generation]
    out = {
        "builtin_interfaces/msg/Time": TIME,
        "std_msgs/msg/Header": HEADER,
        "std_msgs/msg/String": "string data",
        "tier4_vehicle_msgs/msg/VehicleEmergencyStamped": EMERGENCY,
        "tier4_external_api_msgs/msg/Heartbeat": HEARTBEAT,
        **DIAGNOSTICS,
    }
    out |= {f"{control_pkg}/msg/{k}": v for k, v in control.items()}
    vehicle = VEHICLE | (AUTO_ONLY if generation == "auto" else {})
    out |= {f"{vehicle_pkg}/msg/{k}": v for k, v in vehicle.items()}
    return out


_PRIMITIVES: dict[str, Any] = {
    "bool": bool,
    "byte": t.byte,
    "uint8": t.uint8,
    "int32": t.int32,
    "uint32": t.uint32,
    "int64": t.int64,
    "uint64": t.uint64,
    "float32": t.float32,
    "float64": t.float64,
    "string": str,
}


def _dds_name(ros: str, suffix: str = "_") -> str:
    package, kind, name = ros.split("/")
    return f"{package}::{kind}::dds_::{name}{suffix}"


def _fields(text: str, package: str, made: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    out: list[tuple[str, Any, Any]] = []
    for line in text.splitlines():
        kind, name = line.split()
        if kind in _PRIMITIVES:
            py = _PRIMITIVES[kind]
            default = dataclasses.field(default="" if py is str else (False if py is bool else 0))
            out.append((name, py, default))
            continue
        many = kind.endswith("[]")
        kind = kind.removesuffix("[]")
        ref = kind.replace("/", "/msg/") if "/" in kind else f"{package}/msg/{kind}"
        cls = made[ref]
        if many:
            out.append((name, t.sequence[cls], dataclasses.field(default_factory=list)))
        else:
            out.append((name, cls, dataclasses.field(default_factory=cls)))
    return out


def _struct(ros: str, dds: str, fields: list[tuple[str, Any, Any]]) -> type:
    annotations = {name: kind for name, kind, _ in fields}

    def body(ns: dict[str, Any]) -> None:
        ns["__annotations__"] = annotations
        ns.update({name: default for name, _, default in fields})

    cls = types.new_class(ros.rsplit("/", 1)[1], (IdlStruct,), {"typename": dds}, body)
    return dataclasses.dataclass(cls)


def dds_types(generation: str) -> dict[str, Any]:
    """Cyclone DDS types of every definition, by ROS name (``pkg/msg/Name``), plus the service
    request and reply as ``rmw_cyclonedds`` frames them (``.../srv/ControlModeCommand_Request``)."""
    made: dict[str, Any] = {}
    for ros, text in definitions(generation).items():
        made[ros] = _struct(ros, _dds_name(ros), _fields(text, ros.split("/")[0], made))
    vehicle = PACKAGES[generation][1]
    header = "uint64 guid\nint64 seq\n"
    for part, text in (("Request", SERVICE_REQUEST), ("Response", SERVICE_RESPONSE)):
        ros = f"{vehicle}/srv/ControlModeCommand_{part}"
        dds = f"{vehicle}::srv::dds_::ControlModeCommand_{part}_"
        made[ros] = _struct(ros, dds, _fields(header + text, vehicle, made))
    for part, text in (("Request", TRIGGER_REQUEST), ("Response", TRIGGER_RESPONSE)):
        ros = f"std_srvs/srv/Trigger_{part}"
        made[ros] = _struct(
            ros, f"std_srvs::srv::dds_::Trigger_{part}_", _fields(header + text, "std_srvs", made)
        )
    return made
