"""Many logs: decoded in parallel processes into one dataset, or one log as one table.

Folders and glob patterns name the logs. Each log is one task; a process decodes its logs one
after the other, each into its own parts of the dataset (``message=NAME/part-<log>.parquet``),
so memory per process is that of one log's decode, whatever the fleet's size. The bytes read
come back to one progress bar, each log's counts to its line of the summary. The first error
ends the run (the logs already decoded stay in the dataset). :func:`decode_log` is one log as
one table, for engines that map a function over files (Dask, Spark).
"""

from __future__ import annotations

import functools
import glob
import multiprocessing
import os
import queue
import sys
from collections import Counter
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_EXCEPTION, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vigateway.files import load_dbc
from vigateway.replay.candump import LogError
from vigateway.replay.readers import CANDUMP, PYTHON_CAN

if TYPE_CHECKING:
    import pyarrow as pa

    from vigateway.replay.output import Format

_SUFFIXES = tuple(s for s in (*CANDUMP, *PYTHON_CAN) if s not in (".csv", ".db", ".txt"))
"""The files a folder's logs are (not .csv, .db or .txt: in a folder, too often not logs)."""
_GLOB = frozenset("*?[")


def expand_logs(args: Iterable[str]) -> list[Path]:
    """The logs that files, folders (their logs, recursively) and glob patterns name.

    In the order given, each folder's and pattern's matches sorted; each log once.
    """
    found: list[Path] = []
    for arg in args:
        path = Path(arg)
        if path.is_dir():
            matches = sorted(
                p
                for p in path.rglob("*")
                if p.is_file() and p.name.lower().removesuffix(".gz").endswith(_SUFFIXES)
            )
            if not matches:
                raise LogError(f"{arg}: no logs in this folder ({', '.join(_SUFFIXES)}, .gz)")
        elif _GLOB & set(arg) and not path.exists():
            matches = sorted(Path(p) for p in glob.glob(arg, recursive=True) if Path(p).is_file())
            if not matches:
                raise LogError(f"{arg}: no file matches")
        else:
            matches = [path]
        found.extend(matches)
    return list(dict.fromkeys(found))


@functools.lru_cache(maxsize=4)
def _database(dbc: str) -> Any:  # noqa: ANN401 (a cantools database)
    return load_dbc(dbc, strict=False)


def decode_log(
    path: str | os.PathLike[str],
    dbc: str | os.PathLike[str],
    *,
    messages: Iterable[str] | None = None,
    signals: Iterable[str] | None = None,
) -> pa.Table:
    """One log decoded as one table: every frame the DBC knows, in log order.

    The columns of the dataset's tables (``log``, ``channel``, ``frame_id``, ``timestamp``,
    ``t``), then ``message``, then every signal of the messages seen (null where a frame's
    message has no such signal; types promoted where two messages differ). The arguments are
    paths and names, so that a Dask or Spark job can map it over a fleet's files.
    """
    import numpy as np  # noqa: PLC0415 (the replay stack loads with replay only)
    import pyarrow as pa  # noqa: PLC0415

    from vigateway.replay.decoder import Decoder  # noqa: PLC0415
    from vigateway.replay.logs import Frames  # noqa: PLC0415
    from vigateway.replay.output import arrow_table, dictionaries  # noqa: PLC0415

    decoder = Decoder(
        _database(str(dbc)),
        messages=None if messages is None else set(messages),
        signals=None if signals is None else set(signals),
    )
    parts: list[pa.Table] = []
    lines: list[Any] = []
    for batch in Frames([str(path)], strict=False, progress=False):
        shared = dictionaries(batch)
        for d in decoder.decode(batch):
            table = arrow_table(batch, d, shared)
            parts.append(table.add_column(5, "message", pa.array([d.message] * len(d.rows))))
            lines.append(batch.line[d.rows])
    if not parts:
        return _empty_table()
    table = pa.concat_tables(parts, promote_options="permissive")
    order = np.argsort(np.concatenate(lines), kind="stable")
    return table.take(pa.array(order))


