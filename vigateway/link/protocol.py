"""The command link's messages: one per datagram, JSON or msgpack, tagged by ``"type"``.

Inbound (stack -> gateway): ``ackermann_control_command``, ``vehicle_control_command``,
``raw_control_command``, ``high_level_control_command``, ``vehicle_state_command``,
``mode_change_request``, ``subscribe``. Outbound (gateway -> stack): ``vehicle_odometry``,
``vehicle_state_report``, ``platform_report``, ``safety_report``, ``status`` and ``error``.
Field names and values are those of :mod:`vigateway.messages`; every field has a default, so
``{"type": "vehicle_state_command", "gear": 3}`` is a whole message. Floats must be finite (and
within +/-1e9); enum fields are ints 0-255 (an unknown value reaches the safety core, which
reports it and sends NO_COMMAND). A datagram that starts with ``{`` is JSON, anything else
msgpack; replies use the sender's encoding.
"""

from __future__ import annotations

import json
from typing import Annotated, Literal

import msgspec

from vigateway import messages as m
from vigateway.errors import RefusalError

Finite = Annotated[float, msgspec.Meta(ge=-1e9, le=1e9)]
Code = Annotated[int, msgspec.Meta(ge=0, le=255)]
Stamp = Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)]
RawUnits = Annotated[int, msgspec.Meta(ge=-(2**31), le=2**31 - 1)]


class _In(msgspec.Struct, tag_field="type", forbid_unknown_fields=True, frozen=True, kw_only=True):
    pass


