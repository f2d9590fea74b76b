"""Many logs: folders and globs, ``--jobs``, and ``decode_log`` mapped by Dask over a fleet."""

from __future__ import annotations

import gzip
import subprocess
import sys
import tempfile
from pathlib import Path

import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vigateway.cli import main
from vigateway.replay import decode_log
from vigateway.replay.candump import LogError, read_candump
from vigateway.replay.columns import BadLine
from vigateway.replay.fleet import _Joined, cut_logs, decode_fleet, expand_logs, tasks_of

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
    lines = [err.index(f"{log}: ") for log in fleet]  # a line per log, then the summary
    assert lines == sorted(lines)  # in log order
    parts = sorted(p.name for p in (two / "message=VEH_Odometry").iterdir())
    assert parts == [f"part-{k:05d}.parquet" for k in range(4)]
    assert _read(one).equals(_read(two))


def test_jsonl_in_processes_is_the_one_process_stream(fleet: list[Path], tmp_path: Path) -> None:
    base = ["replay", "decode", *map(str, fleet), "--dbc", str(DBC), "--no-progress"]
    one, two = tmp_path / "one.jsonl", tmp_path / "two.jsonl"
    assert main([*base, "--out", str(one), "--jobs", "1"]) == 0
    assert main([*base, "--out", str(two), "--jobs", "2"]) == 0
    assert two.read_bytes() == one.read_bytes()  # in log order, byte for byte
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fleet", "one.jsonl", "two.jsonl"]
    # To stdout (a pipe), as a user redirects it.
    piped = subprocess.run(
        [sys.executable, "-m", "vigateway", *base, "--jobs", "2"],
        capture_output=True,
        check=True,
    )
    assert piped.stdout == one.read_bytes()


def _long_log(path: Path, lines: int, broken: int | None = None) -> None:
    """A candump log of ``lines`` odometry frames (one of them ``broken``)."""
    text = [
        f"({1733000000 + k / 1000:.6f}) vcan0 200#{k % 65536:04X}000000000000" for k in range(lines)
    ]
    if broken is not None:
        text[broken - 1] = "not a frame"
    path.write_text("\n".join(text) + "\n")


@given(st.lists(st.integers(0, 3000), max_size=6))
@settings(max_examples=60)
def test_spans_read_every_line_once_bad_ones_numbered_as_in_the_file(cuts: list[int]) -> None:
    with tempfile.TemporaryDirectory() as name:
        log = Path(name) / "x.log"
        text = "".join(f"(1.{k:06d}) can0 123#{k % 256:02X}\n" for k in range(100))
        log.write_text(text.replace("(1.000042) can0 123#2A", "broken"))
        edges = sorted({0, *(c % (len(text) + 5) for c in cuts)})
        spans = [(a, b) for a, b in zip(edges, [*edges[1:], None], strict=True)]
        stamps: list[int] = []
        bad: list[BadLine] = []
        for span in spans:
            batches = read_candump(log, on_bad=bad.append, span=span)
            stamps += [round((t - 1) * 1e6) for b in batches for t in b.t.tolist()]
        assert stamps == [k for k in range(100) if k != 42]  # every frame once, in order
        assert [b.line for b in bad] == [43]  # its line in the whole file


