"""``--record``: both directions of the bus as a ``candump -L`` log (python-can's writer).

One clock for both directions: each frame is stamped with the wall clock when the recorder
writes it, never earlier than the frame before (a received frame's bus timestamp is older than
the frames sent while it waited on the loop; mixing the two clocks ran the log backwards).

With ``max_bytes`` or ``max_seconds`` the recording rotates, as python-can's
``SizedRotatingLogger`` does by size: ``drive.log`` becomes ``drive.000.log``, ``drive.001.log``
... (a new file once the current one holds ``max_bytes`` or is ``max_seconds`` old), each a
whole candump log, the set in order by name (``replay decode 'drive.*.log'`` reads it as one
recording). A write that fails (a full disk, a file-size limit) ends the recording with one
error line; the gateway drives on.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import can
import structlog

from vigateway.errors import ConfigError
from vigateway.platforms.interface import FrameSender

if TYPE_CHECKING:
    from vigateway.node.record_mcap import McapRecorder


def recorder_for(
    path: str, channel: str, *, max_bytes: int | None = None, max_seconds: float | None = None
) -> Recorder | McapRecorder:
    """The recorder a path asks for: MCAP for ``.mcap`` (never rotated), else candump -L."""
    if Path(path).suffix.lower() == ".mcap":
        if max_bytes is not None or max_seconds is not None:
            msg = "an MCAP recording does not rotate: record candump -L (.log) to rotate"
            raise ConfigError(msg, path=path)
        from vigateway.node.record_mcap import McapRecorder  # noqa: PLC0415 (only for MCAP)

        return McapRecorder(path, channel)
    return Recorder(path, channel, max_bytes=max_bytes, max_seconds=max_seconds)


def numbered(path: str, index: int) -> str:
    """The ``index``-th file of a rotating recording of ``path`` (``drive.003.log``)."""
    p = Path(path)
    suffixes = "".join(p.suffixes)
    stem = p.name[: len(p.name) - len(suffixes)] if suffixes else p.name
    return str(p.with_name(f"{stem}.{index:03d}{suffixes}"))


class Recorder(can.Listener):
    """Writes received frames, and the frames sent through :meth:`sender`, to a candump log."""

    def __init__(
        self,
        path: str,
        channel: str,
        *,
        max_bytes: int | None = None,
        max_seconds: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = path
        self.channel = channel
        self.max_bytes = max_bytes
        self.max_seconds = max_seconds
        self.rotating = max_bytes is not None or max_seconds is not None
        self.files: list[str] = []
        """The files written, in order."""
        self.frames = 0
        self.failed: str | None = None
        """Why the recording stopped early (None while it records)."""
        self._last = 0.0
        self._clock = clock
        self._log = structlog.get_logger("vigateway")
        self._writer: can.CanutilsLogWriter | None = None
        self._opened = 0.0
        self._open_next()

    def _open_next(self) -> None:
        name = numbered(self.path, len(self.files)) if self.rotating else self.path
        self._writer = can.CanutilsLogWriter(name, channel=self.channel)
        self.files.append(name)
        self._opened = self._clock()

    def attach(self, gateway: object) -> None:
        """A candump log holds the frames only: nothing of the gateway's to take."""
        del gateway

    def sender(self, send: FrameSender) -> FrameSender:
        """Wrap a sender so that what it sends is recorded too."""

        def record_and_send(frame: can.Message) -> None:
            send(frame)
            frame.is_rx = False  # written with the "T" direction flag
            self.on_message_received(frame)

        return record_and_send

    def on_message_received(self, msg: can.Message) -> None:
        """Record one frame, under the recorder's channel name and on its clock."""
        writer = self._writer
        if writer is None:
            return
        self._last = max(self._last, time.time())
        msg.timestamp = self._last
        msg.channel = self.channel
        try:
            writer.on_message_received(msg)
            if self.rotating and self._full(writer):
                writer.stop()
                self._open_next()
        except OSError as err:
            self._fail(err)
            return
        self.frames += 1

    def _full(self, writer: can.CanutilsLogWriter) -> bool:
        if self.max_bytes is not None and writer.file_size() >= self.max_bytes:
            return True
        return self.max_seconds is not None and self._clock() - self._opened >= self.max_seconds

    def _fail(self, err: OSError) -> None:
        """A write failed: the recording ends here, said once; nothing else stops."""
        self.failed = f"{self.files[-1]}: {err.strerror or err}"
        self._log.error(
            "recording_stopped", file=self.files[-1], error=err.strerror or str(err),
            frames=self.frames, action="the gateway drives on; nothing more is recorded",
        )  # fmt: skip
        writer, self._writer = self._writer, None
        if writer is not None:
            with contextlib.suppress(OSError):  # the same failure, on the way out
                writer.stop()

    def stop(self) -> None:
        """Flush and close (a failure here ends the recording as any other would)."""
        writer, self._writer = self._writer, None
        if writer is None:
            return
        try:
            writer.stop()
        except OSError as err:
            self._writer = writer
            self._fail(err)