class Lateral(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``lateral`` of an Ackermann command."""

    stamp_ns: Stamp = 0
    steering_tire_angle: Finite = 0.0
    steering_tire_rotation_rate: Finite = 0.0


class Longitudinal(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``longitudinal`` of an Ackermann command."""

    stamp_ns: Stamp = 0
    speed: Finite = 0.0
    acceleration: Finite = 0.0
    jerk: Finite = 0.0


class AckermannIn(_In, tag="ackermann_control_command", frozen=True):
    """An AckermannControlCommand."""

    stamp_ns: Stamp = 0
    lateral: Lateral = msgspec.field(default_factory=Lateral)
    longitudinal: Longitudinal = msgspec.field(default_factory=Longitudinal)


class BasicIn(_In, tag="vehicle_control_command", frozen=True):
    """A VehicleControlCommand."""

    stamp_ns: Stamp = 0
    long_accel_mps2: Finite = 0.0
    velocity_mps: Finite = 0.0
    front_wheel_angle_rad: Finite = 0.0
    rear_wheel_angle_rad: Finite = 0.0


class RawIn(_In, tag="raw_control_command", frozen=True):
    """A RawControlCommand."""

    stamp_ns: Stamp = 0
    throttle: RawUnits = 0
    brake: RawUnits = 0
    front_steer: RawUnits = 0
    rear_steer: RawUnits = 0


class HighLevelIn(_In, tag="high_level_control_command", frozen=True):
    """A HighLevelControlCommand."""

    stamp_ns: Stamp = 0
    velocity_mps: Finite = 0.0
    curvature: Finite = 0.0


class StateIn(_In, tag="vehicle_state_command", frozen=True):
    """A VehicleStateCommand."""

    stamp_ns: Stamp = 0
    blinker: Code = 0
    headlight: Code = 0
    wiper: Code = 0
    gear: Code = 0
    mode: Code = 0
    hand_brake: bool = False
    horn: bool = False


class ModeChangeIn(_In, tag="mode_change_request", frozen=True, kw_only=True):
    """Engage (mode 1, AUTONOMOUS) or disengage (mode 2, MANUAL)."""

    stamp_ns: Stamp = 0
    mode: Literal[1, 2]


class SubscribeIn(_In, tag="subscribe", frozen=True):
    """Receive reports and status at the sender's address (renewed by any datagram)."""


Inbound = AckermannIn | BasicIn | RawIn | HighLevelIn | StateIn | ModeChangeIn | SubscribeIn

_MSGPACK_MAPS = {bytes([b]) for b in (*range(0x80, 0x90), 0xDE, 0xDF)}
_json_decoder = msgspec.json.Decoder(Inbound)
_msgpack_decoder = msgspec.msgpack.Decoder(Inbound)
_json_encoder = msgspec.json.Encoder()
_msgpack_encoder = msgspec.msgpack.Encoder()


def is_json(data: bytes) -> bool:
    """Whether a datagram is JSON (else msgpack)."""
    return data.lstrip()[:1] == b"{"


def decode(data: bytes) -> Inbound:
    """Decode and validate one inbound datagram."""
    if not is_json(data) and data[:1] not in _MSGPACK_MAPS:
        raise RefusalError("malformed", "neither a JSON object nor a msgpack map")
    try:
        if is_json(data):
            message = _json_decoder.decode(data)
            _no_duplicate_keys(data)
            return message
        return _msgpack_decoder.decode(data)
    except msgspec.ValidationError as err:
        text = str(err)
        code = "unknown_type" if "Invalid value" in text and "`$.type`" in text else "invalid"
        if "missing required field `type`" in text:
            code = "missing_type"
        raise RefusalError(code, text) from err
    except msgspec.DecodeError as err:
        raise RefusalError(
            "malformed", f"not {'JSON' if is_json(data) else 'msgpack'}: {err}"
        ) from err


def _unique_pairs(pairs: list[tuple[str, object]]) -> dict[str, object]:
    keys = [k for k, _ in pairs]
    if len(set(keys)) != len(keys):
        twice = sorted({k for k in keys if keys.count(k) > 1})
        msg = f"a key given twice: {', '.join(twice)}"
        raise RefusalError("malformed", msg)
    return dict(pairs)


def _no_duplicate_keys(data: bytes) -> None:
    """Refuse a JSON object with a key given twice (``"mode":2,"mode":1``).

    Which of the two a reader takes is not defined, so neither is the sender's intent.
    """
    try:
        json.loads(data, object_pairs_hook=_unique_pairs)
    except RecursionError as err:
        raise RefusalError("malformed", "nested too deeply") from err


def to_message(  # noqa: PLR0911 (one return per message type)
    msg: Inbound,
) -> m.ControlCommand | m.VehicleStateCommand | m.ModeChangeRequest | None:
    """The message-model value of an inbound message (None for a subscription)."""
    match msg:
        case AckermannIn():
            lat, lon = msg.lateral, msg.longitudinal
            return m.AckermannControlCommand(
                msg.stamp_ns,
                m.AckermannLateralCommand(
                    lat.stamp_ns, lat.steering_tire_angle, lat.steering_tire_rotation_rate
                ),
                m.LongitudinalCommand(lon.stamp_ns, lon.speed, lon.acceleration, lon.jerk),
            )
        case BasicIn():
            return m.VehicleControlCommand(
                msg.stamp_ns,
                msg.long_accel_mps2,
                msg.velocity_mps,
                msg.front_wheel_angle_rad,
                msg.rear_wheel_angle_rad,
            )
        case RawIn():
            return m.RawControlCommand(
                msg.stamp_ns, msg.throttle, msg.brake, msg.front_steer, msg.rear_steer
            )
        case HighLevelIn():
            return m.HighLevelControlCommand(msg.stamp_ns, msg.velocity_mps, msg.curvature)
        case StateIn():
            return m.VehicleStateCommand(
                msg.stamp_ns,
                msg.blinker,
                msg.headlight,
                msg.wiper,
                msg.gear,
                msg.mode,
                msg.hand_brake,
                msg.horn,
            )
        case ModeChangeIn():
            return m.ModeChangeRequest(m.Mode(msg.mode))
        case _:
            return None


def encode(obj: dict[str, object], *, json: bool = True) -> bytes:
    """Encode one outbound message (a dict with its ``type``)."""
    return _json_encoder.encode(obj) if json else _msgpack_encoder.encode(obj)


def encode_command(message: object, *, json: bool = True) -> bytes:
    """Encode a message-model command (or a mode change) for the link, with its ``type``."""
    kinds = {
        m.AckermannControlCommand: "ackermann_control_command",
        m.VehicleControlCommand: "vehicle_control_command",
        m.RawControlCommand: "raw_control_command",
        m.HighLevelControlCommand: "high_level_control_command",
        m.VehicleStateCommand: "vehicle_state_command",
    }
    kind = kinds[type(message)]
    body = msgspec.to_builtins(message)
    assert isinstance(body, dict)  # noqa: S101 (a dataclass encodes to a dict)
    return encode({"type": kind, **body}, json=json)


def decode_outbound(data: bytes) -> dict[str, object]:
    """Decode a gateway reply or report (for clients)."""
    try:
        obj = msgspec.json.decode(data) if is_json(data) else msgspec.msgpack.decode(data)
    except msgspec.DecodeError as err:
        raise RefusalError("malformed", str(err)) from err
    if not isinstance(obj, dict) or "type" not in obj:
        raise RefusalError("missing_type", "a report is an object with a type")
    return obj