def test_a_long_log_is_cut_into_spans_for_the_jobs(tmp_path: Path) -> None:
    log, gz, other = tmp_path / "a.log", tmp_path / "b.log.gz", tmp_path / "c.log"
    _long_log(log, 2000)
    gz.write_bytes(gzip.compress(log.read_bytes()))
    other.write_text("not a candump log\n" * 2000)
    size = log.stat().st_size
    assert cut_logs([log], 2, least=1000) == [(0, (0, size // 2)), (0, (size // 2, None))]
    assert cut_logs([log], 1, least=1000) == [(0, (0, None))]
    assert cut_logs([log], 2, least=size) == [(0, (0, None))]  # a span is at least that long
    assert cut_logs([gz, other], 4, least=100) == [(0, (0, None)), (1, (0, None))]
    assert cut_logs([log, log], 2, least=1000) == [(0, (0, None)), (1, (0, None))]
    # A table task keeps more than a core busy (its writers): a span per two processes.
    assert tasks_of([log], 2, "jsonl", least=1000) == cut_logs([log], 2, least=1000)
    assert tasks_of([log], 2, "parquet", least=1000) == [(0, (0, None))]
    assert tasks_of([log], 4, "parquet", least=1000) == cut_logs([log], 2, least=1000)


@pytest.mark.parametrize("kind", ["parquet", "jsonl"])
def test_spans_of_a_log_decode_as_the_whole_log(kind: str, tmp_path: Path) -> None:
    log = tmp_path / "long.log"
    _long_log(log, 3000, broken=2500)
    results = {}
    jobs = {"jsonl": 3, "parquet": 6}  # three spans: tables take a span per two processes
    for name, span_bytes in (("whole", 1 << 30), ("spans", 20_000)):
        out = tmp_path / (name if kind == "parquet" else f"{name}.jsonl")
        results[name] = decode_fleet(
            [log], str(DBC), out, kind, jobs=jobs[kind], span_bytes=span_bytes, progress=False
        )
    whole, spans = results["whole"][0], results["spans"][0]
    assert (spans.counts, spans.per_message, spans.bad) == (whole.counts, whole.per_message, 1)
    if kind == "jsonl":
        assert (tmp_path / "spans.jsonl").read_bytes() == (tmp_path / "whole.jsonl").read_bytes()
        return
    parts = sorted(p.name for p in (tmp_path / "spans" / "message=VEH_Odometry").iterdir())
    assert parts == [f"part-{k:05d}.parquet" for k in range(3)]
    assert _read(tmp_path / "spans").equals(_read(tmp_path / "whole"))


def test_a_bad_line_in_a_later_span_is_named_by_its_line(tmp_path: Path) -> None:
    log = tmp_path / "long.log"
    _long_log(log, 3000, broken=2500)
    with pytest.raises(LogError, match=rf"{log}:2500: not a candump line"):
        decode_fleet(
            [log], str(DBC), tmp_path / "out", "parquet", jobs=4, span_bytes=20_000,
            strict=True, progress=False,
        )  # fmt: skip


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


def test_jsonl_parts_are_appended_in_task_order_whatever_order_they_end(tmp_path: Path) -> None:
    out = tmp_path / "out.jsonl"
    with _Joined(out) as joined:
        for k in range(3):
            joined.part(k).write_bytes(b"%d\n" % k)
        joined.done(2)
        joined.done(1)
        joined._file.flush()
        assert out.read_bytes() == b""  # the first part is not done: nothing can go out yet
        joined.done(0)
        parts = joined.part(0).parent
        assert sorted(parts.iterdir()) == []  # each removed once appended
    assert out.read_bytes() == b"0\n1\n2\n"
    assert not parts.exists()


def _fleet_with_a_damaged_log(tmp_path: Path) -> list[Path]:
    """Three logs, the second a .gz cut at two thirds (the first longer: it ends later)."""
    first, second, third = tmp_path / "a.log", tmp_path / "b.log", tmp_path / "c.log"
    vehicle_log(first, 6.0, speed=3.0)
    vehicle_log(second, 2.0, speed=6.0)
    vehicle_log(third, 1.0, speed=9.0)
    packed = tmp_path / "b.log.gz"
    data = gzip.compress(second.read_bytes())
    packed.write_bytes(data[: len(data) * 2 // 3])
    second.unlink()
    return [first, packed, third]


@pytest.mark.parametrize("kind", ["jsonl", "parquet"])
def test_a_damaged_log_in_processes_ends_the_run_as_in_one_process(
    kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The logs before it whole, its frames before the damage, none after; then the error."""
    logs = _fleet_with_a_damaged_log(tmp_path)
    base = ["replay", "decode", *map(str, logs), "--dbc", str(DBC), "--no-progress"]
    base += ["--format", kind]
    outs = {jobs: tmp_path / f"out{jobs}" for jobs in ("1", "2")}
    errors = {}
    for jobs, out in outs.items():
        assert main([*base, "--out", str(out), "--jobs", jobs]) == 2
        errors[jobs] = capsys.readouterr().err
    assert errors["2"].splitlines()[-1] == errors["1"].splitlines()[-1]
    assert f"{logs[0]}: " in errors["2"]  # its line: it is in the output
    assert f"{logs[2]}: " not in errors["2"]  # none: it is not
    assert "b.log.gz: cannot read past line" in errors["1"].splitlines()[-1]
    if kind == "jsonl":
        assert outs["2"].read_bytes() == outs["1"].read_bytes()
        lines = outs["1"].read_bytes()
        assert b'"VelocityMps":3.0' in lines  # the first log (each drives at its own speed)
        assert b'"VelocityMps":6.0' in lines  # the damaged one, up to the damage
        assert b'"VelocityMps":9.0' not in lines  # the log after it
        return
    one, two = _read(outs["1"]), _read(outs["2"])
    assert sorted(set(one.column("log").to_pylist())) == [str(logs[0]), str(logs[1])]
    assert two.equals(one)
    assert not [p.name for p in outs["2"].rglob(".*")]


def test_a_bad_line_in_a_later_span_keeps_the_spans_before_it(tmp_path: Path) -> None:
    """The spans before the bad line's whole, none after it; the dataset's schema written."""
    log = tmp_path / "long.log"
    _long_log(log, 3000, broken=2500)
    out = tmp_path / "spans"
    with pytest.raises(LogError, match=rf"{log}:2500: not a candump line"):
        decode_fleet(
            [log], str(DBC), out, "parquet", jobs=4, span_bytes=20_000, strict=True,
            progress=False,
        )  # fmt: skip
    t = _read(out).column("t").to_pylist()
    assert t == [1733000000 + k / 1000 for k in range(len(t))]  # the first lines, every one
    assert 1000 < len(t) < 2499
