"""Reading many logs in turn: bad lines reported with their file and line, and progress."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from vigateway.errors import OutputError
from vigateway.replay.candump import LogError, Span
from vigateway.replay.columns import BadLine, FrameBatch

_SHOWN_BAD = 20
"""Malformed lines reported one by one; the rest are counted."""


def check_not_an_input(out: Path | None, logs: list[str]) -> None:
    """Refuse an output that is one of the inputs (it would be truncated before it is read)."""
    if out is None or not out.exists():
        return
    for log in logs:
        with contextlib.suppress(OSError):
            if os.path.samefile(out, log):
                msg = f"{out}: --out is one of the logs being read"
                raise OutputError(msg)


class Frames:
    """The frames of several logs in turn, with bad lines reported and counted, and progress."""

    def __init__(
        self,
        logs: list[str],
        *,
        strict: bool,
        progress: bool,
        on_progress: Callable[[int], None] | None = None,
        span: Span | None = None,
    ) -> None:
        self.logs = [Path(p) for p in logs]
        if span is not None and len(self.logs) != 1:
            raise ValueError("a span is of one log")
        self.span = span
        """Only these bytes of the one log (its lines numbered as in the whole file)."""
        self.strict = strict
        self.bad = 0
        self._progress = progress and sys.stderr.isatty() and on_progress is None
        self._on_progress = on_progress
        """Hears the bytes read, instead of a bar per log (one bar over many processes)."""
        self._current = Path()

    def _on_bad(self, bad: BadLine) -> None:
        where = f"{self._current}:{bad.line}"
        if self.strict:
            raise LogError(f"{where}: {bad.reason}: {bad.text[:80]!r}")
        self.bad += 1
        if self.bad <= _SHOWN_BAD:
            print(f"warning: {where}: {bad.reason}, skipped: {bad.text[:80]!r}", file=sys.stderr)

    def __iter__(self) -> Iterator[FrameBatch]:
        from vigateway.replay.readers import read_log  # noqa: PLC0415 (numpy: replay only)

        for path in self.logs:
            self._current = path
            bar = _bar(path, self._progress)
            progress = self._on_progress or bar.update
            try:
                for batch in read_log(
                    path, on_bad=self._on_bad, on_progress=progress, span=self.span
                ):
                    batch.log = str(path)
                    yield batch
            finally:
                bar.close()


def _bar(path: Path, enabled: bool) -> Any:  # noqa: ANN401 (a tqdm bar)
    from tqdm import tqdm  # noqa: PLC0415

    total = path.stat().st_size if path.exists() and path.suffix != ".gz" else None
    return tqdm(
        total=total, unit="B", unit_scale=True, desc=path.name, disable=not enabled, leave=False
    )
