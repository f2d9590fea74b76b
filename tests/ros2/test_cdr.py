"""The bytes vigateway puts on DDS are ROS 2's: every message type against ``rosbags``.

``rosbags`` serializes from the upstream ``.msg`` texts (:mod:`tests.ros2.msgdefs`) exactly as
ROS 2 does (CDR, little-endian); vigateway's types must write the same bytes for the same values
and read ``rosbags``' bytes back to the same values.
"""

from __future__ import annotations

import struct
import typing
from typing import Any

import pytest

pytest.importorskip("cyclonedds", reason="the ros2 extra is not installed")
rosbags_typesys = pytest.importorskip("rosbags.typesys", reason="rosbags is not installed")

from vigateway.ros2.msgs import types_of  # noqa: E402

from .msgdefs import (  # noqa: E402
    SERVICE_REQUEST,
    SERVICE_RESPONSE,
    TRIGGER_REQUEST,
    TRIGGER_RESPONSE,
    definitions,
)

GENERATIONS = ("universe", "auto")
# Values that reach every corner of each primitive: zero, the extremes, and a mixed set.
VALUES: dict[str, tuple[Any, Any, Any]] = {
    "bool": (False, True, True),
    "byte": (0, 127, 3),  # rosbags takes it signed; the levels are 0-3
    "uint8": (0, 255, 22),
    "int32": (0, 2**31 - 1, -(2**31)),
    "uint32": (0, 2**32 - 1, 999_999_999),
    "int64": (0, 2**63 - 1, -(2**63)),
    "uint64": (0, 2**64 - 1, 12345),
    "float32": (0.0, 3.4028234663852886e38, -1.5),
    "string": ("", "base_link", "ü" * 40),
}


def typestore(generation: str) -> Any:
    store = rosbags_typesys.get_typestore(rosbags_typesys.Stores.EMPTY)
    for name, text in definitions(generation).items():
        store.register(rosbags_typesys.get_types_from_msg(text, name))
    return store


def _values(store: Any, name: str, which: int, ours: Any) -> tuple[Any, Any]:
    """The same values as a rosbags message and as one of vigateway's types."""
    theirs, mine = {}, {}
    for field in store.fielddefs[name][1]:
        fname, (kind, detail) = field[0], field[1]
        if kind.name == "BASE":
            value = VALUES[detail[0]][which]
            theirs[fname], mine[fname] = value, value
        elif kind.name == "SEQUENCE":  # none, one, two of the element, each of its own values
            ref = detail[0][1]
            sub_cls = typing.get_type_hints(ours, include_extras=True)[fname].__metadata__[0]
            pairs = [_values(store, ref, k, sub_cls.subtype) for k in range(which)]
            theirs[fname], mine[fname] = [a for a, _ in pairs], [b for _, b in pairs]
        else:
            ref = detail
            sub_cls = ours.__dataclass_fields__[fname].default_factory
            theirs[fname], mine[fname] = _values(store, ref, which, sub_cls)
    return store.types[name](**theirs), ours(**mine)


def _our_type(generation: str, ros: str) -> Any:
    ty = types_of(generation)
    short = ros.rsplit("/", 1)[1]
    control = {"Control", "AckermannControlCommand"}
    lateral = {"Lateral", "AckermannLateralCommand"}
    longitudinal = {"Longitudinal", "LongitudinalCommand"}
    for key, names in (("Control", control), ("Lateral", lateral), ("Longitudinal", longitudinal)):
        if short in names:
            return getattr(ty, key)
    return getattr(ty, short)


CASES = [(g, name) for g in GENERATIONS for name in definitions(g)]


@pytest.mark.parametrize(("generation", "name"), CASES)
@pytest.mark.parametrize("which", [0, 1, 2])
def test_our_bytes_are_ros2s(generation: str, name: str, which: int) -> None:
    store, ours = typestore(generation), _our_type(generation, name)
    assert ours.__idl_typename__ == name.replace("/msg/", "::msg::dds_::") + "_"
    theirs, mine = _values(store, name, which, ours)
    reference = bytes(store.serialize_cdr(theirs, name))
    assert mine.serialize() == reference
    assert ours.deserialize(reference) == mine


@pytest.mark.parametrize("generation", GENERATIONS)
@pytest.mark.parametrize(
    ("part", "text", "fields"),
    [
        ("Request", SERVICE_REQUEST, {"mode": 4}),
        ("Response", SERVICE_RESPONSE, {"success": True}),
    ],
)
def test_the_service_frames_are_rmw_cyclonedds(
    generation: str, part: str, text: str, fields: dict[str, Any]
) -> None:
    """Request and reply: rmw_cyclonedds' header (writer handle, sequence), then the message."""
    package = "autoware_vehicle_msgs" if generation == "universe" else "autoware_auto_vehicle_msgs"
    name = f"{package}/msg/ControlModeCommand_{part}"  # rosbags registers it as a message
    store = typestore(generation)
    store.register(rosbags_typesys.get_types_from_msg(text, name))
    time = store.types["builtin_interfaces/msg/Time"]
    stamp = {"stamp": time(sec=7, nanosec=8)} if part == "Request" else {}
    body = bytes(store.serialize_cdr(store.types[name](**stamp, **fields), name))
    ty = types_of(generation)
    cls = ty.ControlModeCommandRequest if part == "Request" else ty.ControlModeCommandResponse
    assert cls.__idl_typename__ == f"{package}::srv::dds_::ControlModeCommand_{part}_"
    ours = cls(guid=2**64 - 2, seq=41, **({"stamp": ty.Time(7, 8)} if stamp else {}), **fields)
    expected = body[:4] + struct.pack("<Qq", 2**64 - 2, 41) + body[4:]
    assert ours.serialize() == expected
    assert cls.deserialize(expected) == ours


@pytest.mark.parametrize(
    ("part", "text", "fields"),
    [
        ("Request", TRIGGER_REQUEST, {"structure_needs_at_least_one_member": 0}),
        ("Response", TRIGGER_RESPONSE, {"success": False, "message": "still stands"}),
    ],
)
def test_the_clear_service_is_std_srvs_trigger(
    part: str, text: str, fields: dict[str, Any]
) -> None:
    name = f"std_srvs/msg/Trigger_{part}"  # rosbags registers it as a message
    store = typestore("universe")
    store.register(rosbags_typesys.get_types_from_msg(text, name))
    body = bytes(store.serialize_cdr(store.types[name](**fields), name))
    ty = types_of("universe")
    cls = ty.TriggerRequest if part == "Request" else ty.TriggerResponse
    assert cls.__idl_typename__ == f"std_srvs::srv::dds_::Trigger_{part}_"
    ours = cls(guid=7, seq=2**62, **fields)
    expected = body[:4] + struct.pack("<Qq", 7, 2**62) + body[4:]
    assert ours.serialize() == expected
    assert cls.deserialize(expected) == ours
