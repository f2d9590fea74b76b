"""The deadline timer (Linux's timerfd) and the TX schedule on it, with the real loop."""

from __future__ import annotations

import asyncio
import select
import sys
import time
from collections import Counter

import pytest

from vigateway.node.timerfd import DeadlineTimer, open_timer
from vigateway.node.tx import TxSchedule

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="timerfd is Linux's")
REAL_LOOP = pytest.mark.asyncio  # the system's clock: no looptime


def _readable(timer: DeadlineTimer, wait_s: float = 0.0) -> bool:
    return bool(select.select([timer.fd], [], [], wait_s)[0])


def test_the_timer_fires_at_its_time_once_and_not_before() -> None:
    timer = open_timer()
    assert timer is not None
    try:
        timer.arm(time.monotonic() + 3600)
        assert not _readable(timer)
        timer.arm(time.monotonic() - 1)  # a time already past fires at once
        assert _readable(timer, 5.0)
        timer.clear()
        assert not _readable(timer)  # once: read, it is quiet again
        timer.arm(time.monotonic() + 3600)
        timer.arm(time.monotonic() + 0.01)  # a new time replaces the old one
        assert _readable(timer, 5.0)
        timer.clear()
        # A time whose fraction rounds up to a whole second (the kernel takes no 1e9 ns).
        timer.arm(int(time.monotonic()) + 3600.9999999997)
        assert not _readable(timer)
    finally:
        timer.close()


@REAL_LOOP
async def test_the_schedule_keeps_its_deadlines_on_the_timer() -> None:
    counts: Counter[str] = Counter()
    schedule = TxSchedule(10, 30, counts)
    done = asyncio.Event()
    states: list[bool] = []
    on_timer: list[bool] = []

    def send(*, state: bool) -> None:
        states.append(state)
        on_timer.append(schedule._timer is not None)
        if len(states) == 12:
            done.set()
            schedule.wake()

    await asyncio.wait_for(schedule.run(send, lambda: None, done), 30)
    assert all(on_timer)
    assert states == [True, False, False] * 4  # the state frame every third cycle
    assert len(schedule.lateness_ns) >= 10  # every cycle frame but the first is measured
    assert schedule._timer is None


@REAL_LOOP
async def test_a_prompt_is_sent_before_the_deadline_on_the_timer() -> None:
    counts: Counter[str] = Counter()
    schedule = TxSchedule(1000, None, counts)  # a cycle of a second: a prompt goes first
    done = asyncio.Event()
    sent: list[float] = []
    loop = asyncio.get_running_loop()

    def send(*, state: bool) -> None:
        sent.append(loop.time())
        if len(sent) == 1:
            loop.call_later(0.01, schedule.prompt)
        else:
            done.set()

    await asyncio.wait_for(schedule.run(send, lambda: None, done), 30)
    assert counts["tx_prompt"] == 1
    assert len(sent) == 2
