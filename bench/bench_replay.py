"""Replay figures: decode throughput against the naive pipeline, memory, playback timing.

    .venv/bin/python bench/bench_replay.py [--frames N] [--big N]

1. frames/s of ``replay decode`` to Parquet, JSONL and MCAP, and of the naive pipeline (python-can
   ``LogReader`` + cantools ``decode_message(decode_choices=False)``, rows collected per message
   and written with pyarrow / one JSON line per frame), on the same generated candump log, in the
   same run; and on the real logs of ``../shared/realdata`` where present;
2. peak RSS of ``vigateway replay decode`` (a process each) for N and 10 N frames;
3. ``replay play`` onto a virtual bus at 2,000 frames/s: lateness of each frame against its
   recorded time.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vigateway.replay.candump import read_candump
from vigateway.replay.decode_run import decode_logs
from vigateway.replay.player import frames_of, play

ROOT = Path(__file__).resolve().parents[1]
REALDATA = ROOT.parent / "shared" / "realdata"
HYUNDAI = REALDATA / "opendbc" / "cantools_patched" / "hyundai_can_generated.patched.dbc"
REFERENCE = ROOT / "dbc" / "vigateway_dbw.dbc"


def generate(path: Path, db: cantools.database.can.Database, frames: int, rate_hz: float) -> None:
    """A candump -L log of random frames of the DBC's messages (at most 8 bytes)."""
    rng = np.random.default_rng(1)
    messages = [m for m in db.messages if m.length <= 8 and not m.is_container]
    ids = np.array([m.frame_id for m in messages])
    ext = np.array([m.is_extended_frame for m in messages])
    lengths = np.array([m.length for m in messages])
    t0 = 1_733_000_000.0
    with path.open("w") as f:
        for start in range(0, frames, 200_000):
            n = min(200_000, frames - start)
            pick = rng.integers(0, len(messages), n)
            data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
            stamps = t0 + (start + np.arange(n)) / rate_hz
            lines = []
            for k in range(n):
                j = pick[k]
                ident = f"{ids[j]:08X}" if ext[j] else f"{ids[j]:03X}"
                payload = data[k, : lengths[j]].tobytes().hex().upper()
                lines.append(f"({stamps[k]:.6f}) can0 {ident}#{payload}\n")
            f.write("".join(lines))


def naive_frames(
    log: Path, db: cantools.database.can.Database
) -> Iterator[tuple[can.Message, str, dict[str, Any]]]:
    """python-can's reader and cantools' decode, frame by frame: the naive pipeline."""
    for msg in can.LogReader(str(log)):
        try:
            message = db.get_message_by_frame_id(msg.arbitration_id, msg.is_extended_id)
            values = message.decode(bytes(msg.data), decode_choices=False)
        except (KeyError, cantools.database.DecodeError):
            continue
        yield msg, message.name, values


def naive_parquet(log: Path, db: cantools.database.can.Database, out: Path) -> int:
    """The naive pipeline's rows per message, written with pyarrow at the end."""
    rows: dict[str, list[dict[str, object]]] = defaultdict(list)
    decoded = 0
    for msg, name, values in naive_frames(log, db):
        rows[name].append({"timestamp": msg.timestamp, "channel": msg.channel, **values})
        decoded += 1
    out.mkdir(exist_ok=True)
    for name, table_rows in rows.items():
        columns = {}
        for key in table_rows[0]:
            values = [r.get(key) for r in table_rows]
            try:
                columns[key] = pa.array(values)
            except OverflowError:  # unsigned 64-bit values
                columns[key] = pa.array(values, pa.uint64())
        pq.write_table(pa.table(columns), out / f"{name}.parquet")
    return decoded


def naive_jsonl(log: Path, db: cantools.database.can.Database, out: Path) -> int:
    """The naive pipeline, one JSON line per frame."""
    decoded = 0
    with out.open("w") as f:
        for msg, name, values in naive_frames(log, db):
            record = {"t": msg.timestamp, "channel": msg.channel, "id": msg.arbitration_id,
                      "message": name, "signals": values}  # fmt: skip
            f.write(json.dumps(record) + "\n")
            decoded += 1
    return decoded


def fresh(tmp: Path) -> Path:
    """A new output folder (a dataset is never written over another)."""
    return Path(tempfile.mkdtemp(dir=tmp)) / "out"


def best(runs: int, fn: object) -> float:
    """The least seconds of ``runs`` calls of ``fn()``."""
    return min(timed(fn) for _ in range(runs))


