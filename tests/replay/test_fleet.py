"""Many logs: folders and globs, ``--jobs``, and ``decode_log`` mapped by Dask over a fleet."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from vigateway.cli import main
from vigateway.replay import decode_log
from vigateway.replay.candump import LogError
from vigateway.replay.fleet import expand_logs

from .logs import vehicle_log

ROOT = Path(__file__).resolve().parents[2]
DBC = ROOT / "dbc" / "vigateway_dbw.dbc"
KEY = ["log", "t", "frame_id"]


@pytest.fixture
def fleet(tmp_path: Path) -> list[Path]:
    """Four vehicles' logs in a folder tree (and a file there that is not a log)."""
    logs = []
    for k, speed in enumerate((2.0, 4.5, 9.0, 13.0)):
        folder = tmp_path / "fleet" / f"car{k % 2}"
        folder.mkdir(parents=True, exist_ok=True)
        log = folder / f"drive{k}.log"
        vehicle_log(log, 0.5 + k * 0.25, speed=speed)
        logs.append(log)
    (tmp_path / "fleet" / "README.md").write_text("not a log\n")
    return sorted(logs)


def _sorted(table: pa.Table) -> pa.Table:
    """In (log, t, frame_id) order, the dictionary columns as plain strings."""
    for name in ("log", "channel"):
        i = table.schema.get_field_index(name)
        table = table.set_column(i, name, table.column(name).cast(pa.string()))
    return table.sort_by([(k, "ascending") for k in KEY])


def _read(out: Path) -> pa.Table:
    schema = pq.read_schema(out / "_common_metadata")
    return _sorted(ds.dataset(out, schema=schema, format="parquet", partitioning="hive").to_table())


def test_folders_and_globs_name_the_logs(fleet: list[Path], tmp_path: Path) -> None:
    root = tmp_path / "fleet"
    by_name = {p.name: p for p in fleet}
    assert expand_logs([str(root)]) == fleet  # recursively, sorted, not the README
    assert expand_logs([str(root / "*" / "drive[02].log")]) == [
        by_name["drive0.log"],
        by_name["drive2.log"],
    ]
    first = by_name["drive3.log"]
    assert expand_logs([str(first), str(root)]) == [first, *(p for p in fleet if p != first)]
    with pytest.raises(LogError, match="no file matches"):
        expand_logs([str(root / "*.blf")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(LogError, match="no logs in this folder"):
        expand_logs([str(tmp_path / "empty")])


def test_jobs_make_the_same_dataset_as_one_process(
    fleet: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    one, two = tmp_path / "one", tmp_path / "two"
    base = ["replay", "decode", str(tmp_path / "fleet"), "--dbc", str(DBC), "--no-progress"]
    assert main([*base, "--out", str(one), "--jobs", "1"]) == 0
    capsys.readouterr()
    assert main([*base, "--out", str(two), "--jobs", "2"]) == 0
    err = capsys.readouterr().err
    for log in fleet:  # a line per log, then the summary over all
        assert f"{log}: " in err
    parts = sorted(p.name for p in (two / "message=VEH_Odometry").iterdir())
    assert parts == [f"part-{k:05d}.parquet" for k in range(4)]
    assert _read(one).equals(_read(two))


def test_jsonl_is_one_process(fleet: list[Path], capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["replay", "decode", *map(str, fleet), "--dbc", str(DBC), "--jobs", "2"]
    assert main(argv) == 2
    assert "--jobs: JSONL is written in log order, by one process" in capsys.readouterr().err


def test_decode_log_is_one_table_in_log_order(fleet: list[Path], tmp_path: Path) -> None:
    table = decode_log(fleet[0], DBC)
    assert table.column_names[:6] == ["log", "channel", "frame_id", "timestamp", "t", "message"]
    t = table.column("t").to_pylist()
    assert t == sorted(t)
    out = tmp_path / "out"
    assert main(["replay", "decode", str(fleet[0]), "--dbc", str(DBC), "--out", str(out)]) == 0
    assert _read(out).num_rows == table.num_rows


def test_dask_maps_decode_log_over_the_fleet_as_jobs_do(fleet: list[Path], tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "jobs"
    argv = ["replay", "decode", *map(str, fleet), "--dbc", str(DBC), "--out", str(out)]
    assert main([*argv, "--jobs", "2", "--no-progress"]) == 0
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        futures = client.map(decode_log, [str(p) for p in fleet], dbc=str(DBC))
        tables = client.gather(futures)
    mapped = _sorted(pa.concat_tables(tables, promote_options="permissive"))
    jobs = _read(out)
    assert mapped.num_rows == jobs.num_rows
    for name in ("log", "frame_id", "t", "timestamp", "message", "VelocityMps"):
        assert mapped.column(name).to_pylist() == jobs.column(name).to_pylist(), name
