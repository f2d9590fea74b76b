"""Any log python-can or vigateway reads, as batches of frames.

candump logs (``.log``, ``.candump``, ``.txt``, and those ending in ``.gz``) take the fast
reader (:mod:`vigateway.replay.candump`); Vector ASC and BLF, PEAK TRC and the rest of what
python-can's ``LogReader`` knows go through python-can, a batch of frames at a time.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from vigateway.replay.candump import LogError, OnBad, Span, read_candump
from vigateway.replay.columns import FrameBatch, batch_of

CANDUMP = (".log", ".candump", ".txt")
PYTHON_CAN = (".asc", ".blf", ".trc", ".csv", ".mf4", ".db")
_BATCH = 50_000

if TYPE_CHECKING:
    import can


def is_candump(path: Path) -> bool:
    """Whether a file is read as a candump log."""
    suffixes = path.suffixes[-2:] if path.suffix == ".gz" else path.suffixes[-1:]
    return bool(suffixes) and suffixes[0].lower() in CANDUMP


def read_log(
    path: str | Path,
    *,
    on_bad: OnBad | None = None,
    on_progress: Callable[[int], None] | None = None,
    span: Span | None = None,
) -> Iterator[FrameBatch]:
    """The frames of a log, a batch at a time, in log order (``span``: of a candump log)."""
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such file")
    if is_candump(p):
        yield from read_candump(p, on_bad=on_bad, on_progress=on_progress, span=span)
        return
    if span is not None:
        raise LogError(f"{p}: only a candump log is read in spans")
    if p.suffix.lower().removesuffix(".gz") not in PYTHON_CAN and not p.name.endswith(".gz"):
        known = ", ".join((*CANDUMP, *PYTHON_CAN))
        raise LogError(f"{p}: not a log format vigateway knows ({known}, and .gz of them)")
    yield from _python_can(p)


def _python_can(path: Path) -> Iterator[FrameBatch]:
    import can  # noqa: PLC0415 (a candump log needs no python-can: its import is 0.1 s)

    try:
        reader = can.LogReader(str(path))
    except (ValueError, OSError, can.CanError) as err:
        raise LogError(f"{path}: cannot read: {err}") from err
    record = 1
    pending: list[can.Message] = []
    try:
        for message in reader:
            pending.append(message)
            if len(pending) == _BATCH:
                yield batch_of(pending, record)
                record += len(pending)
                pending = []
    except (ValueError, OSError, can.CanError, IndexError, KeyError) as err:
        raise LogError(f"{path}: record {record + len(pending)}: {err}") from err
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()
    if pending:
        yield batch_of(pending, record)
