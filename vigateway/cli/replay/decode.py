"""``vigateway replay decode``: every frame the DBC knows, exactly as cantools decodes it."""

from __future__ import annotations

import argparse
import gc
import sys
import time
from collections import Counter
from pathlib import Path
from typing import IO, TYPE_CHECKING

from vigateway.cli.interrupt import terminate_as_interrupt
from vigateway.cli.options import add_log_options, jobs_number, names, table_or_lines
from vigateway.errors import OutputError
from vigateway.replay.decode_run import check_names, decode_logs
from vigateway.replay.log_set import Frames, check_not_an_input
from vigateway.small_files import load_dbc

if TYPE_CHECKING:
    from vigateway.replay.fleet import LogResult
    from vigateway.replay.output import Format


def add_parser(
    sub: argparse._SubParsersAction[argparse.ArgumentParser],
    parents: list[argparse.ArgumentParser],
) -> None:
    """Register ``replay decode``."""
    decode = sub.add_parser(
        "decode", help="decode a log with a DBC (exactly as cantools)", parents=parents
    )
    decode.add_argument(
        "logs",
        nargs="+",
        metavar="LOG",
        help="candump -l/-L (.gz), ASC, BLF, TRC; a folder (its logs) or a glob pattern",
    )
    decode.add_argument("--dbc", required=True, metavar="DBC", help="the DBC to decode with")
    decode.add_argument(
        "--out", metavar="OUT", help="a file (jsonl, mcap) or a directory (csv, parquet)"
    )
    decode.add_argument("--format", choices=("jsonl", "csv", "parquet", "mcap"), default=None,
                        help="default: parquet if OUT is a directory or a new name without a"
                        " suffix, mcap for a .mcap file, else jsonl (a file, a pipe, a"
                        " device)")  # fmt: skip
    decode.add_argument(
        "--messages",
        type=names,
        action="extend",
        metavar="NAME[,NAME...]",
        help="only these messages (repeatable)",
    )
    decode.add_argument(
        "--signals",
        type=names,
        action="extend",
        metavar="NAME[,NAME...]",
        help="only these signals (repeatable)",
    )
    decode.add_argument(
        "--jobs",
        type=jobs_number,
        metavar="N",
        help="decode in N processes: the logs, or spans of a long candump log (default: the cores)",
    )
    decode.add_argument(
        "--strict-length",
        action="store_true",
        help="refuse frames longer than their message (as the cantools decode command)",
    )
    decode.add_argument(
        "--j1939",
        action="store_true",
        help="match every extended frame by its J1939 PGN (a J1939 DBC does without it)",
    )
    add_log_options(decode)
    decode.set_defaults(
        func=_run,
        on_interrupt="stopped decoding (unfinished Parquet or CSV tables are removed, "
        "JSONL keeps the rows so far)",
    )


def _run(args: argparse.Namespace) -> int:
    with terminate_as_interrupt():  # no unfinished table or JSONL part left behind by a kill
        return _decode(args)


def _decode(args: argparse.Namespace) -> int:
    from vigateway.replay.fleet import default_jobs, expand_logs, tasks_of  # noqa: PLC0415

    db = load_dbc(args.dbc, strict=False)
    # What is loaded now (the modules, the DBC) lives as long as the run: out of the garbage
    # collector's full passes (one is 18 ms with a large DBC), and untouched by it in the
    # forked workers (their pages stay shared).
    gc.freeze()
    messages = check_names("message", args.messages, [m.name for m in db.messages])
    signals = check_names(
        "signal", args.signals, sorted({s.name for m in db.messages for s in m.signals})
    )
    paths = expand_logs(args.logs)
    logs = [str(p) for p in paths]
    out = Path(args.out) if args.out else None
    check_not_an_input(out, logs)
    kind: Format = args.format or table_or_lines(out)
    if kind != "jsonl" and out is not None and out.is_dir():
        check_no_dataset(out)
    if kind == "mcap" and (out is None or out.is_dir()):
        raise OutputError("--format mcap writes one file: give --out FILE.mcap")
    jobs = 1 if kind == "mcap" else (args.jobs or default_jobs())  # one file, one writer
    # Several processes for several logs, or for one long candump log cut into spans.
    if jobs > 1 and (out is not None or kind == "jsonl") and len(tasks_of(paths, jobs, kind)) > 1:
        return _fleet(args, paths, out, kind, jobs, messages, signals)
    frames = Frames(logs, strict=args.strict, progress=not args.no_progress)
    result = decode_logs(
        frames,
        db,
        kind,
        out,
        messages=messages,
        signals=signals,
        strict_length=args.strict_length,
        j1939=args.j1939,
    )
    summary(result.counts, frames.bad, result.per_message, result.seconds, print_to=sys.stderr)
    return 0


