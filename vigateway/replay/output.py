"""Decoded frames out: JSONL, CSV and Parquet.

JSONL is one object per frame, in log order. CSV and Parquet are a dataset, one table per
message partitioned the Hive way, ``OUT/message=<NAME>/<part>.parquet``, that DuckDB, Spark,
pyarrow.dataset, pandas and Polars read as one table (the partition gives the ``message``
column). Every table starts with ``log`` (the log file), ``channel``, ``frame_id``,
``timestamp`` (TIMESTAMP, ns, UTC: a candump log's digits exactly, the nearest nanosecond of
``t`` for python-can's formats) and ``t`` (the seconds as the double python-can gives), then
the signals (one named like a leading column gets ``_signal`` after its name).

Column types follow the values cantools gives: integers as int64 (uint64 for unsigned 64-bit
raw values), scaled values as float64; a signal that multiplexing leaves out of a frame is null
there (and absent from that frame's JSON object). JSON has no non-finite numbers: a float
signal's inf, -inf or NaN is the string "inf", "-inf" or "nan" there (Parquet keeps the float).
"""

from __future__ import annotations

import contextlib
import functools
import glob
import math
import os
import re
import sys
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, BinaryIO, Literal

import msgspec
import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from vigateway.errors import OutputError
from vigateway.replay.columns import MAX_NS_SECONDS, FrameBatch
from vigateway.replay.compiled import Decoded

Format = Literal["jsonl", "csv", "parquet", "mcap"]
_FLUSH_ROWS = 300000
_WRITERS = 2
"""Threads writing a dataset's tables (each message's file belongs to one)."""


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name)


