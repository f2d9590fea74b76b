"""Frames in columns: a chunk of a log as numpy arrays, the unit every replay stage works on."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    import can

Array = npt.NDArray[Any]
RX, TX = 1, 2
"""Direction codes (0: not in the log)."""
MAX_NS_SECONDS = 9_223_372_035
"""The last whole second whose nanoseconds fit an int64 (April 2262; back to 1677): Parquet's
TIMESTAMP."""


@dataclass
class FrameBatch:
    """``n`` frames of a log, in log order.

    ``data`` is ``n x width`` bytes (width 8, or 64 when the chunk holds CAN FD frames), zero
    past each frame's ``length``. ``line`` is the frame's line (or record) number in the log,
    from 1. ``channel`` indexes ``channels``.
    """

    t: Array
    channel: Array
    channels: list[str]
    arbitration_id: Array
    is_extended: Array
    is_remote: Array
    is_error: Array
    is_fd: Array
    length: Array
    data: Array
    line: Array
    direction: Array = field(default_factory=lambda: np.zeros(0, np.int8))
    log: str = ""
    """The log the frames came from (as the user named it)."""
    t_ns: Array | None = None
    """The timestamps in integer nanoseconds, exactly as the log wrote them (candump logs);
    None where the reader gives seconds only (python-can's formats)."""

    def __len__(self) -> int:
        return len(self.t)


def empty_batch() -> FrameBatch:
    """A batch of no frames."""
    return FrameBatch(
        t=np.zeros(0, np.float64),
        channel=np.zeros(0, np.int32),
        channels=[],
        arbitration_id=np.zeros(0, np.uint32),
        is_extended=np.zeros(0, np.bool_),
        is_remote=np.zeros(0, np.bool_),
        is_error=np.zeros(0, np.bool_),
        is_fd=np.zeros(0, np.bool_),
        length=np.zeros(0, np.int16),
        data=np.zeros((0, 8), np.uint8),
        line=np.zeros(0, np.int64),
        direction=np.zeros(0, np.int8),
        t_ns=np.zeros(0, np.int64),
    )


@dataclass
class BadLine:
    """A line that is not a frame: where, what, and why."""

    line: int
    text: str
    reason: str


def batch_of(messages: Iterable[can.Message], first_line: int = 1) -> FrameBatch:
    """python-can messages as a batch (numbered from ``first_line``, one per message)."""
    msgs = list(messages)
    n = len(msgs)
    width = max([8, *(len(m.data) for m in msgs)])
    data = np.zeros((n, width), np.uint8)
    names: list[str] = []
    channel = np.zeros(n, np.int32)
    for i, m in enumerate(msgs):
        data[i, : len(m.data)] = np.frombuffer(bytes(m.data), np.uint8)
        name = str(m.channel) if m.channel is not None else ""
        if name not in names:
            names.append(name)
        channel[i] = names.index(name)
    return FrameBatch(
        t=np.array([m.timestamp for m in msgs], np.float64),
        channel=channel,
        channels=names,
        arbitration_id=np.array([m.arbitration_id for m in msgs], np.uint32),
        is_extended=np.array([m.is_extended_id for m in msgs], np.bool_),
        is_remote=np.array([m.is_remote_frame for m in msgs], np.bool_),
        is_error=np.array([m.is_error_frame for m in msgs], np.bool_),
        is_fd=np.array([m.is_fd for m in msgs], np.bool_),
        length=np.array([len(m.data) for m in msgs], np.int16),
        data=data,
        line=np.arange(first_line, first_line + n, dtype=np.int64),
        direction=np.array(
            [0 if m.is_rx is None else (RX if m.is_rx else TX) for m in msgs], np.int8
        ),
    )
