"""Many logs in parallel processes into one dataset or one JSONL stream; one log as one table.

Folders and glob patterns name the logs. Each log is a task, or, when there are fewer logs than
processes to keep busy, a long candump log is cut at line boundaries into spans, a task each.
A process decodes its tasks one after the other, each into its own parts of the dataset
(``message=NAME/part-<task>.parquet``, numbered in log order) or its own part of the JSONL
(appended to the output in log order), so memory per process is that of one task's decode,
whatever the fleet's size. The bytes read come back to one progress bar, each log's counts
(its spans' summed) to its line of the summary. The first error ends the run (the logs already
decoded stay in the output). :func:`decode_log` is one log as one table, for engines that map
a function over files (Dask, Spark).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import glob
import importlib
import multiprocessing
import os
import queue
import shutil
import signal
import stat
import sys
import tempfile
from collections import Counter
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_EXCEPTION, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

from vigateway.errors import OutputError
from vigateway.replay.candump import CHUNK_BYTES, LogError, Span, starts_as_candump
from vigateway.replay.readers import CANDUMP, PYTHON_CAN, is_candump
from vigateway.small_files import load_dbc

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


def tasks_of(
    logs: list[Path], jobs: int, kind: Format, least: int = CHUNK_BYTES
) -> list[tuple[int, Span]]:
    """The tasks of a run of ``jobs`` processes writing ``kind``: :func:`cut_logs`.

    A JSONL task keeps one core busy, a table task more (its writer threads): tables are cut
    into a span per two processes, JSONL into one per process (docs/benchmarks.md).
    """
    return cut_logs(logs, jobs if kind == "jsonl" else max(1, jobs // 2), least)


def cut_logs(logs: list[Path], jobs: int, least: int = CHUNK_BYTES) -> list[tuple[int, Span]]:
    """The tasks of a run: each log's index and the span of it a task reads, in log order.

    A log is cut into as many spans as its share of all the bytes gives of the ``jobs``
    processes, each span at least ``least`` bytes (a short span costs more than it gains): one
    log and two processes, two spans; a fleet of like logs, a span each. Only an uncompressed
    candump log in a regular file, whose start holds frames, is cut.
    """
    sizes = [_size(p) for p in logs]
    total = sum(sizes)
    tasks: list[tuple[int, Span]] = []
    for i, (log, size) in enumerate(zip(logs, sizes, strict=True)):
        spans = min(jobs, size // least, round(size * jobs / total)) if total else 1
        if spans < 2 or not (is_candump(log) and log.suffix != ".gz" and starts_as_candump(log)):
            tasks.append((i, (0, None)))
            continue
        cuts = [size * k // spans for k in range(spans)]
        tasks.extend(
            (i, (cut, None if k == spans - 1 else cuts[k + 1])) for k, cut in enumerate(cuts)
        )
    return tasks


def _size(path: Path) -> int:
    """A regular file's size; 0 for anything else (a FIFO, a device: never cut)."""
    try:
        st = path.stat()
    except OSError:
        return 0
    return st.st_size if stat.S_ISREG(st.st_mode) else 0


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

    from vigateway.replay.compiled import Decoder  # noqa: PLC0415
    from vigateway.replay.log_set import Frames  # noqa: PLC0415
    from vigateway.replay.output import ArrowTables  # noqa: PLC0415

    decoder = Decoder(
        _database(str(dbc)),
        messages=None if messages is None else set(messages),
        signals=None if signals is None else set(signals),
    )
    parts: list[pa.Table] = []
    lines: list[Any] = []
    tables = ArrowTables()
    for batch in Frames([str(path)], strict=False, progress=False):
        decoded = decoder.decode(batch)
        for d, table in zip(decoded, tables(batch, decoded), strict=True):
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
_stop: Any = None  # the last task to go on (all of them, else): lowered when the run ends early
_index = -1  # the task a worker is in
_EVERY_TASK = 2**62
_GRACE_S = 2.0
"""How long the tasks running when the run ends early have to see its stop."""


class Stopped(Exception):  # noqa: N818 (what happened, not an error of its own)
    """A worker's task ended because the run did."""


_busy = False  # a worker is in a task
_leave = False  # a worker leaves once its task has unwound (SIGTERM)


