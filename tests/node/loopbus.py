"""A CAN bus that delivers on the event loop: python-can's virtual bus, without its thread.

Every bus opened on a channel hears every frame the others send (not its own), as python-can's
virtual bus does. A send puts a copy of the frame in each peer's inbox and makes the peer's
socket readable (a socketpair), so the gateway reads it with ``loop.add_reader`` as it reads
SocketCAN: delivery happens on the loop, in the order of the sends, and costs no loop time.
With the loop's time under the test's control (``looptime``), a loaded CPU changes nothing but
the wall time.
"""

from __future__ import annotations

import contextlib
import select
import socket
import threading
import time
from collections import deque

import can

_CHANNELS: dict[str, list[LoopBus]] = {}
_REGISTRY_LOCK = threading.Lock()


class LoopBus(can.BusABC):
    """One node on an in-process channel."""

    def __init__(self, channel: str, **kwargs: object) -> None:
        self._channel = channel
        self.channel_info = f"loop {channel}"
        self._inbox: deque[can.Message] = deque()
        self._read, self._wake = socket.socketpair()
        self._read.setblocking(False)
        self._wake.setblocking(False)
        self._open = True
        self._lock = threading.Lock()
        with _REGISTRY_LOCK:
            _CHANNELS.setdefault(channel, []).append(self)
        super().__init__(channel=channel, **kwargs)  # type: ignore[arg-type]

    def fileno(self) -> int:
        return self._read.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        del timeout
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        with _REGISTRY_LOCK:
            peers = list(_CHANNELS.get(self._channel, ()))
        for peer in peers:
            if peer is not self:
                peer._deliver(msg)

    def _deliver(self, msg: can.Message) -> None:
        copy = can.Message(
            timestamp=time.time(),
            arbitration_id=msg.arbitration_id,
            is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame,
            is_error_frame=msg.is_error_frame,
            is_fd=msg.is_fd,
            bitrate_switch=msg.bitrate_switch,
            dlc=msg.dlc,
            data=bytes(msg.data),
            channel=self._channel,
            check=False,
        )
        with self._lock:  # a sender may be another thread (the soak's traffic)
            was_empty = not self._inbox
            self._inbox.append(copy)
            if was_empty:
                with contextlib.suppress(BlockingIOError, OSError):
                    self._wake.send(b"\0")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        if not self._inbox and timeout != 0:
            select.select([self._read], [], [], timeout)
        with self._lock:
            if not self._inbox:
                return None, False
            msg = self._inbox.popleft()
            if not self._inbox:
                with contextlib.suppress(BlockingIOError):
                    while self._read.recv(4096):
                        pass
        return msg, False

    def shutdown(self) -> None:
        if self._open:
            self._open = False
            with _REGISTRY_LOCK:
                peers = _CHANNELS.get(self._channel, [])
                if self in peers:
                    peers.remove(self)
                if not peers:
                    _CHANNELS.pop(self._channel, None)
            self._read.close()
            self._wake.close()
        super().shutdown()
