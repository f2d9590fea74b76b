"""``vigateway replay``: decode a log, play it onto a bus, run a mapping or the gateway against it.

- ``decode``: every frame the DBC knows, exactly as cantools decodes it, to JSONL, CSV or Parquet;
- ``vi``: the frames through a platform mapping: the vehicle-interface timeline (odometry, state
  reports, extras) and the reports-side findings of the safety core;
- ``play``: onto a bus at the recorded timing, on absolute deadlines (like canplayer);
- ``gateway``: the vehicle side of the log on a virtual bus while the gateway runs against it.

Numpy, pyarrow and tqdm load only here.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import os
import sys
import time
from collections import Counter
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import cantools

from vigateway.errors import DbcError, OutputError
from vigateway.files import check_regular
from vigateway.replay.candump import LogError
from vigateway.replay.frames import BadLine, FrameBatch

if TYPE_CHECKING:
    from vigateway.replay.output import Format

_SHOWN_BAD = 20


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``replay`` and its subcommands."""
    parser = subparsers.add_parser("replay", help="decode, play or test against CAN logs")
    sub = parser.add_subparsers(dest="replay_command", required=True, metavar="SUBCOMMAND")

    decode = sub.add_parser("decode", help="decode a log with a DBC (exactly as cantools)")
    decode.add_argument("logs", nargs="+", metavar="LOG", help="candump -l/-L (.gz), ASC, BLF, TRC")
    decode.add_argument("--dbc", required=True, metavar="DBC")
    decode.add_argument("--out", metavar="OUT", help="a file (jsonl) or a directory (csv, parquet)")
    decode.add_argument("--format", choices=("jsonl", "csv", "parquet"), default=None,
                        help="default: parquet if OUT is a directory, else jsonl")  # fmt: skip
    decode.add_argument("--messages", nargs="+", metavar="NAME", help="only these messages")
    decode.add_argument("--signals", nargs="+", metavar="NAME", help="only these signals")
    _common(decode)
    decode.set_defaults(func=_decode)

    from vigateway.cli import replay_more  # noqa: PLC0415 (the other subcommands, their module)

    replay_more.add_subparsers(sub, _common)


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--strict", action="store_true", help="a malformed line is an error")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def load_dbc(path: str) -> cantools.database.can.Database:
    """A DBC file (DbcError naming it when cantools cannot read it)."""
    check_regular(path)
    try:
        db = cantools.database.load_file(path, strict=False)
    except (OSError, cantools.database.errors.Error, ValueError) as err:
        raise DbcError(f"{path}: cannot load: {err}") from err
    if not isinstance(db, cantools.database.can.Database):
        raise DbcError(f"{path}: not a CAN database")
    return db


def check_not_an_input(out: Path | None, logs: list[str]) -> None:
    """Refuse an output that is one of the inputs (it would be truncated before it is read)."""
    if out is None or not out.exists():
        return
    for log in logs:
        with contextlib.suppress(OSError):
            if os.path.samefile(out, log):
                msg = f"{out}: --out is one of the logs being read"
                raise OutputError(msg)


def _check_names(kind: str, wanted: list[str] | None, known: list[str]) -> set[str] | None:
    if wanted is None:
        return None
    chosen = {n for w in wanted for n in w.split(",") if n}
    for name in sorted(chosen - set(known)):
        hint = difflib.get_close_matches(name, known, n=1)
        suffix = f" (did you mean {hint[0]!r}?)" if hint else ""
        raise DbcError(f"no {kind} {name!r} in the DBC{suffix}")
    return chosen


class Frames:
    """The frames of several logs in turn, with bad lines reported and counted, and progress."""

    def __init__(self, logs: list[str], *, strict: bool, progress: bool) -> None:
        self.logs = [Path(p) for p in logs]
        self.strict = strict
        self.bad = 0
        self._progress = progress and sys.stderr.isatty()
        self._current = Path()

    def _on_bad(self, bad: BadLine) -> None:
        where = f"{self._current}:{bad.line}"
        if self.strict:
            raise LogError(f"{where}: {bad.reason}: {bad.text[:80]!r}")
        self.bad += 1
        if self.bad <= _SHOWN_BAD:
            print(f"warning: {where}: {bad.reason}, skipped: {bad.text[:80]!r}", file=sys.stderr)

    def __iter__(self) -> Iterator[FrameBatch]:
        from vigateway.replay.readers import read_log  # noqa: PLC0415 (numpy: replay only)

        for path in self.logs:
            self._current = path
            bar = _bar(path, self._progress)
            try:
                yield from read_log(path, on_bad=self._on_bad, on_progress=bar.update)
            finally:
                bar.close()


