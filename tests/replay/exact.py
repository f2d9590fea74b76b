"""Our decoder against cantools, frame by frame, value by value (type included)."""

from __future__ import annotations

import math
from typing import Any

import can
import cantools

from vigateway.replay.columns import batch_of
from vigateway.replay.compiled import Decoder


def expected(db: cantools.database.can.Database, frame: can.Message) -> dict[str, Any] | None:
    """cantools' decode of a frame (decode_choices=False), or None where it refuses."""
    try:
        out = db.decode_message(
            frame.arbitration_id,
            bytes(frame.data),
            decode_choices=False,
            force_extended_id=frame.is_extended_id,
        )
    except (cantools.database.DecodeError, KeyError, ValueError):
        return None
    assert isinstance(out, dict)
    return dict(out)


def same(a: object, b: object) -> bool:
    if type(a) is not type(b):
        return False
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b)
    return a == b


def compare(db: cantools.database.can.Database, frames: list[can.Message]) -> int:
    """Assert that every frame decodes as cantools decodes it; return how many decoded."""
    decoder = Decoder(db)
    ours: dict[int, dict[str, Any]] = {}
    for d in decoder.decode(batch_of(frames)):
        for k, row in enumerate(d.rows.tolist()):
            values = {}
            for name, column in d.columns.items():
                mask = d.present.get(name)
                if mask is None or mask[k]:
                    values[name] = column[k].item() if hasattr(column[k], "item") else column[k]
            ours[row] = values
    decoded = 0
    for i, frame in enumerate(frames):
        want = expected(db, frame)
        got = ours.get(i)
        if want is None:
            assert got is None, (frame, "ours", got, "cantools refuses")
            continue
        assert got is not None, (frame, "cantools", want, "ours refuses")
        message = db.get_message_by_frame_id(frame.arbitration_id, frame.is_extended_id)
        if message.protocol == "j1939":  # a J1939 message's addresses: ours, beside its signals
            ident = frame.arbitration_id
            pdu1 = (ident >> 16) & 0xFF < 240
            assert got.pop("source_address") == ident & 0xFF
            assert got.pop("destination_address") == ((ident >> 8) & 0xFF if pdu1 else 0xFF)
        assert got.keys() == want.keys(), (frame, got, want)
        for name in want:
            assert same(got[name], want[name]), (frame, name, got[name], want[name])
        decoded += 1
    return decoded
