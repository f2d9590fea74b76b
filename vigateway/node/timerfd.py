"""A timer that wakes the loop at an absolute monotonic time to the microsecond: Linux's timerfd.

asyncio's timers wake through epoll, whose timeout is in whole milliseconds (rounded up): a
cycle that waits on one goes out up to a millisecond late, and sleeping the last millisecond
precisely costs a second wake of the thread each cycle (on a virtual machine, each wake is
expensive). A timerfd armed at the deadline (``CLOCK_MONOTONIC``, the loop's own clock) becomes
readable at that time, and the loop wakes once.

``os.timerfd_create`` comes with Python 3.13; before it, the three libc calls are made through
ctypes (no library among the project's dependencies wraps them). Where neither works (not
Linux), :func:`open_timer` returns None and the schedule sleeps the last millisecond instead.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
from collections.abc import Callable

_CLOCK_MONOTONIC = 1
_TFD_NONBLOCK = os.O_NONBLOCK
_TFD_CLOEXEC = 0o2000000
_TFD_TIMER_ABSTIME = 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


class DeadlineTimer:
    """One timerfd: ``arm(at)`` makes it readable at monotonic time ``at`` (seconds)."""

    def __init__(self, fd: int, settime: Callable[[int, float], None]) -> None:
        self.fd = fd
        self._settime = settime

    def arm(self, at_s: float) -> None:
        """Fire once at ``at_s``, replacing any earlier time (a time already past fires at once)."""
        self._settime(self.fd, max(at_s, 1e-9))  # 0 would disarm it

    def clear(self) -> None:
        """Read the firing (the fd is readable until then)."""
        with contextlib.suppress(BlockingIOError):
            os.read(self.fd, 8)

    def close(self) -> None:
        """Release the fd."""
        os.close(self.fd)


def _libc_settime() -> tuple[Callable[[], int], Callable[[int, float], None]] | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        create, settime = libc.timerfd_create, libc.timerfd_settime
    except (OSError, AttributeError):
        return None

    def make() -> int:
        fd = int(create(_CLOCK_MONOTONIC, _TFD_NONBLOCK | _TFD_CLOEXEC))
        if fd < 0:
            raise OSError(ctypes.get_errno(), "timerfd_create")
        return fd

    def arm(fd: int, at_s: float) -> None:
        whole, nanoseconds = divmod(round(at_s * 1e9), 1_000_000_000)  # tv_nsec < 1e9
        spec = _Itimerspec(_Timespec(0, 0), _Timespec(whole, nanoseconds))
        if settime(fd, _TFD_TIMER_ABSTIME, ctypes.byref(spec), None) != 0:
            raise OSError(ctypes.get_errno(), "timerfd_settime")

    return make, arm


def _os_settime() -> tuple[Callable[[], int], Callable[[int, float], None]] | None:
    create = getattr(os, "timerfd_create", None)
    settime = getattr(os, "timerfd_settime", None)
    if create is None or settime is None:
        return None

    def make() -> int:
        return int(create(_CLOCK_MONOTONIC, flags=_TFD_NONBLOCK | _TFD_CLOEXEC))

    def arm(fd: int, at_s: float) -> None:
        settime(fd, flags=_TFD_TIMER_ABSTIME, initial=at_s)

    return make, arm


def open_timer() -> DeadlineTimer | None:
    """A deadline timer, or None where this system has no timerfd."""
    calls = _os_settime() or _libc_settime()
    if calls is None:
        return None
    make, arm = calls
    try:
        return DeadlineTimer(make(), arm)
    except OSError:
        return None