class JsonlWriter:
    """One JSON object per decoded frame, in log order."""

    def __init__(self, out: Path | None) -> None:
        try:
            self._file: BinaryIO = open(out, "wb") if out is not None else sys.stdout.buffer  # noqa: SIM115
        except OSError as err:
            raise OutputError(f"{out}: cannot write: {err.strerror or err}") from err
        self._own = out is not None
        self._name = str(out) if out is not None else "stdout"
        self._encoder = msgspec.json.Encoder()
        # Written in a thread (a write lets go of the GIL) while the next batch is parsed.
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="replay-jsonl")
        self._pending: Future[int] | None = None

    def write(self, batch: FrameBatch, decoded: list[Decoded]) -> None:
        """The frames of one batch, in log order.

        Column by column, in Arrow's compute kernels: every value is encoded once by msgspec
        for its whole column (the list's text is the column's values), and each set of signals
        present joins its columns and the literal text around them element by element. The
        bytes a dict per row encoded by msgspec would give, without the dict or a Python loop
        per row.
        """
        import pyarrow.compute as pc  # noqa: PLC0415 (57 ms of import: JSONL's alone)

        parts: list[pa.Array] = []
        rows: list[npt.NDArray[np.intp]] = []
        channels = _binaries([self._encoder.encode(c) + b"," for c in batch.channels])
        for d in decoded:
            if not len(d.rows):
                continue
            t = self._with_commas(batch.t[d.rows].tolist())
            ch = channels.take(from_numpy(batch.channel[d.rows].astype(np.int32, copy=False)))
            fid = self._with_commas(batch.arbitration_id[d.rows].tolist())
            names = list(d.columns)
            values = [self._with_commas(_json_values(d.columns[n])) for n in names]
            head = b',"message":' + self._encoder.encode(d.message) + b',"signals":{'
            keys = [self._encoder.encode(n) + b":" for n in names]
            for picked, shown in _patterns(d, names):
                columns = [t, ch, fid, *(values[k] for k in shown)]
                if picked is not None:
                    at = from_numpy(picked)
                    columns = [c.take(at) for c in columns]
                pieces: list[Any] = [b'{"t":', columns[0], b'"channel":', columns[1], b'"id":']
                fields = [
                    item for k, c in zip(shown, columns[3:], strict=True) for item in (keys[k], c)
                ]
                if fields:
                    fields[-1] = pc.binary_slice(fields[-1], 0, -1)  # no comma after the last
                    pieces += [pc.binary_slice(columns[2], 0, -1), head, *fields, b"}}\n"]
                else:
                    pieces += [pc.binary_slice(columns[2], 0, -1), head, b"}}\n"]
                texts = [_large(p) if isinstance(p, bytes) else p for p in [*pieces, b""]]
                parts.append(pc.binary_join_element_wise(*texts))
                rows.append(d.rows if picked is None else d.rows[picked])
        if not parts:
            return
        order = np.argsort(np.concatenate(rows), kind="stable")
        lines = pa.concat_arrays(parts).take(from_numpy(order))
        offsets = np.frombuffer(lines.buffers()[1], np.int64, len(lines) + 1, lines.offset * 8)
        text = memoryview(lines.buffers()[2])[offsets[0] : offsets[-1]]
        self._wait()
        self._pending = self._pool.submit(self._file.write, text)

    def _wait(self) -> None:
        """The write under way done; its failure is an OutputError."""
        pending, self._pending = self._pending, None
        if pending is None:
            return
        try:
            pending.result()
        except OSError as err:
            raise OutputError(f"{self._name}: cannot write: {err.strerror or err}") from err

    def _with_commas(self, values: list[Any]) -> pa.Array:
        """Each value as JSON and a comma: Arrow (large) binary values over the encoder's bytes.

        The whole list encoded at once, its closing bracket made the last value's comma, the
        values cut at the commas: a value with a comma of its own (none of a decoder's
        numbers, nulls and "inf" strings has one) is encoded alone instead.
        """
        encoded = bytearray(self._encoder.encode(values))
        encoded[-1] = ord(",")
        commas = np.flatnonzero(np.frombuffer(encoded, np.uint8) == ord(","))
        if len(commas) != len(values) or not values:
            return _binaries([self._encoder.encode(v) + b"," for v in values])
        offsets = np.empty(len(values) + 1, np.int64)
        offsets[0] = 1
        offsets[1:] = commas + 1
        buffers = [None, pa.py_buffer(offsets), pa.py_buffer(encoded)]
        return pa.Array.from_buffers(pa.large_binary(), len(values), buffers)

    def close(self) -> None:
        """Flush (and close a file); a failure is an OutputError."""
        try:
            self._wait()
            self._pool.shutdown()
            self._file.flush()
            if self._own:
                self._file.close()
        except OutputError:
            self.abort()
            raise
        except OSError as err:
            self.abort()
            raise OutputError(f"{self._name}: cannot write: {err.strerror or err}") from err

    def abort(self) -> None:
        """Give up after an error: close quietly (and leave stdout harmless for the exit)."""
        with contextlib.suppress(Exception):
            self._wait()
        self._pool.shutdown(wait=True)
        with contextlib.suppress(OSError):
            self._file.flush()
        if self._own:
            with contextlib.suppress(OSError):
                self._file.close()
        else:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._file.fileno())
            os.close(devnull)


LEADING = ("log", "channel", "frame_id", "timestamp", "t")
"""The columns before the signals, in every table (and ``message``, the partition)."""
_RESERVED = {name.casefold() for name in (*LEADING, "message")}


def column_name(signal: str) -> str:
    """A signal's column: its name, unless an engine would take it for a leading column."""
    return f"{signal}_signal" if signal.casefold() in _RESERVED else signal


def timestamps(t: np.ndarray[Any, Any], t_ns: np.ndarray[Any, Any] | None) -> pa.Array:
    """TIMESTAMP (ns, UTC), from the log's own digits where the reader kept them (candump).

    Else the nearest nanosecond of each double (python-can's formats give seconds only); a
    double outside the range of int64 nanoseconds (or NaN) is a null timestamp.
    """
    kind = pa.timestamp("ns", tz="UTC")
    if t_ns is not None:
        return from_numpy(t_ns.astype(np.int64, copy=False), arrow_type=kind)
    outside = ~(np.abs(t) <= MAX_NS_SECONDS)  # NaN too: null, not a wrapped integer
    t = np.where(outside, 0.0, t)
    seconds = np.floor(t)
    fraction = np.round((t - seconds) * 1e9).astype(np.int64)
    ns = seconds.astype(np.int64) * 1_000_000_000 + fraction
    return from_numpy(ns, outside if outside.any() else None, arrow_type=kind)