def _worker_init(progress: Any, stop: Any) -> None:  # noqa: ANN401 (multiprocessing objects)
    """A worker: the run's queue and stop; the end of a run is the parent's to say.

    Ctrl-C reaches the whole process group: a worker leaves it to the parent, which sets the
    stop (a task sees it at its next chunk) and kills the workers still running after a grace
    period. SIGTERM (a group's stop): a task unwinds, its writer removing what it has not
    finished, and the worker exits; an idle worker just exits.
    """
    global _progress, _stop  # one per worker process, set once
    _progress, _stop = progress, stop
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_sigterm)
    _die_with_parent()


_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """A worker ends when its parent does, however the parent ended (a SIGKILL included).

    Without this a worker blocked reading a FIFO log outlives a killed parent forever. Linux
    only (prctl); elsewhere a worker notices at its next task.
    """
    parent = multiprocessing.parent_process()
    if sys.platform != "linux" or parent is None:
        return
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent.pid:  # the parent went before the request was made
        os._exit(1)


def _on_sigterm(signum: int, frame: object) -> None:
    global _leave  # noqa: PLW0603 (the worker's state)
    if _busy:
        _leave = True
        raise Stopped
    os._exit(0)  # idle: nothing to finish or remove


def _report(n: int) -> None:
    """Bytes read; and where the run has ended, the end of this task (a chunk at most later)."""
    if _progress is not None:
        _progress.put(n)
    if _stop is not None and _index > _stop.value:
        raise Stopped


@dataclass(frozen=True)
class _Task:
    """One log's decode (or a span of it), as a worker process receives it."""

    index: int
    log: str
    span: Span
    out: str
    dbc: str
    kind: Format
    messages: set[str] | None
    signals: set[str] | None
    strict: bool
    strict_length: bool
    j1939: bool = False


def _decode_one(task: _Task) -> LogResult:
    """One log (or span) into its own parts of the output (in a worker process)."""
    global _busy, _index  # noqa: PLW0603 (the worker's state, for its SIGTERM handler)
    _busy, _index = True, task.index
    try:
        return _decode_task(task)
    finally:
        _busy = False
        if _leave:
            os._exit(0)  # unwound after SIGTERM: the parent is ending the run


def _decode_task(task: _Task) -> LogResult:
    from vigateway.replay.decode_run import decode_logs  # noqa: PLC0415
    from vigateway.replay.log_set import Frames  # noqa: PLC0415

    frames = Frames(
        [task.log], strict=task.strict, progress=False, on_progress=_report, span=task.span
    )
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
        j1939=task.j1939,
    )
    return LogResult(task.log, result.counts, result.per_message, frames.bad, result.seconds)


