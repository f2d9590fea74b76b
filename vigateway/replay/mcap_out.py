"""Decoded frames out as one MCAP file: what Foxglove, PlotJuggler and the rosbag2 tools open.

A channel per DBC message (the topic is the message's name), its messages JSON objects of the
signals present in each frame, described by a JSON schema (each signal's type, with its unit
and the DBC's comment as the description); beside them the channel ``can_frames``: every frame
of the log as it was (``id``, ``extended``, ``data`` in hex, ``channel``, ``direction``,
``fd``). The log time and the publish time of each message are the frame's timestamp in
nanoseconds (a candump log's digits exactly). Chunked, zstd-compressed, indexed, written with
Foxglove's ``mcap`` library. A non-finite float is the string "inf", "-inf" or "nan", as in
JSONL. One file, so one process writes it: ``--jobs`` does not split an MCAP decode.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import msgspec
import numpy as np

from vigateway.errors import OutputError
from vigateway.replay.columns import RX, TX, FrameBatch
from vigateway.replay.compiled import Decoded
from vigateway.replay.output import _json_values, _patterns

if TYPE_CHECKING:
    import cantools

RAW_TOPIC = "can_frames"
"""The topic of the frames as they were, beside the decoded messages."""
RAW_SCHEMA = {
    "type": "object",
    "title": "CAN frame",
    "properties": {
        "id": {"type": "integer", "description": "arbitration id"},
        "extended": {"type": "boolean"},
        "data": {"type": "string", "description": "payload, hex"},
        "channel": {"type": "string"},
        "direction": {"type": "string", "enum": ["rx", "tx", ""]},
        "fd": {"type": "boolean"},
        "error": {"type": "boolean"},
        "remote": {"type": "boolean"},
    },
    "required": ["id", "extended", "data", "channel"],
}
_DIRECTIONS = {0: "", RX: "rx", TX: "tx"}


def message_schema(message: cantools.database.can.Message) -> dict[str, Any]:
    """The JSON schema of one DBC message's decoded signals."""
    properties: dict[str, Any] = {}
    for s in message.signals:
        whole = not s.is_float and s.scale == int(s.scale) and s.offset == int(s.offset)
        kind: Any = "integer" if whole else ["number", "string"]
        described = " ".join(p for p in (s.unit or "", s.comment or "") if p)
        prop: dict[str, Any] = {"type": kind}
        if described:
            prop["description"] = described
        properties[s.name] = prop
    return {"type": "object", "title": message.name, "properties": properties}


class McapWriter:
    """One MCAP file of a decode (the writer interface of :mod:`vigateway.replay.output`)."""

    def __init__(self, out: Path, db: cantools.database.can.Database) -> None:
        from mcap.writer import CompressionType, Writer  # noqa: PLC0415 (only for MCAP)

        try:
            self._file: BinaryIO = open(out, "wb")  # noqa: SIM115 (closed by close/abort)
        except OSError as err:
            raise OutputError(f"{out}: cannot write: {err.strerror or err}") from err
        self._path = out
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="vigateway")
        self._messages = {m.name: m for m in db.messages}
        self._channels: dict[str, int] = {}
        self._encoder = msgspec.json.Encoder()
        raw = self._schema(RAW_TOPIC, RAW_SCHEMA)
        self._raw = self._writer.register_channel(RAW_TOPIC, "json", raw)

    def _schema(self, name: str, schema: dict[str, Any]) -> int:
        data = self._encoder.encode(schema)
        return int(self._writer.register_schema(name, "jsonschema", data))

    def _channel(self, name: str, columns: list[str]) -> int:
        channel = self._channels.get(name)
        if channel is None:
            spec = message_schema(self._messages[name])
            for extra in (c for c in columns if c not in spec["properties"]):  # J1939 addresses
                spec["properties"][extra] = {"type": "integer"}
            schema = self._schema(name, spec)
            channel = self._channels[name] = self._writer.register_channel(name, "json", schema)
        return channel

    def write(self, batch: FrameBatch, decoded: list[Decoded]) -> None:
        """The frames of one batch and their decoded messages, in log order."""
        n = len(batch)
        if n == 0:
            return
        times = _nanoseconds(batch)
        out: list[tuple[int, int, bytes]] = []  # (row, channel, data): sorted by row below
        for d in decoded:
            if not len(d.rows):
                continue
            names = list(d.columns)
            channel = self._channel(d.message, names)
            values = [_json_values(d.columns[name]) for name in names]
            rows = d.rows.tolist()
            for picked, shown in _patterns(d, names):
                at = range(len(rows)) if picked is None else picked.tolist()
                keys = [names[k] for k in shown]
                for i in at:
                    body = dict(zip(keys, (values[k][i] for k in shown), strict=True))
                    out.append((rows[i], channel, self._encoder.encode(body)))
        out.sort(key=lambda item: item[0])
        decoded_at = iter(out)
        upcoming = next(decoded_at, None)
        channels = batch.channels
        add = self._writer.add_message
        raw = self._raw
        for row in range(n):
            t = int(times[row])
            add(raw, t, self._frame(batch, row, channels), t, 0)
            while upcoming is not None and upcoming[0] == row:
                add(upcoming[1], t, upcoming[2], t, 0)
                upcoming = next(decoded_at, None)

    def _frame(self, batch: FrameBatch, row: int, channels: list[str]) -> bytes:
        length = int(batch.length[row])
        return self._encoder.encode(
            {
                "id": int(batch.arbitration_id[row]),
                "extended": bool(batch.is_extended[row]),
                "data": bytes(batch.data[row][:length]).hex(),
                "channel": channels[int(batch.channel[row])],
                "direction": _direction(batch, row),
                "fd": bool(batch.is_fd[row]),
                "error": bool(batch.is_error[row]),
                "remote": bool(batch.is_remote[row]),
            }
        )

    def close(self) -> None:
        """Write the summary and close; a failure is an OutputError."""
        try:
            self._writer.finish()  # type: ignore[no-untyped-call]
            self._file.close()
        except OSError as err:
            self.abort()
            raise OutputError(f"{self._path}: cannot write: {err.strerror or err}") from err

    def abort(self) -> None:
        """Give up after an error: close quietly (what was written stays, up to the damage)."""
        with contextlib.suppress(OSError, ValueError):
            self._file.close()


def _direction(batch: FrameBatch, row: int) -> str:
    if len(batch.direction) == 0:
        return ""
    return _DIRECTIONS.get(int(batch.direction[row]), "")


def _nanoseconds(batch: FrameBatch) -> np.ndarray[Any, Any]:
    """Each frame's time in ns: the log's digits where kept, else the nearest of the seconds."""
    if batch.t_ns is not None:
        return batch.t_ns.astype(np.int64, copy=False)
    t = np.nan_to_num(np.asarray(batch.t, dtype=np.float64), nan=0.0)
    return np.clip(np.round(t * 1e9), 0, 2**63 - 1).astype(np.int64)


def is_mcap(out: Path | None) -> bool:
    """Whether ``--out`` asks for MCAP by its suffix."""
    return out is not None and out.suffix.lower() == ".mcap" and not out.is_dir()