def timed(fn: object) -> float:
    """Seconds that ``fn()`` took."""
    assert callable(fn)
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def ours(log: Path, db_path: Path, out: Path, kind: str) -> tuple[float, float]:
    """Wall seconds and peak RSS (MB) of ``vigateway replay decode --jobs 1``, a process.

    End to end: the interpreter's start and the DBC's loading count against us. One process:
    its peak is the memory of one job.
    """
    # VmHWM: the peak of this process's own memory (ru_maxrss would carry the parent's peak
    # over the fork and exec).
    probe = (
        "import sys; from vigateway.cli import main; status = main(sys.argv[1:]); "
        "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0]; "
        "print(hwm.split()[1], file=sys.stderr); sys.exit(status)"
    )
    command = [sys.executable, "-c", probe, "replay", "decode", str(log), "--dbc", str(db_path),
               "--out", str(out), "--format", kind, "--no-progress", "--jobs", "1"]  # fmt: skip
    start = time.perf_counter()
    run = subprocess.run(command, check=True, capture_output=True, text=True)  # noqa: S603
    seconds = time.perf_counter() - start
    return seconds, int(run.stderr.strip().splitlines()[-1]) / 1024


def throughput(log: Path, db_path: Path, frames: int, tmp: Path) -> None:
    """Ours and the naive pipeline, to Parquet and to JSONL, on one log.

    Both in this process with the DBC loaded beforehand: the decoding and writing only. The
    command line's wall time, interpreter start and DBC load included, is given beside.
    """
    db = cantools.database.load_file(str(db_path), strict=False)
    # The best of three, of two for the naive pipeline on a long log (18 s a run): a second
    # of ours on a shared machine is the one a hiccup spoils, the first run of a process is
    # cold (its pages and pools); a long naive run averages the hiccups out.
    runs, naive_runs = 3, 3 if frames < 200_000 else 2
    ours_pq = best(runs, lambda: decode_logs(read_candump(log), db, "parquet", fresh(tmp)))
    ours_jl = best(runs, lambda: decode_logs(read_candump(log), db, "jsonl", tmp / "ours.jsonl"))
    ours_mc = best(runs, lambda: decode_logs(read_candump(log), db, "mcap", tmp / "ours.mcap"))
    cli_pq, _ = ours(log, db_path, fresh(tmp), "parquet")
    naive_pq = best(naive_runs, lambda: naive_parquet(log, db, fresh(tmp)))
    naive_jl = best(naive_runs, lambda: naive_jsonl(log, db, tmp / "naive.jsonl"))
    read_lines = timed(lambda: sum(1 for _ in log.open("rb")))
    print(f"  {log.name}: {frames:,} frames, DBC {db_path.name}")
    print(f"    naive -> parquet {frames / naive_pq:12,.0f} frames/s")
    print(f"    ours  -> parquet {frames / ours_pq:12,.0f} frames/s  = {naive_pq / ours_pq:5.1f}x")
    print(f"    naive -> jsonl   {frames / naive_jl:12,.0f} frames/s")
    print(f"    ours  -> jsonl   {frames / ours_jl:12,.0f} frames/s  = {naive_jl / ours_jl:5.1f}x")
    print(
        f"    ours  -> mcap    {frames / ours_mc:12,.0f} frames/s  = {naive_pq / ours_mc:5.1f}x"
        f" the naive Parquet; {ours_mc / ours_pq:.1f}x the time of ours -> parquet"
    )
    print(f"    vigateway replay decode -> parquet, wall time of the command: {cli_pq:.2f} s")
    print(f"    (reading the file's lines: {frames / read_lines:,.0f} lines/s)")


_NAIVE_PROCESS = """
import sys, can, cantools
db = cantools.database.load_file(sys.argv[1], strict=False)
n = 0
for msg in can.LogReader(sys.argv[2]):
    try:
        m = db.get_message_by_frame_id(msg.arbitration_id, msg.is_extended_id)
        m.decode(bytes(msg.data), decode_choices=False)
        n += 1
    except (KeyError, cantools.database.DecodeError):
        pass
print(n)
"""


def _wall(command: list[str], tmp: Path) -> float:
    command = [str(fresh(tmp)) if c == "{fresh}" else c for c in command]
    start = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True)  # noqa: S603 (our own commands)
    return time.perf_counter() - start


