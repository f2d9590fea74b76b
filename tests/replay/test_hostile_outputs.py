"""Replay outputs that cannot be written, and logs damaged midway: nothing lost, one line.

The hostile-input list's items 10 (the output is the input), 11 (disk full) and 14 (a
truncated ``.gz``).
"""

from __future__ import annotations

import gzip
import json
import resource
import signal
import subprocess
import sys
import threading
from pathlib import Path

import cantools
import pyarrow.parquet as pq
import pytest

from tests.platforms.rig import ROOT
from vigateway.cli import main
from vigateway.replay import output
from vigateway.replay.candump import read_candump
from vigateway.replay.decode_run import decode_logs
from vigateway.replay.output import OutputError

from .logs import vehicle_log

DBC = ROOT / "dbc" / "vigateway_dbw.dbc"


@pytest.mark.parametrize("command", ["decode", "vi"])
def test_the_output_cannot_be_the_input(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "drive.log"
    lines = vehicle_log(log, 0.5)
    before = log.read_bytes()
    args = ["replay", command, str(log), "--out", str(log)]
    args += ["--dbc", str(DBC)] if command == "decode" else ["--config", "configs/sim.toml"]
    assert main(args) == 2
    assert "--out is one of the logs being read" in capsys.readouterr().err
    assert log.read_bytes() == before
    assert len(lines) > 10


def test_stdout_on_a_full_disk_is_one_line(tmp_path: Path) -> None:
    log = tmp_path / "drive.log"
    vehicle_log(log, 1.0)
    with Path("/dev/full").open("wb") as full:
        proc = subprocess.run(
            [sys.executable, "-m", "vigateway", "replay", "decode", str(log), "--dbc", str(DBC)],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
            check=False,
        )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert lines[-1] == "error: stdout: cannot write: No space left on device"
    assert "Traceback" not in proc.stderr
    assert "Exception ignored" not in proc.stderr


@pytest.mark.parametrize("out", ["/dev/full", "stdout"])
def test_the_vi_view_on_a_full_disk_is_one_line(tmp_path: Path, out: str) -> None:
    # replay vi --out /dev/full once ended in an OSError traceback from the sink's close.
    log = tmp_path / "drive.log"
    vehicle_log(log, 1.0)
    command = [sys.executable, "-m", "vigateway", "replay", "vi", str(log)]
    command += ["--config", "configs/sim.toml", "--no-progress"]
    with Path("/dev/full").open("wb") as full:
        proc = subprocess.run(
            command + (["--out", out] if out != "stdout" else []),
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
            check=False,
            cwd=ROOT,
        )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == (
        f"error: {out}: cannot write: No space left on device"
    )
    assert "Traceback" not in proc.stderr
    assert "Exception ignored" not in proc.stderr


def _small_files() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (8_000, 8_000))


def test_parquet_that_cannot_be_finished_is_not_left_behind(tmp_path: Path) -> None:
    log = tmp_path / "drive.log"
    vehicle_log(log, 60.0)  # a file larger than the limit the writer gets
    out = tmp_path / "tables"
    proc = subprocess.run(
        [
            *(sys.executable, "-m", "vigateway", "replay", "decode", str(log), "--dbc", str(DBC)),
            *("--out", str(out), "--format", "parquet", "--no-progress"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        preexec_fn=_small_files,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("error: ")
    assert "cannot write" in proc.stderr
    assert "Traceback" not in proc.stderr
    for table in out.rglob("*.parquet"):  # whatever is left is a whole Parquet file
        pq.read_table(table)
    # No schema of the dataset for tables that are not there, and nothing staged left.
    assert not (out / "_common_metadata").exists()
    assert not [p.name for p in out.rglob(".*")]


def test_a_truncated_gz_keeps_the_frames_before_the_damage(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "drive.log"
    lines = vehicle_log(log, 2.0)
    packed = tmp_path / "drive.log.gz"
    data = gzip.compress(log.read_bytes())
    packed.write_bytes(data[: len(data) * 2 // 3])
    out = tmp_path / "out.jsonl"
    assert main(["replay", "decode", str(packed), "--dbc", str(DBC), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "drive.log.gz: cannot read past line" in err
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(rows) > len(lines) // 3
    assert len(rows) < len(lines)


def test_a_table_that_fails_in_the_last_flush_leaves_no_unfinished_table(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A table whose file cannot be made, found out only when the run ends: the tables of the
    other messages, open in the other writer thread, are removed too, and no thread is left."""
    log = tmp_path / "drive.log"
    vehicle_log(log, 8.0)
    # Two chunks, each written as it comes (two writer threads: two tasks each); the close
    # waits for the first chunk's tasks before it hands out the rest, and hears of the failure.
    monkeypatch.setattr(output, "_FLUSH_ROWS", 1)
    chunk = log.stat().st_size // 2 + 1
    out = tmp_path / "tables"
    blocked = out / "message=VEH_Odometry" / "part-0.parquet"
    blocked.mkdir(parents=True)  # a folder where the table's file goes: it cannot be opened
    frames = read_candump(log, chunk_bytes=chunk)
    before = set(threading.enumerate())
    with pytest.raises(OutputError, match=r"VEH_Odometry.*cannot write"):
        decode_logs(frames, cantools.database.load_file(DBC), "parquet", out)
    assert [p for p in out.rglob("*.parquet") if p.is_file()] == []
    assert not [p.name for p in out.rglob("*metadata*")]
    assert not [t.name for t in set(threading.enumerate()) - before]  # the writers ended
