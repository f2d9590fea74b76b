"""How a command ends after Ctrl-C: one rule for all.

Exit status 130 and a line saying what was done (after the safe stop, where there is one),
never a traceback. SIGTERM, systemd's stop, is an orderly end: 0. A subcommand says what an
interrupt leaves behind with ``set_defaults(on_interrupt=...)``.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import asyncio

INTERRUPTED = 130
"""The exit status after Ctrl-C (128 + SIGINT), as shells report it."""


def interrupted(done: str) -> int:
    """Say what was done, and return the status."""
    print(f"interrupted: {done}", file=sys.stderr)
    return INTERRUPTED


def after_stop(signals: list[signal.Signals], done: str | None) -> int:
    """The status after an orderly stop that ``signals`` asked for (none: the run ended)."""
    if signal.SIGINT not in signals:
        return 0
    return interrupted(done or "stopped")


def stop_on_signals(stop: asyncio.Event, received: list[signal.Signals]) -> None:
    """On the running loop: SIGINT and SIGTERM set ``stop``; each is appended to ``received``."""
    import asyncio  # noqa: PLC0415 (the commands without a loop, and --version, never load it)

    loop = asyncio.get_running_loop()

    def on_signal(sig: signal.Signals) -> None:
        received.append(sig)
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, on_signal, sig)