def table_path(out: Path, message: str, part: str, kind: str) -> Path:
    """Where a message's part of the dataset goes."""
    return out / f"message={_safe(message)}" / f"{part}.{kind}"


def _patterns(d: Decoded, names: list[str]) -> list[tuple[npt.NDArray[np.intp] | None, list[int]]]:
    """The rows (None: all) of each set of signals present, and which signals those are."""
    masks = [(k, d.present[n]) for k, n in enumerate(names) if n in d.present]
    if not masks:
        return [(None, list(range(len(names))))]
    always = [k for k, n in enumerate(names) if n not in d.present]
    matrix = np.stack([mask for _, mask in masks], axis=1)  # a row per frame, a column per mask
    patterns, inverse = np.unique(matrix, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    out: list[tuple[npt.NDArray[np.intp] | None, list[int]]] = []
    for p, pattern in enumerate(patterns.tolist()):
        shown = sorted(always + [k for (k, _), on in zip(masks, pattern, strict=True) if on])
        out.append((np.flatnonzero(inverse == p), shown))
    return out


def _non_finite(value: float) -> str:
    return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")


def _json_values(column: np.ndarray[Any, Any]) -> list[Any]:
    """A column's values for JSON: a non-finite float as "inf", "-inf" or "nan" (not null)."""
    values: list[Any] = column.tolist()
    if column.dtype.kind == "f":
        if np.isfinite(column).all():
            return values
        return [v if math.isfinite(v) else _non_finite(v) for v in values]
    if column.dtype == object:
        return [
            _non_finite(v) if isinstance(v, float) and not math.isfinite(v) else v for v in values
        ]
    return values


class TableWriter:
    """One table per message: ``OUT/message=<NAME>/<part>.parquet`` (or ``.csv``)."""

    def __init__(
        self,
        out: Path,
        kind: Literal["csv", "parquet"],
        part: str = "part-0",
        *,
        common_metadata: bool = True,
    ) -> None:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutputError(f"{out}: cannot create: {err.strerror or err}") from err
        self._out = out
        self._kind = kind
        self._part = part
        self._common_metadata = common_metadata and kind == "parquet"
        self._writers: dict[str, _TableFile] = {}
        self._schemas: dict[str, pa.Schema] = {}
        # Files are written in threads (pyarrow lets go of the GIL) while the next chunk is
        # parsed and decoded; at most a few batches wait, so memory stays bounded. Each message
        # belongs to one of two writer threads (its file is written in order by one thread),
        # so that the last tables, written once the log is read, take two cores.
        self._pools = [
            ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"replay-write-{k}")
            for k in range(_WRITERS)
        ]
        self._owner: dict[str, int] = {}
        self._load = [0] * _WRITERS
        self._pending: deque[Future[None]] = deque()
        # Tables wait until some 300,000 rows are buffered, then go out together, written in the
        # writer thread: fewer row groups (their metadata stays in memory until the file closes).
        self._buffered: dict[str, list[pa.Table]] = {}
        self._buffered_rows = 0
        self._tables = ArrowTables()

    def write(self, batch: FrameBatch, decoded: list[Decoded]) -> None:
        """The frames of one batch, appended to each message's table."""
        for d, table in zip(decoded, self._tables(batch, decoded), strict=True):
            self._buffered.setdefault(d.message, []).append(table)
            self._buffered_rows += len(d.rows)
        if self._buffered_rows >= _FLUSH_ROWS:
            self._flush()

    def _flush(self) -> None:
        while len(self._pending) > _WRITERS:
            self._pending.popleft().result()
        tables, self._buffered, self._buffered_rows = self._buffered, {}, 0
        self._share_out(tables)
        shares: list[dict[str, list[pa.Table]]] = [{} for _ in self._pools]
        for message, parts in tables.items():
            shares[self._owner[message]][message] = parts
        for pool, share in zip(self._pools, shares, strict=True):
            if share:
                self._pending.append(pool.submit(self._append_all, share))

    def _share_out(self, tables: dict[str, list[pa.Table]]) -> None:
        """The new messages' schemas (their first tables'), and their writer threads.

        Each goes to the thread with the least work so far, the largest first (work: its
        columns times its rows, and some 2,000 rows' worth a column for the column's own
        costs), so that the threads' shares of the last tables, written once the log is read,
        come out even.
        """
        new = []
        for message, parts in tables.items():
            if message not in self._owner:
                self._schemas[message] = parts[0].schema
                rows = sum(p.num_rows for p in parts)
                new.append((parts[0].num_columns * (rows + 2000), message))
        for work, message in sorted(new, reverse=True):
            owner = self._load.index(min(self._load))
            self._owner[message] = owner
            self._load[owner] += work

    def _append_all(self, tables: dict[str, list[pa.Table]]) -> None:
        for message, parts in tables.items():
            schema = self._schemas[message]
            same = [p if p.schema == schema else p.cast(schema) for p in parts]
            self._append(message, pa.concat_tables(same))

    def _append(self, message: str, table: pa.Table) -> None:
        schema = self._schemas[message]
        if message not in self._writers:
            path = table_path(self._out, message, self._part, self._kind)
            try:
                path.parent.mkdir(exist_ok=True)
                self._writers[message] = _TableFile(path, schema, self._kind)
            except (OSError, pa.ArrowException) as err:
                raise OutputError(f"{path}: cannot write: {err}") from err
        elif table.schema != schema:
            table = table.cast(schema)  # a column typed by its first batch (ints stay ints)
        try:
            self._writers[message].write_table(table)
        except (OSError, pa.ArrowException) as err:
            path = table_path(self._out, message, self._part, self._kind)
            raise OutputError(f"{path}: cannot write: {err}") from err

    def close(self) -> None:
        """Finish every table; a failure is an OutputError, and no unfinished file is left."""
        staged = self._out / f".{COMMON_METADATA}.{self._part}"
        try:
            self._flush()  # where an earlier table's failure may be heard of
            # Each thread closes its own files once its last tables are written (a footer
            # each: in the main thread one after another, a third of the run's last tenth).
            closing = [pool.submit(self._close_own, k) for k, pool in enumerate(self._pools)]
            if self._common_metadata:
                # Meanwhile the dataset's schema, beside: in place once every table is whole.
                known = {
                    table_path(self._out, message, self._part, self._kind): schema
                    for message, schema in self._schemas.items()
                }
                write_common_metadata(self._out, known, staged)
            while self._pending:
                self._pending.popleft().result()
            failed = [f for future in closing for f in future.result()]
            if failed:
                msg = f"{self._out}: cannot write: {failed[0]} (unfinished tables removed)"
                raise OutputError(msg)
            if staged.exists():
                os.replace(staged, self._out / COMMON_METADATA)
        except BaseException:
            with contextlib.suppress(OSError):
                staged.unlink()
            self.abort()
            raise
        for pool in self._pools:
            pool.shutdown()

    def _close_own(self, pool: int) -> list[str]:
        """Close the files of one writer thread; the failures (their files removed)."""
        failed: list[str] = []
        for message, owner in self._owner.items():
            writer = self._writers.get(message)
            if owner != pool or writer is None:
                continue
            try:
                writer.close()
            except (OSError, pa.ArrowException) as err:
                failed.append(f"{message}: {err}")
                self._remove(message)
        return failed

    def abort(self) -> None:
        """Give up after an error: every table is unfinished, none is left behind."""
        for future in self._pending:
            future.cancel()
        for pool in self._pools:
            pool.shutdown(wait=True)
        for message, writer in self._writers.items():
            with contextlib.suppress(Exception):
                writer.close()
            self._remove(message)

    def _remove(self, message: str) -> None:
        path = table_path(self._out, message, self._part, self._kind)
        with contextlib.suppress(OSError):
            path.unlink()
        with contextlib.suppress(OSError):
            path.parent.rmdir()  # only if it is empty: another part may be there


