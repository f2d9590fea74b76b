"""The command link's messages: one per datagram, JSON or msgpack, tagged by ``"type"``.

Inbound (stack -> gateway): ``ackermann_control_command``, ``vehicle_control_command``,
``raw_control_command``, ``high_level_control_command``, ``vehicle_state_command``,
``mode_change_request``, ``emergency_request``, ``emergency_clear``, ``emergency_heartbeat``,
``subscribe``. Outbound (gateway -> stack): ``vehicle_odometry``,
``vehicle_state_report``, ``platform_report``, ``safety_report``, ``status`` and ``error``.
Field names and values are those of :mod:`vigateway.messages`; every field has a default, so
``{"type": "vehicle_state_command", "gear": 3}`` is a whole message. Floats must be finite (and
within +/-1e9); enum fields are ints 0-255 (an unknown value reaches the safety core, which
reports it and sends NO_COMMAND). A datagram that starts with ``{`` is JSON, anything else
msgpack; replies use the sender's encoding.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import msgspec

from vigateway import messages as m
from vigateway.errors import RefusalError

Finite = Annotated[float, msgspec.Meta(ge=-1e9, le=1e9)]
Code = Annotated[int, msgspec.Meta(ge=0, le=255)]
Stamp = Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)]
RawUnits = Annotated[int, msgspec.Meta(ge=-(2**31), le=2**31 - 1)]


@dataclass(frozen=True, slots=True)
class Subscribe:
    """Receive reports and status at the sender's address (renewed by any datagram)."""


Inbound = m.ControlCommand | m.VehicleStateCommand | m.ModeChangeRequest | m.Emergency | Subscribe
"""What the link decodes a datagram into: the message model's values, or a subscription."""

KINDS: dict[type, str] = {
    m.AckermannControlCommand: "ackermann_control_command",
    m.VehicleControlCommand: "vehicle_control_command",
    m.RawControlCommand: "raw_control_command",
    m.HighLevelControlCommand: "high_level_control_command",
    m.VehicleStateCommand: "vehicle_state_command",
    m.ModeChangeRequest: "mode_change_request",
    m.EmergencyRequest: "emergency_request",
    m.EmergencyClear: "emergency_clear",
    m.EmergencyHeartbeat: "emergency_heartbeat",
    Subscribe: "subscribe",
}
"""Each message's ``type`` on the link."""


class _In(msgspec.Struct, tag_field="type", forbid_unknown_fields=True, frozen=True, kw_only=True):
    pass


class _ModeChangeIn(_In, tag="mode_change_request", frozen=True, kw_only=True):
    """The one message whose wire form is not the model's.

    It has a stamp the model does not keep, and only the modes a stack may ask for (1,
    AUTONOMOUS; 2, MANUAL).
    """

    stamp_ns: Stamp = 0
    mode: Literal[1, 2]


def _wire_field(model: type, name: str, kind: object) -> tuple[object, object]:
    """The wire type of one field of the model, and its default (a nested message: its own)."""
    if isinstance(kind, type) and dataclasses.is_dataclass(kind):
        nested = _wire(kind, tag=None)
        return nested, msgspec.field(default_factory=nested)
    default = next(f.default for f in dataclasses.fields(model) if f.name == name)
    if name == "stamp_ns":
        return Stamp, default
    if kind is float:
        return Finite, default
    if kind is bool:
        return bool, default
    return (RawUnits if model is m.RawControlCommand else Code), int(default)  # type: ignore[arg-type]


def _wire(model: type, tag: str | None) -> type[msgspec.Struct]:
    """The link's struct of a message-model dataclass: its fields by name, checked on decode.

    Floats finite and within +/-1e9, stamps 0 to 2^63 - 1, enum codes 0-255, raw units int32;
    no field unknown to the model.
    """
    hints = typing.get_type_hints(model)
    fields = [
        (f.name, *_wire_field(model, f.name, hints[f.name])) for f in dataclasses.fields(model)
    ]
    options: dict[str, Any] = {"forbid_unknown_fields": True, "frozen": True, "kw_only": True}
    if tag is None:
        return msgspec.defstruct(model.__name__, fields, **options)
    return msgspec.defstruct(f"{model.__name__}In", fields, bases=(_In,), tag=tag, **options)


