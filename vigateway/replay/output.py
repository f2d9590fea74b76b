"""Decoded frames out: JSONL, CSV and Parquet.

JSONL is one object per frame, in log order; CSV and Parquet are one table per message, under a
directory (a dataset DuckDB, pandas or Spark read as it is).

Column types follow the values cantools gives: integers as int64 (uint64 for unsigned 64-bit
raw values), scaled values as float64; a signal that multiplexing leaves out of a frame is null
there (and absent from that frame's JSON object). NaN (a float signal's bits) is null in JSON.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, BinaryIO, Literal

import msgspec
import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from vigateway.errors import OutputError
from vigateway.replay.decoder import Decoded
from vigateway.replay.frames import FrameBatch

Format = Literal["jsonl", "csv", "parquet"]
_FLUSH_ROWS = 300000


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

    def write(self, batch: FrameBatch, decoded: list[Decoded]) -> None:
        """The frames of one batch."""
        records: list[tuple[int, dict[str, Any]]] = []
        channels = batch.channels
        for d in decoded:
            t = batch.t[d.rows].tolist()
            ch = batch.channel[d.rows].tolist()
            fid = batch.arbitration_id[d.rows].tolist()
            names = list(d.columns)
            values = [d.columns[n].tolist() for n in names]
            masks = [d.present[n].tolist() if n in d.present else None for n in names]
            plain = all(m is None for m in masks)
            for k, row in enumerate(d.rows.tolist()):
                if plain:
                    signals = {n: v[k] for n, v in zip(names, values, strict=True)}
                else:
                    signals = {
                        n: v[k]
                        for n, v, m in zip(names, values, masks, strict=True)
                        if m is None or m[k]
                    }
                records.append(
                    (
                        row,
                        {
                            "t": t[k],
                            "channel": channels[ch[k]],
                            "id": fid[k],
                            "message": d.message,
                            "signals": signals,
                        },
                    )
                )
        records.sort(key=lambda r: r[0])
        encode = self._encoder.encode
        try:
            self._file.write(b"".join(encode(r[1]) + b"\n" for r in records))
        except OSError as err:
            raise OutputError(f"{self._name}: cannot write: {err.strerror or err}") from err

    def close(self) -> None:
        """Flush (and close a file); a failure is an OutputError."""
        try:
            self._file.flush()
            if self._own:
                self._file.close()
        except OSError as err:
            self.abort()
            raise OutputError(f"{self._name}: cannot write: {err.strerror or err}") from err

    def abort(self) -> None:
        """Give up after an error: close quietly (and leave stdout harmless for the exit)."""
        with contextlib.suppress(OSError):
            self._file.flush()
        if self._own:
            with contextlib.suppress(OSError):
                self._file.close()
        else:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._file.fileno())
            os.close(devnull)


class TableWriter:
    """One table per message: ``OUT/<message>.parquet`` or ``OUT/<message>.csv``."""

    def __init__(self, out: Path, kind: Literal["csv", "parquet"]) -> None:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutputError(f"{out}: cannot create: {err.strerror or err}") from err
        self._out = out
        self._kind = kind
        self._writers: dict[str, Any] = {}
        self._schemas: dict[str, pa.Schema] = {}
        # Files are written in a thread (pyarrow lets go of the GIL) while the next chunk is
        # parsed and decoded; at most a few batches wait, so memory stays bounded.
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="replay-write")
        self._pending: deque[Future[None]] = deque()
        # Tables wait until some 300,000 rows are buffered, then go out together, written in the
        # writer thread: fewer row groups (their metadata stays in memory until the file closes).
        self._buffered: dict[str, list[pa.Table]] = {}
        self._buffered_rows = 0

    def write(self, batch: FrameBatch, decoded: list[Decoded]) -> None:
        """The frames of one batch, appended to each message's table."""
        names = pa.array(batch.channels, pa.string())
        for d in decoded:
            codes = pa.array(batch.channel[d.rows], pa.int32())
            channel = pa.DictionaryArray.from_arrays(codes, names)
            arrays = [pa.array(batch.t[d.rows], pa.float64()), channel]
            fields = [pa.field("timestamp", pa.float64()), pa.field("channel", channel.type)]
            for name, column in d.columns.items():
                mask = d.present.get(name)
                array = _arrow(column, None if mask is None else ~mask)
                arrays.append(array)
                fields.append(pa.field(name, array.type))
            table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
            self._buffered.setdefault(d.message, []).append(table)
            self._buffered_rows += len(d.rows)
        if self._buffered_rows >= _FLUSH_ROWS:
            self._flush()

    def _flush(self) -> None:
        while len(self._pending) > 1:
            self._pending.popleft().result()
        tables, self._buffered, self._buffered_rows = self._buffered, {}, 0
        self._pending.append(self._pool.submit(self._append_all, tables))

    def _append_all(self, tables: dict[str, list[pa.Table]]) -> None:
        for message, parts in tables.items():
            schema = self._schemas.get(message, parts[0].schema)
            same = [p if p.schema == schema else p.cast(schema) for p in parts]
            self._append(message, pa.concat_tables(same))

    def _append(self, message: str, table: pa.Table) -> None:
        schema = self._schemas.get(message)
        if schema is None:
            schema = self._schemas[message] = table.schema
            path = self._out / f"{_safe(message)}.{self._kind}"
            try:
                self._writers[message] = (
                    # Dictionary pages for the channel only: on signals they cost three times
                    # the writing time for little space (snappy takes the repetition).
                    pq.ParquetWriter(path, schema, use_dictionary=["channel"])
                    if self._kind == "parquet"
                    else pacsv.CSVWriter(path, schema)
                )
            except (OSError, pa.ArrowException) as err:
                raise OutputError(f"{path}: cannot write: {err}") from err
        elif table.schema != schema:
            table = table.cast(schema)  # a column typed by its first batch (ints stay ints)
        try:
            self._writers[message].write_table(table)
        except (OSError, pa.ArrowException) as err:
            path = self._out / f"{_safe(message)}.{self._kind}"
            raise OutputError(f"{path}: cannot write: {err}") from err

    def close(self) -> None:
        """Finish every table; a failure is an OutputError, and no unfinished file is left."""
        self._flush()
        try:
            while self._pending:
                self._pending.popleft().result()
        except BaseException:
            self.abort()
            raise
        self._pool.shutdown()
        failed: list[str] = []
        for message, writer in self._writers.items():
            try:
                writer.close()
            except (OSError, pa.ArrowException) as err:
                failed.append(f"{message}: {err}")
                self._remove(message)
        if failed:
            msg = f"{self._out}: cannot write: {failed[0]} (unfinished tables removed)"
            raise OutputError(msg)

    def abort(self) -> None:
        """Give up after an error: every table is unfinished, none is left behind."""
        for future in self._pending:
            future.cancel()
        self._pool.shutdown(wait=True)
        for message, writer in self._writers.items():
            with contextlib.suppress(Exception):
                writer.close()
            self._remove(message)

    def _remove(self, message: str) -> None:
        with contextlib.suppress(OSError):
            (self._out / f"{_safe(message)}.{self._kind}").unlink()


def _arrow(column: np.ndarray[Any, Any], nulls: np.ndarray[Any, Any] | None) -> pa.Array:
    if column.dtype == object:
        values = column.tolist()
        if nulls is not None:
            values = [None if n else v for v, n in zip(values, nulls.tolist(), strict=True)]
        try:
            return pa.array(values)
        except (pa.ArrowException, OverflowError):  # an integer past 64 bits
            return pa.array([None if v is None else str(v) for v in values], pa.string())
    return pa.array(column, mask=nulls)


def writer(kind: Format, out: Path | None) -> JsonlWriter | TableWriter:
    """The writer for a format (JSONL may go to stdout; tables need a directory)."""
    if kind == "jsonl":
        return JsonlWriter(out)
    if out is None:
        raise OutputError(f"--format {kind} writes a directory: give --out DIR")
    return TableWriter(out, kind)