def _empty_table() -> pa.Table:
    """The leading columns and ``message``, with no rows."""
    import pyarrow as pa  # noqa: PLC0415

    return pa.table(
        {
            "log": pa.array([], pa.dictionary(pa.int32(), pa.string())),
            "channel": pa.array([], pa.dictionary(pa.int32(), pa.string())),
            "frame_id": pa.array([], pa.uint32()),
            "timestamp": pa.array([], pa.timestamp("ns", tz="UTC")),
            "t": pa.array([], pa.float64()),
            "message": pa.array([], pa.string()),
        }
    )


@dataclass
class LogResult:
    """What one log's decode counted."""

    log: str
    counts: Counter[str]
    per_message: Counter[str]
    bad: int
    seconds: float


_progress: Any = None  # a worker's queue of bytes read (set in each worker process)


def _worker_init(progress: Any) -> None:  # noqa: ANN401 (a multiprocessing queue)
    global _progress  # noqa: PLW0603 (one per worker process, set once)
    _progress = progress


def _report(n: int) -> None:
    if _progress is not None:
        _progress.put(n)


@dataclass(frozen=True)
class _Task:
    """One log's decode, as a worker process receives it."""

    index: int
    log: str
    dbc: str
    out: str
    kind: Format
    messages: set[str] | None
    signals: set[str] | None
    strict: bool
    strict_length: bool


def _decode_one(task: _Task) -> LogResult:
    """One log into its own parts of the dataset (in a worker process)."""
    from vigateway.replay.decode import decode_logs  # noqa: PLC0415
    from vigateway.replay.logs import Frames  # noqa: PLC0415

    frames = Frames([task.log], strict=task.strict, progress=False, on_progress=_report)
    result = decode_logs(
        frames,
        _database(task.dbc),
        task.kind,
        Path(task.out),
        messages=task.messages,
        signals=task.signals,
        part=f"part-{task.index:05d}",
        common_metadata=False,
        strict_length=task.strict_length,
    )
    return LogResult(task.log, result.counts, result.per_message, frames.bad, result.seconds)


def decode_fleet(  # noqa: PLR0913 (the decode's options, by keyword)
    logs: list[Path],
    dbc: str,
    out: Path,
    kind: Format,
    *,
    jobs: int,
    messages: set[str] | None = None,
    signals: set[str] | None = None,
    strict: bool = False,
    strict_length: bool = False,
    progress: bool = True,
    on_log: Callable[[LogResult], None] | None = None,
) -> list[LogResult]:
    """Decode ``logs`` in ``jobs`` processes into one dataset under ``out``.

    Returns each log's counts, in the order given; ``on_log`` hears each as it ends.
    """
    from tqdm import tqdm  # noqa: PLC0415

    from vigateway.replay.output import write_common_metadata  # noqa: PLC0415

    context = multiprocessing.get_context("fork" if sys.platform == "linux" else "spawn")
    sent: Any = context.Queue()
    total = sum(p.stat().st_size for p in logs if p.exists())
    results: dict[int, LogResult] = {}
    with ProcessPoolExecutor(
        jobs, mp_context=context, initializer=_worker_init, initargs=(sent,)
    ) as pool:
        futures: dict[Future[LogResult], int] = {
            pool.submit(
                _decode_one,
                _Task(i, str(log), dbc, str(out), kind, messages, signals, strict, strict_length),
            ): i
            for i, log in enumerate(logs)
        }
        bar = tqdm(total=total, unit="B", unit_scale=True, desc=f"{len(logs)} logs",
                   disable=not (progress and sys.stderr.isatty()), leave=False)  # fmt: skip
        pending = set(futures)
        try:
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_EXCEPTION)
                _drain(sent, bar.update)
                for future in done:
                    result = future.result()  # the first error ends the run, here
                    results[futures[future]] = result
                    if on_log is not None:
                        on_log(result)
        except BaseException:
            for future in pending:
                future.cancel()
            raise
        finally:
            _drain(sent, bar.update)
            bar.close()
    if kind == "parquet":
        write_common_metadata(out)
    return [results[i] for i in range(len(logs))]


def _drain(sent: Any, update: Callable[[int], object]) -> None:  # noqa: ANN401 (a queue)
    while True:
        try:
            update(sent.get_nowait())
        except queue.Empty:
            return


def default_jobs() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1