_SUBSCRIBE_IN = msgspec.defstruct("SubscribeIn", [], bases=(_In,), tag="subscribe", frozen=True)
_WIRE: dict[type, type] = {
    **{
        _wire(model, kind): model
        for model, kind in KINDS.items()
        if model not in (m.ModeChangeRequest, Subscribe)
    },
    _ModeChangeIn: m.ModeChangeRequest,
    _SUBSCRIBE_IN: Subscribe,
}
"""Each wire struct and the message-model type it decodes into."""
_WireUnion = typing.Union[tuple(_WIRE)]  # type: ignore[valid-type]  # noqa: UP007 (built at run time)

_MSGPACK_MAPS = {bytes([b]) for b in (*range(0x80, 0x90), 0xDE, 0xDF)}
_json_decoder = msgspec.json.Decoder(_WireUnion)
_msgpack_decoder = msgspec.msgpack.Decoder(_WireUnion)
_json_encoder = msgspec.json.Encoder()
_msgpack_encoder = msgspec.msgpack.Encoder()


def is_json(data: bytes) -> bool:
    """Whether a datagram is JSON (else msgpack)."""
    return data.lstrip()[:1] == b"{"


def decode(data: bytes) -> Inbound:
    """Decode and validate one inbound datagram into the message model."""
    if not is_json(data) and data[:1] not in _MSGPACK_MAPS:
        raise RefusalError("malformed", "neither a JSON object nor a msgpack map")
    try:
        if is_json(data):
            wire = _json_decoder.decode(data)
            _no_duplicate_keys(data)
        else:
            wire = _msgpack_decoder.decode(data)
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
    model: Inbound = msgspec.convert(wire, _WIRE[type(wire)], from_attributes=True)
    return model


def _unique_pairs(pairs: list[tuple[str, object]]) -> dict[str, object]:
    out = dict(pairs)
    if len(out) != len(pairs):
        keys = [k for k, _ in pairs]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        msg = f"a key given twice: {', '.join(twice)}"
        raise RefusalError("malformed", msg)
    return out


_pairs_decoder = json.JSONDecoder(object_pairs_hook=_unique_pairs)


def _no_duplicate_keys(data: bytes) -> None:
    """Refuse a JSON object with a key given twice (``"mode":2,"mode":1``).

    Which of the two a reader takes is not defined, so neither is the sender's intent.
    """
    try:
        _pairs_decoder.decode(data.decode())  # msgspec read it: it is UTF-8
    except RecursionError as err:
        raise RefusalError("malformed", "nested too deeply") from err


def encode(obj: dict[str, object], *, json: bool = True) -> bytes:
    """Encode one outbound message (a dict with its ``type``)."""
    return _json_encoder.encode(obj) if json else _msgpack_encoder.encode(obj)


def encode_command(message: Inbound, *, json: bool = True) -> bytes:
    """Encode a message-model command, mode change or subscription for the link."""
    return encode(to_wire(message), json=json)


def to_wire(message: Inbound) -> dict[str, object]:
    """A message as the link carries it: its ``type`` and its fields by name."""
    body = msgspec.to_builtins(message)
    assert isinstance(body, dict)  # noqa: S101 (a dataclass encodes to a dict)
    return {"type": KINDS[type(message)], **body}


def decode_outbound(data: bytes) -> dict[str, object]:
    """Decode a gateway reply or report (for clients)."""
    try:
        obj = msgspec.json.decode(data) if is_json(data) else msgspec.msgpack.decode(data)
    except msgspec.DecodeError as err:
        raise RefusalError("malformed", str(err)) from err
    if not isinstance(obj, dict) or "type" not in obj:
        raise RefusalError("missing_type", "a report is an object with a type")
    return obj