class _TableFile:
    """A message's open table file: its writer over a buffered stream.

    Buffered: the Parquet writer writes each page of each column with a call of its own (a
    system call each, unbuffered: a sixth of the writing time of a DBC of 146 messages). 32 KiB
    a file open (16 to 64 KiB gave the same gain): a DBC of 1,000 messages, 32 MB.
    """

    def __init__(self, path: Path, schema: pa.Schema, kind: Literal["csv", "parquet"]) -> None:
        self._sink = pa.BufferedOutputStream(pa.OSFile(str(path), "wb"), 1 << 15)
        try:
            self._writer: Any = (
                # Dictionary pages for the channel only: on signals they cost three times
                # the writing time for little space (snappy takes the repetition).
                pq.ParquetWriter(self._sink, schema, use_dictionary=["log", "channel"])
                if kind == "parquet"
                else pacsv.CSVWriter(self._sink, schema)
            )
        except BaseException:
            self._sink.close()
            raise

    def write_table(self, table: pa.Table) -> None:
        self._writer.write_table(table)

    def close(self) -> None:
        """The footer written and the file closed (both, whatever fails first)."""
        try:
            self._writer.close()
        finally:
            self._sink.close()


def dictionaries(batch: FrameBatch) -> tuple[pa.Array, pa.Array]:
    """The batch's channel names and its log's name as Arrow arrays.

    The dictionaries of the ``channel`` and ``log`` columns of every message's table of it.
    """
    return strings(batch.channels), strings([batch.log])