def _fleet(  # noqa: PLR0913, PLR0917 (what _run worked out)
    args: argparse.Namespace,
    logs: list[Path],
    out: Path | None,
    kind: Format,
    jobs: int,
    messages: set[str] | None,
    signals: set[str] | None,
) -> int:
    """Many logs in ``jobs`` processes: a line per log, in log order, then the summary."""
    from vigateway.replay.fleet import decode_fleet  # noqa: PLC0415

    def one(r: LogResult) -> None:
        if len(logs) == 1:
            return  # one log's spans: the summary says it all
        line = f"{r.log}: {r.counts['frames']} frames, {r.counts['decoded']} decoded, "
        print(f"{line}{r.bad} malformed lines skipped; {r.seconds:.2f} s", file=sys.stderr)

    started = time.perf_counter()
    results = decode_fleet(
        logs,
        args.dbc,
        out,
        kind,
        jobs=jobs,
        messages=messages,
        signals=signals,
        strict=args.strict,
        strict_length=args.strict_length,
        j1939=args.j1939,
        progress=not args.no_progress,
        on_log=one,
    )
    counts = sum((r.counts for r in results), Counter[str]())
    per_message = sum((r.per_message for r in results), Counter[str]())
    bad = sum(r.bad for r in results)
    summary(counts, bad, per_message, time.perf_counter() - started, print_to=sys.stderr)
    return 0


def check_no_dataset(out: Path) -> None:
    """Refuse a folder that holds a dataset: the new tables would mix with the old ones."""
    old = sorted(p.name for p in out.iterdir() if p.name.startswith(("message=", "_common_")))
    if old:
        shown = ", ".join(old[:3]) + (", ..." if len(old) > 3 else "")
        msg = f"{out}: holds a dataset already ({shown}): decode into a new folder, or remove it"
        raise OutputError(msg)


def summary(
    counts: Counter[str],
    bad: int,
    per_message: Counter[str],
    seconds: float,
    *,
    print_to: IO[str],
) -> None:
    """The decode's summary: counts, rate, the busiest messages, what was refused."""
    frames, decoded = counts["frames"], counts["decoded"]
    rate = frames / seconds if seconds > 0 else 0.0
    refusals = ("short_", "long_", "refused_", "bad_")
    errors = sum(n for k, n in counts.items() if k.startswith(refusals))
    print(
        f"{frames} frames, {decoded} decoded, {bad} malformed lines skipped,"
        f" {counts['unknown_id']} of unknown ids, {errors} not decodable"
        f" (short, too long, or refused by cantools), {counts['error_frame']} error frames,"
        f" {counts['remote']} remote; {seconds:.2f} s ({rate:,.0f} frames/s)",
        file=print_to,
    )
    for name, n in per_message.most_common(10):
        print(f"  {name}: {n}", file=print_to)
    if len(per_message) > 10:
        print(f"  ... and {len(per_message) - 10} more messages", file=print_to)
    for key, n in sorted(counts.items()):
        if key.startswith(refusals):
            print(f"  {key}: {n}", file=print_to)
