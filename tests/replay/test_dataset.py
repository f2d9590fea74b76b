"""``replay decode --format parquet``: one dataset that every engine reads as one table.

Hive-partitioned by message (``message=NAME/part-K.parquet``), each table with ``log``,
``channel``, ``frame_id``, ``timestamp`` and ``t`` before its signals. DuckDB, pyarrow.dataset,
pandas and Polars each read the folder; per-message counts and a signal's range equal what
python-can's reader and cantools' ``decode_message`` give for the same logs.
"""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path
from typing import Any

import can
import cantools
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from vigateway.cli import main
from vigateway.replay.output import write_common_metadata

from .logs import REALDATA, vehicle_log

ROOT = Path(__file__).resolve().parents[2]
DBC = ROOT / "dbc" / "vigateway_dbw.dbc"
HONDA_LOG = REALDATA / "candump_real" / "honda_civic_typeR_2019__turnonanddrive.log"
HONDA_DBC = (
    REALDATA
    / "opendbc"
    / "cantools_patched"
    / "honda_civic_hatchback_ex_2017_can_generated.patched.dbc"
)


def _cantools(logs: list[Path], dbc: Path, signal: str) -> tuple[Counter[str], float, float]:
    """Per-message counts and the range of ``signal``, the naive way."""
    db = cantools.database.load_file(str(dbc), strict=False)
    counts: Counter[str] = Counter()
    values: list[float] = []
    for log in logs:
        for frame in can.LogReader(str(log)):
            if frame.is_error_frame or frame.is_remote_frame:
                continue
            try:
                message = db.get_message_by_frame_id(frame.arbitration_id)
                decoded = db.decode_message(frame.arbitration_id, frame.data, decode_choices=False)
            except (KeyError, cantools.database.DecodeError, ValueError):
                continue
            counts[message.name] += 1
            if signal in decoded:
                values.append(float(decoded[signal]))  # type: ignore[arg-type]
    return counts, min(values), max(values)


@pytest.fixture(params=["reference", "honda"])
def dataset(request: pytest.FixtureRequest, tmp_path: Path) -> tuple[Path, list[Path], Path, str]:
    """A dataset of two logs: its folder, the logs, the DBC, and a signal to compare."""
    if request.param == "honda":
        if not (HONDA_LOG.exists() and HONDA_DBC.exists()):
            pytest.skip("the shared real data (a Honda log and opendbc's DBC) is absent")
        second = tmp_path / "again.log"
        second.write_bytes(HONDA_LOG.read_bytes())
        logs, dbc, signal = [HONDA_LOG, second], HONDA_DBC, "XMISSION_SPEED"
    else:
        logs = [tmp_path / "slow.log", tmp_path / "fast.log"]
        vehicle_log(logs[0], 1.0, speed=3.0)
        vehicle_log(logs[1], 2.0, speed=12.5)
        dbc, signal = DBC, "VelocityMps"
    out = tmp_path / "dataset"
    argv = ["replay", "decode", *map(str, logs), "--dbc", str(dbc), "--out", str(out)]
    assert main([*argv, "--no-progress"]) == 0
    return out, logs, dbc, signal


def _sql(duckdb: Any, query: str) -> list[tuple[Any, ...]]:
    return list(duckdb.sql(query).fetchall())


def test_duckdb_reads_the_dataset_as_one_table(dataset: tuple[Path, list[Path], Path, str]) -> None:
    duckdb = pytest.importorskip("duckdb")
    out, logs, dbc, signal = dataset
    counts, low, high = _cantools(logs, dbc, signal)
    files = f"{out.as_posix()}/**/*.parquet"
    read = f"read_parquet('{files}', hive_partitioning = true, union_by_name = true)"
    rows = _sql(duckdb, f"SELECT message, count(*) FROM {read} GROUP BY message")  # noqa: S608
    assert dict(rows) == counts
    (got,) = _sql(duckdb, f"SELECT min({signal}), max({signal}) FROM {read}")  # noqa: S608
    assert got == pytest.approx((low, high))
    per_log = _sql(duckdb, f"SELECT log, count(*) FROM {read} GROUP BY log")  # noqa: S608
    assert {log for log, _ in per_log} == {str(p) for p in logs}
    leading = "SELECT log, channel, frame_id, timestamp, t"
    kinds = {row[0]: row[1] for row in _sql(duckdb, f"DESCRIBE {leading} FROM {read}")}
    assert kinds == {
        "log": "VARCHAR",
        "channel": "VARCHAR",
        "frame_id": "UINTEGER",
        "timestamp": "TIMESTAMPTZ_NS",  # nanoseconds, UTC
        "t": "DOUBLE",
    }