def _bar(path: Path, enabled: bool) -> Any:  # noqa: ANN401 (a tqdm bar)
    from tqdm import tqdm  # noqa: PLC0415

    total = path.stat().st_size if path.exists() and path.suffix != ".gz" else None
    return tqdm(
        total=total, unit="B", unit_scale=True, desc=path.name, disable=not enabled, leave=False
    )


def _decode(args: argparse.Namespace) -> int:
    db = load_dbc(args.dbc)
    messages = _check_names("message", args.messages, [m.name for m in db.messages])
    signals = _check_names(
        "signal", args.signals, sorted({s.name for m in db.messages for s in m.signals})
    )
    out = Path(args.out) if args.out else None
    check_not_an_input(out, args.logs)
    kind: Format = args.format or (
        "parquet" if out is not None and (out.is_dir() or not out.suffix) else "jsonl"
    )
    frames = Frames(args.logs, strict=args.strict, progress=not args.no_progress)
    result = decode_logs(frames, db, kind, out, messages=messages, signals=signals)
    _summary(result.counts, frames.bad, result.per_message, result.seconds, print_to=sys.stderr)
    return 0


class DecodeResult:
    """What a decode did."""

    def __init__(self, counts: Counter[str], per_message: Counter[str], seconds: float) -> None:
        self.counts = counts
        self.per_message = per_message
        self.seconds = seconds


def decode_logs(  # noqa: PLR0913 (the decode's options, by keyword)
    frames: Iterable[FrameBatch],
    db: cantools.database.can.Database,
    kind: Format,
    out: Path | None,
    *,
    messages: set[str] | None = None,
    signals: set[str] | None = None,
) -> DecodeResult:
    """Decode the frames and write them out (``replay decode`` without its command line)."""
    from vigateway.replay.decoder import Decoder  # noqa: PLC0415
    from vigateway.replay.frames import prefetch  # noqa: PLC0415
    from vigateway.replay.output import writer  # noqa: PLC0415

    decoder = Decoder(db, messages=messages, signals=signals)
    sink = writer(kind, out)
    per_message: Counter[str] = Counter()
    started = time.perf_counter()
    try:
        for batch in prefetch(frames):
            decoded = decoder.decode(batch)
            for d in decoded:
                per_message[d.message] += len(d.rows)
            sink.write(batch, decoded)
    except BaseException as err:
        if isinstance(err, LogError):
            sink.close()  # the frames before a damaged part of a log are kept
        else:
            sink.abort()  # the first error is the one to report
        raise
    sink.close()
    return DecodeResult(decoder.counts, per_message, time.perf_counter() - started)


def _summary(
    counts: Counter[str],
    bad: int,
    per_message: Counter[str],
    seconds: float,
    *,
    print_to: IO[str],
) -> None:
    frames, decoded = counts["frames"], counts["decoded"]
    rate = frames / seconds if seconds > 0 else 0.0
    errors = sum(n for k, n in counts.items() if k.startswith(("short_", "refused_", "bad_")))
    print(
        f"{frames} frames, {decoded} decoded, {bad} malformed lines skipped,"
        f" {counts['unknown_id']} of unknown ids, {errors} not decodable"
        f" (short, or refused by cantools), {counts['error_frame']} error frames,"
        f" {counts['remote']} remote; {seconds:.2f} s ({rate:,.0f} frames/s)",
        file=print_to,
    )
    for name, n in per_message.most_common(10):
        print(f"  {name}: {n}", file=print_to)
    if len(per_message) > 10:
        print(f"  ... and {len(per_message) - 10} more messages", file=print_to)
    for key, n in sorted(counts.items()):
        if key.startswith(("short_", "refused_", "bad_")):
            print(f"  {key}: {n}", file=print_to)