class ArrowTables:
    """Decoded frames as Arrow tables: the leading columns, then the signals, per message.

    The leading columns are made once for the whole batch, in the order of its messages'
    rows, and each message's table takes a slice of them (a table per message per batch: with
    a DBC of many messages, each call per table counted; this way a batch's tables take less
    than half the time).
    """

    def __init__(self) -> None:
        self._names: dict[tuple[str, ...], list[str]] = {}

    def __call__(self, batch: FrameBatch, decoded: list[Decoded]) -> list[pa.Table]:
        """A table per decoded message, in the order given."""
        if not decoded:
            return []
        rows = np.concatenate([d.rows for d in decoded])
        names, log = dictionaries(batch)
        t = batch.t[rows]
        codes = from_numpy(batch.channel[rows].astype(np.int32, copy=False))
        leading = [
            pa.DictionaryArray.from_arrays(from_numpy(np.zeros(len(rows), np.int32)), log),
            pa.DictionaryArray.from_arrays(codes, names),
            from_numpy(batch.arbitration_id[rows].astype(np.uint32, copy=False)),
            timestamps(t, None if batch.t_ns is None else batch.t_ns[rows]),
            from_numpy(t.astype(np.float64, copy=False)),
        ]
        tables = []
        start = 0
        for d in decoded:
            n = len(d.rows)
            arrays = [a.slice(start, n) for a in leading]
            start += n
            for name, column in d.columns.items():
                mask = d.present.get(name)
                arrays.append(_arrow(column, None if mask is None else ~mask))
            tables.append(pa.Table.from_arrays(arrays, names=self._columns(d)))
        return tables

    def _columns(self, d: Decoded) -> list[str]:
        """The names of a message's columns (the same batch after batch: made once)."""
        signals = tuple(d.columns)
        names = self._names.get(signals)
        if names is None:
            names = self._names[signals] = [*LEADING, *(column_name(n) for n in signals)]
        return names


def _arrow(column: np.ndarray[Any, Any], nulls: np.ndarray[Any, Any] | None) -> pa.Array:
    if column.dtype == object:
        values = column.tolist()
        if nulls is not None:
            values = [None if n else v for v, n in zip(values, nulls.tolist(), strict=True)]
        try:
            return pa.array(values)
        except (pa.ArrowException, OverflowError):  # an integer past 64 bits
            return pa.array([None if v is None else str(v) for v in values], pa.string())
    return from_numpy(column, nulls)