def test_pyarrow_pandas_and_polars_read_it_with_its_schema(
    dataset: tuple[Path, list[Path], Path, str],
) -> None:
    import pyarrow.dataset as ds  # noqa: PLC0415

    out, logs, dbc, signal = dataset
    counts, low, high = _cantools(logs, dbc, signal)
    schema = pq.read_schema(out / "_common_metadata")  # every table's columns, and message
    table = ds.dataset(out, schema=schema, format="parquet", partitioning="hive").to_table()
    assert Counter(table.column("message").to_pylist()) == counts
    values = [v for v in table.column(signal).to_pylist() if v is not None]
    assert (min(values), max(values)) == pytest.approx((low, high))

    pandas = pytest.importorskip("pandas")
    frame = pandas.read_parquet(out, schema=schema)
    assert Counter(frame["message"].astype(str)) == counts
    assert (frame[signal].min(), frame[signal].max()) == pytest.approx((low, high))

    polars = pytest.importorskip("polars")
    lazy = polars.scan_parquet(
        f"{out.as_posix()}/**/*.parquet",
        hive_partitioning=True,
        schema=polars.from_arrow(
            schema.remove(schema.get_field_index("message")).empty_table()
        ).schema,
        missing_columns="insert",
    )
    by_message = lazy.group_by("message").len().collect()
    assert dict(zip(by_message["message"], by_message["len"], strict=True)) == counts
    stats = lazy.select(polars.col(signal).min().alias("lo"), polars.col(signal).max().alias("hi"))
    assert stats.collect().row(0) == pytest.approx((low, high))


def test_a_folder_that_holds_a_dataset_is_not_written_over(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "car.log"
    vehicle_log(log, 0.5)
    out = tmp_path / "dataset"
    argv = ["replay", "decode", str(log), "--dbc", str(DBC), "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    before = sorted(str(p) for p in out.rglob("*"))
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {out}: holds a dataset already (_common_metadata, message=")
    assert sorted(str(p) for p in out.rglob("*")) == before


def test_timestamps_of_doubles_outside_the_nanosecond_range_are_null() -> None:
    import numpy as np  # noqa: PLC0415

    from vigateway.replay.output import timestamps  # noqa: PLC0415

    got = timestamps(np.array([1.5, np.nan, 1e300, -1e12, -np.inf]), None)
    assert got.null_count == 4
    assert got.cast("int64").to_pylist() == [1_500_000_000, None, None, None, None]


def test_the_dataset_schema_passes_over_a_table_folder_removed_while_it_lists(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The schema is written beside the writer threads, which remove an unfinished table's
    folder: one that goes away between the listing of the dataset and its own is skipped."""
    kept = tmp_path / "message=Kept" / "part-0.parquet"
    kept.parent.mkdir()
    pq.write_table(pa.table({"t": [1.0], "speed": [2.0]}), kept)
    gone = tmp_path / "message=Gone"
    gone.mkdir()
    (gone / "part-0.parquet").write_bytes(b"")  # a table being written: no footer yet
    scandir = os.scandir

    def racing(path: Any = ".") -> Any:
        if str(path) == str(gone):
            (gone / "part-0.parquet").unlink()
            gone.rmdir()  # as a writer thread's failure does
        return scandir(path)

    monkeypatch.setattr(os, "scandir", racing)
    schema = write_common_metadata(tmp_path)
    assert schema is not None
    assert schema.names == ["t", "speed", "message"]
