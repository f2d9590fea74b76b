"""``vigateway replay vi``: a log through a vehicle mapping, the vehicle-interface timeline."""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

from vigateway.cli.options import add_log_options, table_or_lines
from vigateway.config import load_config
from vigateway.replay.log_set import Frames, check_not_an_input
from vigateway.replay.timeline import RecordSink, vi_records


def add_parser(
    sub: argparse._SubParsersAction[argparse.ArgumentParser],
    parents: list[argparse.ArgumentParser],
) -> None:
    """Register ``replay vi``."""
    vi = sub.add_parser(
        "vi", help="a log through a vehicle mapping: the vehicle-interface view", parents=parents
    )
    vi.add_argument("logs", nargs="+", metavar="LOG", help="candump -l/-L (.gz), ASC, BLF, TRC")
    vi.add_argument(
        "--config", required=True, metavar="FILE", help="the config whose mapping reads the log"
    )
    vi.add_argument("--dbc", metavar="PATH", help="use this DBC instead of the mapping's")
    vi.add_argument("--out", metavar="OUT", help="JSONL file, or a directory for Parquet")
    vi.add_argument(
        "--format",
        choices=("jsonl", "parquet"),
        default=None,
        help="default: parquet if OUT is a directory or a new name without a suffix, else jsonl",
    )
    add_log_options(vi)
    vi.set_defaults(func=_run, on_interrupt="stopped; the output holds the log read so far")


def _run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    out = Path(args.out) if args.out else None
    check_not_an_input(out, args.logs)
    kind = args.format or table_or_lines(out)
    frames = Frames(args.logs, strict=args.strict, progress=not args.no_progress)
    counts: Counter[str] = Counter()
    sink = RecordSink(kind, out)
    try:
        for record in vi_records(config, iter(frames), args.dbc):
            counts[str(record["type"])] += 1
            sink.write(record)
    finally:
        sink.close()
    summary = ", ".join(f"{n} {k}" for k, n in sorted(counts.items())) or "no reports"
    print(f"{summary}; {frames.bad} malformed lines skipped", file=sys.stderr)
    return 0
