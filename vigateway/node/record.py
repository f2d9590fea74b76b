"""``--record``: both directions of the bus as a ``candump -L`` log (python-can's writer)."""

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

    def sender(self, send: FrameSender) -> FrameSender:
        """Wrap a sender so that what it sends is recorded too."""

        def record_and_send(frame: can.Message) -> None:
            send(frame)
            frame.timestamp = time.time()
            frame.is_rx = False  # written with the "T" direction flag
            self.on_message_received(frame)

        return record_and_send

    def on_message_received(self, msg: can.Message) -> None:
        """Record one frame, under the recorder's channel name."""
        msg.channel = self.channel
        self.writer.on_message_received(msg)
        self.frames += 1

    def stop(self) -> None:
        """Flush and close."""
        self.writer.stop()
