"""A decode run: frames through the compiled decoder into a writer (``replay decode``'s work)."""

from __future__ import annotations

import difflib
import time
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from vigateway.errors import DbcError, OutputError
from vigateway.replay.candump import LogError
from vigateway.replay.columns import FrameBatch

if TYPE_CHECKING:
    import cantools

    from vigateway.replay.mcap_out import McapWriter
    from vigateway.replay.output import Format, JsonlWriter, TableWriter


def check_names(kind: str, wanted: list[str] | None, known: list[str]) -> set[str] | None:
    """The names asked for (comma-separated too); DbcError for one the DBC lacks."""
    if wanted is None:
        return None
    chosen = {n for w in wanted for n in w.split(",") if n}
    for name in sorted(chosen - set(known)):
        hint = difflib.get_close_matches(name, known, n=1)
        suffix = f" (did you mean {hint[0]!r}?)" if hint else ""
        raise DbcError(f"no {kind} {name!r} in the DBC{suffix}")
    return chosen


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
    part: str = "part-0",
    common_metadata: bool = True,
    strict_length: bool = False,
    j1939: bool = False,
) -> DecodeResult:
    """Decode the frames and write them out (``replay decode`` without its command line).

    Tables go to ``part`` of each message's folder; ``common_metadata``: write the dataset's
    schema at the end (not from a worker: the run writes it once all parts are there).
    """
    from vigateway.replay.compiled import Decoder  # noqa: PLC0415
    from vigateway.replay.output import writer  # noqa: PLC0415

    decoder = Decoder(
        db, messages=messages, signals=signals, strict_length=strict_length, j1939=j1939
    )
    sink: JsonlWriter | TableWriter | McapWriter
    if kind == "mcap":
        from vigateway.replay.mcap_out import McapWriter  # noqa: PLC0415 (only for MCAP)

        if out is None:
            raise OutputError("--format mcap writes one file: give --out FILE.mcap")
        sink = McapWriter(out, db)
    else:
        sink = writer(kind, out, part, common_metadata=common_metadata)
    per_message: Counter[str] = Counter()
    started = time.perf_counter()
    try:
        # Read, decode and write in one thread: a reader thread ahead gained nothing (the
        # parse holds the GIL) and ran the progress bar ahead of the output.
        for batch in frames:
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
