"""When frames go out: every cycle on absolute monotonic deadlines, and a fresh command at once.

The cycle sends the latest safe command (zero-order hold). With ``node.tx_on_command`` a fresh
command goes out when it arrives (after a cycle frame, or half a cycle after another fresh one:
at most about twice the cycle rate), and the next cycle frame is held a quarter cycle longer,
so that a stack at the cycle rate is sent on its own commands. State commands go out every
``state_cycle_ms`` (the platform's, else every cycle).

The deadline is kept with a timerfd where there is one (``vigateway/node/timerfd.py``): the loop
wakes once, at the deadline. Elsewhere, and on a loop with a clock of its own (a virtual one in
tests), the loop's timer wakes it a millisecond early and the rest is slept precisely.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import Counter, deque
from collections.abc import Callable

from vigateway.node.timerfd import DeadlineTimer, open_timer

_FINE_S = 0.001  # epoll wakes in whole milliseconds
_DUE_S = 1e-6
"""A time this close is reached: a timer wakes at its time, give or take the clock's resolution
(a loop whose clock has coarser steps than a float, a virtual one, would otherwise wait again
for the same instant forever)."""
FIGURES = 20_000
"""Figures kept (the latest only: memory stays flat however long the gateway runs)."""


class TxSchedule:
    """The TX cycle's timing; what is sent is the caller's (``send(state=...)``)."""

    def __init__(self, cycle_ms: float, state_cycle_ms: float | None, counts: Counter[str]) -> None:
        self.period_s = cycle_ms / 1000
        self.state_every = max(1, round((state_cycle_ms or cycle_ms) / cycle_ms))
        self.counts = counts
        self.lateness_ns: deque[int] = deque(maxlen=FIGURES)
        """How late each cycle frame went out against its deadline."""
        self._prompt = False
        self._waiter: asyncio.Future[None] | None = None
        self._timer: DeadlineTimer | None = None

    def prompt(self) -> None:
        """Something should go out now (a fresh command, the first stop frame)."""
        self._prompt = True
        self.wake()

    def sent(self) -> None:
        """A frame went out: whatever was fresh went with it."""
        self._prompt = False

    def wake(self) -> None:
        """Wake a waiting cycle (to send, or to see that the gateway is ending)."""
        if self._waiter is not None:
            _resolve(self._waiter)

    async def run(
        self, send: Callable[..., None], after: Callable[[], None], done: asyncio.Event
    ) -> None:
        """Call ``send(state=...)`` every cycle, and ``after()`` past each, until ``done``."""
        loop = asyncio.get_running_loop()
        if abs(loop.time() - time.monotonic()) < _FINE_S:  # the system's clock, not a virtual one
            self._timer = open_timer()
        if self._timer is None:
            await self._cycles(send, after, done)
            return
        timer = self._timer
        loop.add_reader(timer.fd, self._fired)
        try:
            await self._cycles(send, after, done)
        finally:
            loop.remove_reader(timer.fd)
            timer.close()
            self._timer = None

    def _fired(self) -> None:
        assert self._timer is not None  # noqa: S101 (read only while the timer is open)
        self._timer.clear()
        self.wake()

    async def _cycles(
        self, send: Callable[..., None], after: Callable[[], None], done: asyncio.Event
    ) -> None:
        loop = asyncio.get_running_loop()
        period_s = self.period_s
        deadline = loop.time()
        cycle = 0
        prompted = False
        while not done.is_set():
            sent_at = loop.time()
            send(state=cycle % self.state_every == 0)
            after()
            cycle += 1
            deadline += period_s
            now = loop.time()
            if now > deadline + period_s:  # fell far behind: start from now
                self.counts["tx_overrun"] += 1
                deadline = now
            earliest = sent_at + period_s / 2 if prompted else sent_at
            prompted = await self.wait_for_cycle(deadline, earliest)
            if prompted:
                self.counts["tx_prompt"] += 1
                deadline = loop.time() + period_s / 4
                continue
            # Let a command that arrived with the deadline's wake (the timerfd), or during the
            # precise sleep, reach the safety task (datagram -> queue -> task: a turn of the
            # loop each), so this frame carries it.
            await asyncio.sleep(0)
            if self._timer is None:
                await asyncio.sleep(0)
            self.lateness_ns.append(round((loop.time() - deadline) * 1e9))

    async def wait_for_cycle(self, deadline: float, earliest_prompt: float) -> bool:
        """Sleep until ``deadline``; return True early when something should go out now.

        A prompt is taken from ``earliest_prompt`` on. With the timerfd the deadline wakes the
        loop itself. Without it, the loop's timers wake in whole milliseconds (epoll), so the
        last ``_FINE_S`` before a deadline are slept precisely with ``time.sleep``, holding the
        loop that long at most.
        """
        loop = asyncio.get_running_loop()
        fine_s = 0.0 if self._timer is not None else _FINE_S
        while True:
            now = loop.time() + _DUE_S
            if self._prompt and now >= earliest_prompt:
                self._prompt = False
                return True
            if now >= deadline - fine_s:
                if self._timer is None:
                    time.sleep(max(0.0, deadline - loop.time()))
                return False
            wake_at = math.inf
            if self._timer is not None:
                self._timer.arm(deadline)
            else:
                wake_at = deadline - fine_s
            if self._prompt:
                wake_at = min(wake_at, earliest_prompt)
            waiter = loop.create_future()
            self._waiter = waiter
            handle = loop.call_at(wake_at, _resolve, waiter) if wake_at < math.inf else None
            try:
                await waiter
            finally:
                if handle is not None:
                    handle.cancel()
                self._waiter = None


def _resolve(future: asyncio.Future[None]) -> None:
    if not future.done():
        future.set_result(None)