def from_numpy(
    values: np.ndarray[Any, Any],
    nulls: np.ndarray[Any, Any] | None = None,
    arrow_type: pa.DataType | None = None,
) -> pa.Array:
    """A numeric (or bool) column as an Arrow array over the same memory.

    Built from buffers: ``pa.array`` first asks whether its argument is a pandas object, and
    that imports pandas where it is installed (a quarter of a second of a short decode).
    """
    values = np.ascontiguousarray(values)
    kind = arrow_type if arrow_type is not None else _arrow_type(values.dtype)
    validity, null_count = None, 0
    if nulls is not None and nulls.any():
        validity = pa.py_buffer(np.packbits(~nulls, bitorder="little"))
        null_count = int(nulls.sum())
    bits = values.dtype == np.bool_
    data = pa.py_buffer(np.packbits(values, bitorder="little") if bits else values)
    return pa.Array.from_buffers(kind, len(values), [validity, data], null_count=null_count)


@functools.cache
def _arrow_type(dtype: np.dtype[Any]) -> pa.DataType:
    """The Arrow type of a numpy dtype (asked once per dtype: a column of every table)."""
    return pa.from_numpy_dtype(dtype)


def _large(text: bytes) -> pa.Scalar:
    """Literal text between the columns of a JSON line (of the columns' type)."""
    return pa.scalar(text, pa.large_binary())


def _binaries(items: list[bytes]) -> pa.Array:
    """Bytes values as an Arrow array (from buffers, as :func:`from_numpy`).

    64-bit offsets: the rows of a batch joined from them may pass 2 GB (many long-named
    signals a frame).
    """
    offsets = np.zeros(len(items) + 1, np.int64)
    np.cumsum([len(e) for e in items], out=offsets[1:])
    buffers = [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(items))]
    return pa.Array.from_buffers(pa.large_binary(), len(items), buffers)


def strings(items: list[str]) -> pa.Array:
    """Strings as an Arrow array (from buffers, as :func:`from_numpy`)."""
    encoded = [item.encode("utf-8", "surrogateescape") for item in items]
    offsets = np.zeros(len(encoded) + 1, np.int32)
    np.cumsum([len(e) for e in encoded], out=offsets[1:])
    buffers = [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))]
    return pa.Array.from_buffers(pa.string(), len(encoded), buffers)


COMMON_METADATA = "_common_metadata"


def write_common_metadata(
    out: Path, known: dict[Path, pa.Schema] | None = None, to: Path | None = None
) -> pa.Schema | None:
    """The dataset's schema, every table's columns and ``message``, as ``OUT/_common_metadata``.

    Engines that take a dataset's schema from its first file (pyarrow.dataset, pandas, Polars)
    read every message's signals with it; types that differ between messages are promoted
    (an integer signal and a float one of the same name: float). None when no table is there.
    ``known``: the schemas of the files just written or being written (the others are read from
    their footers); ``to``: where to write it (``OUT/_common_metadata`` unless given).
    """
    known = known or {}
    # The glob module, not Path.glob: it passes over a folder that goes away while it lists
    # (a writer thread removes an unfinished table's folder while this runs beside it).
    pattern = os.path.join(glob.escape(str(out)), "message=*", "*.parquet")
    paths = sorted({*map(Path, glob.glob(pattern)), *known})
    schemas = [known[p] if p in known else pq.read_schema(p) for p in paths]
    if not schemas:
        return None
    schema = pa.unify_schemas(schemas, promote_options="permissive")
    schema = schema.append(pa.field("message", pa.string())).remove_metadata()
    to = out / COMMON_METADATA if to is None else to
    try:
        pq.write_metadata(schema, to)
    except OSError as err:
        raise OutputError(f"{to}: cannot write: {err.strerror or err}") from err
    return schema


def writer(
    kind: Format, out: Path | None, part: str = "part-0", *, common_metadata: bool = True
) -> JsonlWriter | TableWriter:
    """The writer for a format (JSONL may go to stdout; tables need a directory).

    MCAP is :class:`vigateway.replay.mcap_out.McapWriter`'s (it takes the DBC, for its schemas).
    """
    if kind == "jsonl":
        return JsonlWriter(out)
    if kind == "mcap":
        raise OutputError("--format mcap writes one file with its DBC: McapWriter")
    if out is None:
        raise OutputError(f"--format {kind} writes a directory: give --out DIR")
    return TableWriter(out, kind, part, common_metadata=common_metadata)
