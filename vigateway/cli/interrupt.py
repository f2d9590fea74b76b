"""How a command ends after Ctrl-C: one rule for all.

Exit status 130 and a line saying what was done (after the safe stop, where there is one),
never a traceback. SIGTERM, systemd's stop, is an orderly end: 0 (a batch command that would
leave unfinished work behind unwinds as for Ctrl-C instead, and ends with 143). A subcommand
says what an interrupt leaves behind with ``set_defaults(on_interrupt=...)``.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import asyncio
    from collections.abc import Iterator

INTERRUPTED = 130
"""The exit status after Ctrl-C (128 + SIGINT), as shells report it."""
TERMINATED = 143
"""The exit status of a batch command that SIGTERM stopped (128 + SIGTERM)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM in a batch command: unwinds as Ctrl-C does, its cleanups with it."""


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM (``kill``, ``timeout``, systemd) ends a batch command the way Ctrl-C does.

    For a command that leaves work behind when killed outright (unfinished tables, parts of
    a JSONL output): it unwinds, each writer removes what it has not finished, and it exits
    with 143. The daemon's SIGTERM is its orderly stop instead (:func:`stop_on_signals`).
    The handler before is back when the block ends.
    """

    def on_sigterm(signum: int, frame: object) -> None:
        raise Terminated

    before = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)


def interrupted(done: str, err: KeyboardInterrupt | None = None) -> int:
    """Say what was done, and return the status."""
    if isinstance(err, Terminated):
        print(f"terminated: {done}", file=sys.stderr)
        return TERMINATED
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
