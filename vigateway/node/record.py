"""``--record``: both directions of the bus as a ``candump -L`` log (python-can's writer).

One clock for both directions: each frame is stamped with the wall clock when the recorder
writes it, never earlier than the frame before (a received frame's bus timestamp is older than
the frames sent while it waited on the loop; mixing the two clocks ran the log backwards).
"""

from __future__ import annotations

import time

import can

from vigateway.platforms.interface import FrameSender


class Recorder(can.Listener):
    """Writes received frames, and the frames sent through :meth:`sender`, to a candump log."""

    def __init__(self, path: str, channel: str) -> None:
        self.writer = can.CanutilsLogWriter(path, channel=channel)
        self.channel = channel
        self.frames = 0
        self._last = 0.0

    def sender(self, send: FrameSender) -> FrameSender:
        """Wrap a sender so that what it sends is recorded too."""

        def record_and_send(frame: can.Message) -> None:
            send(frame)
            frame.is_rx = False  # written with the "T" direction flag
            self.on_message_received(frame)

        return record_and_send

    def on_message_received(self, msg: can.Message) -> None:
        """Record one frame, under the recorder's channel name and on its clock."""
        self._last = max(self._last, time.time())
        msg.timestamp = self._last
        msg.channel = self.channel
        self.writer.on_message_received(msg)
        self.frames += 1

    def stop(self) -> None:
        """Flush and close."""
        self.writer.stop()
