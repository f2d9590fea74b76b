"""``--record FILE.mcap``: the drive in one MCAP file, to see why the car did what it did.

On one time base (the wall clock when the recorder takes each item, in ns, never earlier than
the one before), channels of JSON messages with JSON schemas:

- ``can_frames``: every frame on the bus, both directions (the replay's ``can_frames``);
- ``stack/<type>``: each message of the stack as the gateway received it (either link, before
  the intake: refused ones too), in the link's form;
- ``gateway/sent_control``, ``gateway/sent_state``: the commands the TX cycle sent, after the
  safety core and the envelope (the stop's commands during a stop);
- ``gateway/<report>``: what the gateway reports to the stack (``vehicle_odometry``,
  ``vehicle_state_report``, ``platform_report``, ``safety_report``, ``status`` with its phase,
  reason and critical causes, at 1 Hz and at each change of phase).

A write that fails ends the recording with one error line, as the candump recorder does.
Foxglove's ``mcap`` library writes it (chunked, zstd, indexed).
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from typing import TYPE_CHECKING, Any, BinaryIO

import can
import msgspec
import structlog

from vigateway.platforms.interface import FrameSender
from vigateway.replay.mcap_out import RAW_SCHEMA, RAW_TOPIC

if TYPE_CHECKING:
    from vigateway.node.gateway import Gateway


def _loose(title: str) -> bytes:
    return msgspec.json.encode({"type": "object", "title": title})


class McapRecorder(can.Listener):
    """Frames, the stack's messages, the commands sent and the reports, in one MCAP file."""

    def __init__(self, path: str, channel: str) -> None:
        from mcap.writer import CompressionType, Writer  # noqa: PLC0415 (only for MCAP)

        self.path = path
        self.channel = channel
        self.files = [path]
        self.frames = 0
        self.failed: str | None = None
        self._log = structlog.get_logger("vigateway")
        self._encoder = msgspec.json.Encoder()
        self._file: BinaryIO | None = open(path, "wb")  # noqa: SIM115 (closed by stop)
        self._writer: Any = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="vigateway")
        self._channels: dict[str, int] = {}
        self._last_ns = 0
        self._raw = self._channel(RAW_TOPIC, self._encoder.encode(RAW_SCHEMA))

    def _channel(self, topic: str, schema: bytes | None = None) -> int:
        known = self._channels.get(topic)
        if known is None:
            sid = self._writer.register_schema(topic, "jsonschema", schema or _loose(topic))
            known = self._channels[topic] = self._writer.register_channel(topic, "json", sid)
        return known

    def _now(self) -> int:
        self._last_ns = max(self._last_ns, time.time_ns())
        return self._last_ns

    def _add(self, topic: str, body: object, *, raw: bool = False) -> None:
        if self._writer is None:
            return
        try:
            channel = self._raw if raw else self._channel(topic)
            t = self._now()
            self._writer.add_message(channel, t, self._encoder.encode(body), t, 0)
        except OSError as err:
            self._fail(err)

    # --- what is recorded ----------------------------------------------------------------------

    def attach(self, gateway: Gateway) -> None:
        """Record what the gateway receives, sends and reports, beside the frames."""
        gateway.core.tap = self.record
        gateway.reporter.sinks.append(self.publish)

    def sender(self, send: FrameSender) -> FrameSender:
        """Wrap a sender so that what it sends is recorded too."""

        def record_and_send(frame: can.Message) -> None:
            send(frame)
            frame.is_rx = False
            self.on_message_received(frame)

        return record_and_send

    def on_message_received(self, msg: can.Message) -> None:
        """One frame of the bus."""
        body = {
            "id": msg.arbitration_id,
            "extended": msg.is_extended_id,
            "data": bytes(msg.data).hex(),
            "channel": self.channel,
            "direction": "" if msg.is_rx is None else ("rx" if msg.is_rx else "tx"),
            "fd": msg.is_fd,
            "error": msg.is_error_frame,
            "remote": msg.is_remote_frame,
        }
        self._add(RAW_TOPIC, body, raw=True)
        if self._writer is not None:
            self.frames += 1

    def record(self, what: str, message: object) -> None:
        """The node core's tap: ``received`` (a stack message) or ``sent`` (a command)."""
        from vigateway.link.protocol import KINDS, to_wire  # noqa: PLC0415 (a leaf of link)

        if what == "received":
            kind = KINDS.get(type(message), type(message).__name__)
            body = to_wire(message) if type(message) in KINDS else _fields(message)  # type: ignore[arg-type]
            self._add(f"stack/{kind}", body)
        else:
            self._add(f"gateway/{what}", _fields(message))

    def publish(self, obj: dict[str, object]) -> None:
        """A report of the gateway (a sink of its reporter)."""
        self._add(f"gateway/{obj.get('type', 'report')}", obj)

    # --- the end ---------------------------------------------------------------------------------

    def _fail(self, err: OSError) -> None:
        self.failed = f"{self.path}: {err.strerror or err}"
        self._log.error(
            "recording_stopped", file=self.path, error=err.strerror or str(err),
            frames=self.frames, action="the gateway drives on; nothing more is recorded",
        )  # fmt: skip
        self._writer = None
        if self._file is not None:
            with contextlib.suppress(OSError):
                self._file.close()
            self._file = None

    def stop(self) -> None:
        """Write the summary and close."""
        writer, self._writer = self._writer, None
        if writer is None or self._file is None:
            return
        try:
            writer.finish()
            self._file.close()
        except OSError as err:
            self._writer = writer
            self._fail(err)
        self._file = None


def _fields(message: object) -> object:
    if dataclasses.is_dataclass(message) and not isinstance(message, type):
        return {"type": type(message).__name__, **msgspec.to_builtins(message)}
    return {"type": type(message).__name__, "value": repr(message)}