def decode_fleet(  # noqa: PLR0913 (the decode's options, by keyword)
    logs: list[Path],
    dbc: str,
    out: Path | None,
    kind: Format,
    *,
    jobs: int,
    messages: set[str] | None = None,
    signals: set[str] | None = None,
    strict: bool = False,
    strict_length: bool = False,
    j1939: bool = False,
    progress: bool = True,
    on_log: Callable[[LogResult], None] | None = None,
    span_bytes: int = CHUNK_BYTES,
) -> list[LogResult]:
    """Decode ``logs`` in ``jobs`` processes: one dataset under ``out`` (Parquet, CSV), or JSONL.

    JSONL is one stream in log order (``out``: a file, None: stdout), as one process writes it:
    each task writes its own part next to the output, and the parts are appended in order as
    they are done (each removed once appended). Returns each log's counts, in the order given;
    ``on_log`` hears each, in that order, once it and the logs before it have ended.
    ``span_bytes``: the least bytes of a span (see :func:`cut_logs`).
    """
    from tqdm import tqdm  # noqa: PLC0415

    from vigateway.replay.output import write_common_metadata  # noqa: PLC0415

    context = multiprocessing.get_context("fork" if sys.platform == "linux" else "spawn")
    sent: Any = context.Queue()
    stop = context.Value("q", _EVERY_TASK)
    total = sum(_size(p) for p in logs)
    tasks = tasks_of(logs, jobs, kind, span_bytes)
    if context.get_start_method() == "fork":
        _preload(dbc, kind)
    with contextlib.ExitStack() as stack:
        joined = stack.enter_context(_Joined(out)) if kind == "jsonl" else None
        if joined is None and out is None:
            raise OutputError(f"--format {kind} writes a directory: give --out DIR")
        others = set(multiprocessing.active_children())
        workers, init = min(jobs, len(tasks)), (_worker_init, (sent, stop))
        pool = stack.enter_context(
            ProcessPoolExecutor(workers, mp_context=context, initializer=init[0], initargs=init[1])
        )
        options = (dbc, kind, messages, signals, strict, strict_length, j1939)
        futures: dict[Future[LogResult], tuple[int, int]] = {}
        for k, (i, span) in enumerate(tasks):
            target = str(joined.part(k) if joined is not None else out)
            task = _Task(k, str(logs[i]), span, target, *options)
            futures[pool.submit(_decode_one, task)] = (k, i)
        ours = [p for p in multiprocessing.active_children() if p not in others]
        bar = tqdm(total=total, unit="B", unit_scale=True, desc=f"{len(logs)} logs",
                   disable=not (progress and sys.stderr.isatty()), leave=False)  # fmt: skip
        run = _Results(futures, joined, stop, on_log)
        pending = set(futures)
        try:
            while pending and not run.settled(pending):
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_EXCEPTION)
                _drain(sent, bar.update)
                for future in sorted(done, key=lambda f: futures[f][0]):
                    run.take(future, pending)
        except BaseException:
            _stop_workers(stop, pending, ours)
            if joined is None and out is not None:
                _remove_parts(out, kind, _unfinished(futures))
            raise
        finally:
            _drain(sent, bar.update)
            bar.close()
        if run.failed is not None:
            last, error = run.failed
            _stop_workers(stop, pending, ours)
            if joined is None and out is not None:
                _remove_parts(out, kind, (k for k, _ in futures.values() if k > last))
                if kind == "parquet":
                    write_common_metadata(out)  # of what is kept, as one process writes it
            raise error
    if kind == "parquet" and out is not None:
        write_common_metadata(out)
    return [run.results[i] for i in range(len(logs))]


class _Results:
    """The tasks' results, taken in task order as they end, and where a log error ends the run.

    The first task, in order, that ends on a log error (a damaged .gz, a bad line with
    ``--strict``) ends the run as one process does: its frames before the error are kept, the
    tasks before it go on to their end, the tasks after it stop and leave nothing.
    """

    def __init__(
        self,
        futures: dict[Future[LogResult], tuple[int, int]],
        joined: _Joined | None,
        stop: Any,  # noqa: ANN401 (a multiprocessing Value)
        on_log: Callable[[LogResult], None] | None,
    ) -> None:
        self.futures = futures
        self.joined = joined
        self.stop = stop
        self.on_log = on_log
        self.left = Counter(i for _, i in futures.values())
        self.results: dict[int, LogResult] = {}
        self.failed: tuple[int, LogError] | None = None
        """The task that ended on the run's log error, and the error."""
        self._told = 0  # the logs told to ``on_log`` so far, in log order

    def take(self, future: Future[LogResult], pending: set[Future[LogResult]]) -> None:
        """A task has ended; any error but a log error ends the run here."""
        k, i = self.futures[future]
        if self.failed is not None and k > self.failed[0]:
            return  # after the log error: not in the output
        error = future.exception()
        if isinstance(error, LogError):
            self.failed = (k, error)
            self.stop.value = k  # the tasks after it stop at their next chunk
            for later in pending:
                if self.futures[later][0] > k:
                    later.cancel()
            if self.joined is not None:
                self.joined.end_at(k)
                self.joined.done(k)
            return
        result = future.result()
        if self.joined is not None:
            self.joined.done(k)
        self.results[i] = _add(self.results[i], result) if i in self.results else result
        self.left[i] -= 1
        # Each log's line in log order (a log after a log error is never told of).
        while self._told in self.results and not self.left[self._told]:
            if self.on_log is not None:
                self.on_log(self.results[self._told])
            self._told += 1

    def settled(self, pending: set[Future[LogResult]]) -> bool:
        """Whether the run ends on its log error now: no task before it is still running."""
        failed = self.failed
        return failed is not None and all(self.futures[f][0] > failed[0] for f in pending)


