"""Playing frames onto a bus at their recorded timing, on absolute deadlines (as canplayer)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterator

import can

from vigateway.errors import ConfigError
from vigateway.replay.columns import FrameBatch

_FINE_S = 0.002  # the last bit before a deadline is spun, not slept (sleep wakes late)


@dataclasses.dataclass
class PlayStats:
    """How a playback went: frames sent, and how late each was against its recorded time."""

    sent: int = 0
    skipped: int = 0
    lateness_s: list[float] = dataclasses.field(default_factory=list)

    def line(self) -> str:
        """A summary."""
        late = sorted(self.lateness_s)
        if not late:
            return f"{self.sent} frames sent"
        p50 = late[len(late) // 2] * 1e3
        p99 = late[min(len(late) - 1, int(len(late) * 0.99))] * 1e3
        return (
            f"{self.sent} frames sent, {self.skipped} skipped (error frames, out of range);"
            f" lateness p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {late[-1] * 1e3:.3f} ms"
        )


def frames_of(batches: Iterator[FrameBatch]) -> Iterator[tuple[float, can.Message | None]]:
    """Each frame of the batches as (log time, python-can message; None for an error frame)."""
    for b in batches:
        t = b.t.tolist()
        ids = b.arbitration_id.tolist()
        ext = b.is_extended.tolist()
        remote = b.is_remote.tolist()
        error = b.is_error.tolist()
        fd = b.is_fd.tolist()
        length = b.length.tolist()
        for i in range(len(b)):
            if error[i]:
                yield t[i], None
                continue
            yield (
                t[i],
                can.Message(
                    timestamp=t[i],
                    arbitration_id=ids[i],
                    is_extended_id=ext[i],
                    is_remote_frame=remote[i],
                    is_fd=fd[i],
                    dlc=length[i] if remote[i] else None,
                    data=b.data[i, : length[i]].tobytes() if not remote[i] else None,
                ),
            )


def play(  # noqa: PLR0913 (the playback's options, by keyword)
    frames: Callable[[], Iterator[tuple[float, can.Message | None]]],
    send: Callable[[can.Message], None],
    *,
    speed: float = 1.0,
    loops: int = 1,
    skip_s: float = 0.0,
    max_gap_s: float | None = None,
    start: float | None = None,
    stop: float | None = None,
    clock: Callable[[], float] = time.monotonic,
    wait_until: Callable[[float], None] | None = None,
) -> PlayStats:
    """Send the frames at their recorded times (scaled by ``speed``), on absolute deadlines.

    Each frame's deadline is the playback's start plus its offset in the log, so a late frame
    does not delay the next (no drift, unlike a sleep per frame). ``skip_s``: from that long
    after the log's first frame; ``max_gap_s``: a gap between two frames longer than this (in
    the log's time) is cut to it, as ``can.player --skip`` does.
    """
    if not speed > 0:
        raise ConfigError(f"--speed must be > 0, got {speed}")
    stats = PlayStats()
    begin: float | None = None
    loop = 0
    offset = 0.0
    while loops == 0 or loop < loops:
        first: float | None = None
        last = 0.0
        previous: float | None = None
        cut = 0.0  # log time taken out of gaps longer than max_gap_s
        for t, message in frames():
            if first is None:
                first = t
            rel = t - first
            if rel < skip_s or (start is not None and t < start) or (stop is not None and t > stop):
                stats.skipped += 1
                continue
            if message is None:
                stats.skipped += 1
                continue
            if max_gap_s is not None and previous is not None and rel - previous > max_gap_s:
                cut += rel - previous - max_gap_s
            previous = rel
            if begin is None:
                begin = clock()  # from the first frame in hand: reading it is not lateness
            deadline = begin + offset + (rel - skip_s - cut) / speed
            (wait_until or _sleep_until)(deadline)
            send(message)
            stats.sent += 1
            stats.lateness_s.append(clock() - deadline)
            last = rel - cut
        if first is None:
            break
        offset += (last - skip_s) / speed
        loop += 1
    return stats


def _sleep_until(deadline: float) -> None:
    """Sleep to just before ``deadline``, then spin (a sleep alone wakes up to a tick late)."""
    left = deadline - time.monotonic()
    if left > _FINE_S:
        time.sleep(left - _FINE_S)
    while time.monotonic() < deadline:
        pass