def whole_processes(tmp: Path, frames: int, runs: int = 3) -> None:
    """Whole processes on a generated log of the Honda Civic DBC (few signals per message).

    Start-up, DBC load, read, decode, write; the best of ``runs`` each, ratios in one run.
    ``replay decode`` with its default ``--jobs`` (the cores: the log cut into spans) and with
    one process.
    """
    civic = (
        REALDATA
        / "opendbc"
        / "cantools_patched"
        / "honda_civic_hatchback_ex_2017_can_generated.patched.dbc"
    )
    if not civic.exists():
        print(f"  (skipped: {civic} is absent)")
        return
    db = cantools.database.load_file(str(civic), strict=False)
    log = tmp / "civic.log"
    generate(log, db, frames, 5000.0)
    py = sys.executable
    ours = [
        py,
        "-m",
        "vigateway",
        "replay",
        "decode",
        str(log),
        "--dbc",
        str(civic),
        "--no-progress",
    ]
    commands = {
        "naive loop (python-can + cantools), writing nothing": [
            py,
            "-c",
            _NAIVE_PROCESS,
            str(civic),
            str(log),
        ],
        "python -m cantools decode": [
            "sh",
            "-c",
            f"{py} -m cantools decode --no-strict {civic} < {log} > /dev/null",
        ],
        "vigateway replay decode -> parquet": [*ours, "--out", "{fresh}"],
        "vigateway replay decode -> parquet, --jobs 1": [*ours, "--out", "{fresh}", "--jobs", "1"],
        "vigateway replay decode -> jsonl": [*ours, "--out", str(tmp / "wp.jsonl")],
        "vigateway replay decode -> jsonl, --jobs 1": [
            *ours,
            "--out",
            str(tmp / "wp1.jsonl"),
            "--jobs",
            "1",
        ],
        "python reads the file (floor)": [py, "-c", f"open({str(log)!r}, 'rb').read()"],
        "python start, imports of vigateway replay (floor)": [
            py,
            "-c",
            "import vigateway.replay.decode_run, vigateway.replay.output, cantools, can",
        ],
    }
    best = {name: min(_wall(c, tmp) for _ in range(runs)) for name, c in commands.items()}
    naive = best["naive loop (python-can + cantools), writing nothing"]
    print(f"  generated Civic log, {frames:,} frames ({log.stat().st_size / 1e6:.0f} MB)")
    for name, seconds in best.items():
        rate = frames / seconds
        print(f"    {name:52s} {seconds:6.2f} s {rate:12,.0f} frames/s  = {naive / seconds:5.1f}x")


def playback(tmp: Path, db: cantools.database.can.Database) -> None:
    """Lateness of ``replay play`` at 2,000 frames/s."""
    log = tmp / "play.log"
    generate(log, db, 20_000, 2000.0)
    bus = can.Bus(interface="virtual", channel="bench-play")
    listener = can.Bus(interface="virtual", channel="bench-play")
    try:
        stats = play(lambda: frames_of(read_candump(log)), bus.send)
    finally:
        bus.shutdown()
        listener.shutdown()
    print(f"  10 s at 2,000 frames/s onto a virtual bus: {stats.line()}")
    late = np.array(stats.lateness_s)
    print(f"    frames later than 1 ms: {(late > 0.001).sum()} of {len(late)}")


def main() -> None:
    """Run the three benchmarks."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--big", type=int, default=10, help="the memory test's second log: x N")
    args = parser.parse_args()
    db_path = HYUNDAI if HYUNDAI.exists() else REFERENCE
    db = cantools.database.load_file(str(db_path), strict=False)
    with tempfile.TemporaryDirectory(prefix="vigateway-bench-") as name:
        tmp = Path(name)
        log = tmp / "generated.log"
        generate(log, db, args.frames, 5000.0)
        print("1. decode throughput (same machine, same run)")
        whole_processes(tmp, args.frames)
        throughput(log, db_path, args.frames, tmp)
        honda = "cantools_patched/honda_civic_hatchback_ex_2017_can_generated.patched.dbc"
        for log_name, dbc in (
            ("honda_civic_typeR_2019__turnonanddrive.log", honda),
            (
                "genesis_sedan__brakeAndPRND.log",
                "cantools_patched/hyundai_can_generated.patched.dbc",
            ),
        ):
            real = REALDATA / "candump_real" / log_name
            if real.exists():
                n = sum(len(b) for b in read_candump(real))
                throughput(real, REALDATA / "opendbc" / dbc, n, tmp)
        print("2. peak RSS of vigateway replay decode -> parquet")
        _, small = ours(log, db_path, tmp / "rss1", "parquet")
        big = tmp / "big.log"
        with big.open("wb") as f:
            chunk = log.read_bytes()
            for _ in range(args.big):
                f.write(chunk)
        del chunk
        _, large = ours(big, db_path, tmp / "rss2", "parquet")
        print(f"  {args.frames:,} frames: {small:.0f} MB; {args.frames * args.big:,} frames:"
              f" {large:.0f} MB ({(large / small - 1) * 100:+.0f} %)")  # fmt: skip
        print("3. replay play")
        playback(tmp, db)


if __name__ == "__main__":
    main()