def _stop_workers(
    stop: Any,  # noqa: ANN401 (a multiprocessing Value: the last task to go on)
    pending: set[Future[LogResult]],
    workers: list[multiprocessing.process.BaseProcess],
) -> None:
    """The run ends early: every task ends, within a chunk or killed.

    The tasks not started never start; a running one sees ``stop`` when it reads its next
    chunk and removes what it has not finished. A worker still running after a grace period
    (a log that is a pipe whose writer is silent) is killed; the parts of every task that
    did not finish are then removed by :func:`_remove_parts`.
    """
    stop.value = -1
    for future in pending:
        future.cancel()
    wait(pending, timeout=_GRACE_S)
    for worker in workers:
        if worker.is_alive():
            worker.kill()


def _remove_parts(out: Path, kind: Format, tasks: Iterable[int]) -> None:
    """The tables of tasks that did not finish (a killed worker could not remove its own)."""
    for k in tasks:
        for path in out.glob(f"message=*/part-{k:05d}.{kind}"):
            with contextlib.suppress(OSError):
                path.unlink()
            with contextlib.suppress(OSError):
                path.parent.rmdir()  # only if it is empty: another part may be there


def _preload(dbc: str, kind: Format) -> None:
    """Loaded once, before the workers are forked: the DBC, the decoder, the writers' modules.

    pyarrow's import alone is a tenth of a second each worker would wait for.
    """
    _database(dbc)
    importlib.import_module("vigateway.replay.compiled")
    importlib.import_module("vigateway.replay.output")
    if kind == "jsonl":
        importlib.import_module("pyarrow.compute")


class _Joined:
    """One JSONL output from the tasks' parts, appended in task order as they are done."""

    def __init__(self, out: Path | None) -> None:
        self._out = out
        self._name = str(out) if out is not None else "stdout"
        self._next = 0
        self._last = _EVERY_TASK
        self._done: set[int] = set()
        self._stack = contextlib.ExitStack()

    def __enter__(self) -> _Joined:
        # The parts beside a file (its disk), else (stdout, a pipe, a device) in the temp dir.
        beside = self._out is not None and (self._out.is_file() or not self._out.exists())
        try:
            folder = tempfile.TemporaryDirectory(
                prefix=".vigateway-jsonl-", dir=self._out.parent if beside and self._out else None
            )
            self._parts = Path(self._stack.enter_context(folder))
            self._file: BinaryIO = (
                self._stack.enter_context(self._out.open("wb"))
                if self._out is not None
                else sys.stdout.buffer
            )
        except OSError as err:
            self._stack.close()
            raise OutputError(f"{self._name}: cannot write: {err.strerror or err}") from err
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self._file.flush()
        except OSError as err:
            if exc[0] is None:
                raise OutputError(f"{self._name}: cannot write: {err.strerror or err}") from err
        finally:
            self._stack.close()

    def part(self, k: int) -> Path:
        """Where task ``k`` writes its lines."""
        return self._parts / f"part-{k:05d}.jsonl"

    def end_at(self, k: int) -> None:
        """Task ``k``'s part is the last to be appended (the run ended on its log error)."""
        self._last = k

    def done(self, k: int) -> None:
        """Task ``k`` is done: append every part that is next in order."""
        self._done.add(k)
        while self._next in self._done and self._next <= self._last:
            part = self.part(self._next)
            try:
                with part.open("rb") as f:
                    self._file.flush()
                    shutil.copyfileobj(f, self._file, 1 << 20)
            except OSError as err:
                raise OutputError(f"{self._name}: cannot write: {err.strerror or err}") from err
            part.unlink()
            self._next += 1


def _unfinished(futures: dict[Future[LogResult], tuple[int, int]]) -> set[int]:
    """The tasks of every log that one of its tasks left unfinished (a log is all or none).

    A task that ended on a log error (a damaged .gz, a bad line with --strict) kept its
    frames before it, as one process does: it is finished.
    """
    failed = {i for f, (_, i) in futures.items() if not _finished(f)}
    return {k for k, i in futures.values() if i in failed}


def _finished(future: Future[LogResult]) -> bool:
    if not future.done() or future.cancelled():
        return False
    error = future.exception()
    return error is None or isinstance(error, LogError)


def _add(a: LogResult, b: LogResult) -> LogResult:
    """Two spans' results as one log's (the seconds: the longer span's, they ran side by side)."""
    return LogResult(
        a.log, a.counts + b.counts, a.per_message + b.per_message, a.bad + b.bad,
        max(a.seconds, b.seconds),
    )  # fmt: skip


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
