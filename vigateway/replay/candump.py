"""candump logs (``candump -l`` / ``-L``), read in chunks with vectorized parsing.

A line is ``(<seconds>.<fraction>) <interface> <id>#<data>`` with an optional direction flag
(`` R`` received, `` T`` sent, as ``candump -L`` with ``-x`` and vigateway's recorder write):
classic ids of 3 hex digits, extended ids and error frames of 8 (``CAN_ERR_FLAG`` 0x20000000
marks an error frame), data as hex pairs, ``R`` or ``R<dlc>`` for a remote frame, ``##<flags>``
for CAN FD. Files ending in ``.gz`` are read through gzip.

The common shape (classic frames, timestamps whose digits fit in 53 bits) is parsed a chunk at a
time with numpy: lines grouped by length, each group's lines that share one shape parsed as a
matrix, field by field. Every other line goes through a regular expression, and a line that is
not a frame there either is reported with its line number. Timestamps are exact: the digits
make an integer that is divided once by a power of ten, the same correctly rounded double that
``float()`` of the text gives.
"""

from __future__ import annotations

import binascii
import gzip
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO, Protocol, TypeVar

import numpy as np
import numpy.typing as npt

from vigateway.errors import VigatewayError
from vigateway.replay.columns import MAX_NS_SECONDS, RX, TX, BadLine, FrameBatch, empty_batch

_T = TypeVar("_T", bound=np.generic)
CAN_ERR_FLAG = 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF
_OVER_29_BITS = 0xC0000000
"""Bits 30 and 31 of an 8-digit id: no CAN id has them (can-utils reads bit 30 as RTR)."""
FD_LENGTHS = frozenset({0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64})
CHUNK_BYTES = 1 << 23
MAX_LINE_BYTES = 4096
"""The longest line taken as a candump line (a CAN FD frame's is under 200 bytes)."""

_HEX = np.full(256, 255, np.uint8)
for _i, _c in enumerate(b"0123456789abcdef"):
    _HEX[_c] = _i
for _i, _c in enumerate(b"ABCDEF"):
    _HEX[_c] = 10 + _i
_DIGIT = np.full(256, 255, np.uint8)
for _i, _c in enumerate(b"0123456789"):
    _DIGIT[_c] = _i

_LINE = re.compile(rb"\((\d+)\.(\d+)\)\s+(\S+)\s+([0-9A-Fa-f]+)(##|#)(\S*)(?:\s+([RT]))?\s*")
_HEXDATA = re.compile(rb"(?:[0-9A-Fa-f]{2})*")


class LogError(VigatewayError):
    """A file that cannot be read as a log."""


OnBad = Callable[[BadLine], None]


Span = tuple[int, int | None]
"""Bytes ``[start, stop)`` of a log (``None``: to its end). A span owns the lines that begin in
it, so that the spans of one cutting, read apart, give every line once."""


def read_candump(
    path: str | Path,
    *,
    on_bad: OnBad | None = None,
    on_progress: Callable[[int], None] | None = None,
    chunk_bytes: int = CHUNK_BYTES,
    span: Span | None = None,
) -> Iterator[FrameBatch]:
    """The frames of a candump log, a chunk at a time (memory stays flat).

    ``on_progress`` hears how many bytes of the file (compressed, for .gz) each chunk took.
    ``span``: only the lines that begin in these bytes of an uncompressed log (one process's
    share of a long log). Its batches' ``line`` counts from the span's first line; a bad line
    is reported with its number in the whole file, the lines before the span counted then
    (once: counting them up front would read the log up to the span for every span).
    """
    p = Path(path)
    try:
        f = gzip.open(p, "rb") if p.suffix == ".gz" else open(p, "rb")  # noqa: SIM115
    except OSError as err:
        raise LogError(f"{p}: cannot read: {err.strerror or err}") from err
    report = on_bad or (lambda bad: None)
    try:
        limit, first = None, True
        if span is not None and span != (0, None):
            if isinstance(f, gzip.GzipFile):
                raise LogError(f"{p}: a compressed log is read whole, not in spans")
            start, stop = _line_start(f, span[0]), span[1]
            if stop is not None:
                limit = max(0, _line_start(f, stop) - start)
            f.seek(start)
            first = start == 0  # the checks of a file's start belong to its first span
            report = _numbered_from(p, start, report)
        yield from _chunks(f, p, report, on_progress, chunk_bytes, limit, first)
    finally:
        f.close()


def _numbered_from(path: Path, start: int, on_bad: OnBad) -> OnBad:
    """``on_bad`` for a span from byte ``start``: its lines renumbered as in the whole file."""
    before: list[int] = []

    def renumbered(bad: BadLine) -> None:
        if not before:
            with path.open("rb") as f:
                before.append(_newlines(f, start))
        on_bad(BadLine(bad.line + before[0], bad.text, bad.reason))

    return renumbered


def _line_start(f: BinaryIO, at: int) -> int:
    """Where the first line beginning at or after byte ``at`` begins (the end: none does)."""
    if at <= 0:
        return 0
    f.seek(at - 1)
    while piece := f.read(1 << 16):
        cut = piece.find(b"\n")
        if cut >= 0:
            return f.tell() - len(piece) + cut + 1
    return f.tell()


def _newlines(f: BinaryIO, end: int) -> int:
    """How many lines end before byte ``end``."""
    f.seek(0)
    count = 0
    while end > 0 and (piece := f.read(min(end, 1 << 22))):
        count += piece.count(b"\n")
        end -= len(piece)
    return count


def starts_as_candump(path: Path, head_bytes: int = 1 << 16) -> bool:
    """Whether a log's first lines hold frames and no binary data.

    Only such a log is cut into spans: any other is read whole, by one reader, which says
    once what is wrong with its start.
    """
    try:
        with path.open("rb") as f:
            head = f.read(head_bytes)
    except OSError:
        return False
    cut = head.rfind(b"\n")
    if cut < 0 or b"\0" in head[:4096]:
        return False
    batch, _ = parse_chunk(head[: cut + 1], 1, lambda bad: None)
    return len(batch) > 0


class _Readable(Protocol):
    def read1(self, size: int = -1, /) -> bytes: ...


def _chunks(  # noqa: PLR0913, PLR0917 (the reader's state)
    f: _Readable,
    path: Path,
    on_bad: OnBad,
    on_progress: Callable[[int], None] | None,
    chunk_bytes: int,
    limit: int | None = None,
    first: bool = True,
) -> Iterator[FrameBatch]:
    """``first``: the chunks begin the file (its start is checked: binary data, no frames).

    A line longer than :data:`MAX_LINE_BYTES` is no candump line: it is reported as bad with
    its number and passed over as it streams by, never held whole (the carried-over piece of a
    line stays under that bound, so every byte is copied a bounded number of times).
    """
    carry = b""
    line_base = 1
    damage: Exception | None = None
    skipping = False  # inside an overlong line: drop bytes up to its newline
    while True:
        size = chunk_bytes if limit is None else min(chunk_bytes, limit)
        block, damage = _read(f, size) if size else (b"", None)
        if limit is not None:
            limit -= len(block)
        final = not block or damage is not None
        if on_progress is not None and block:
            on_progress(len(block))
        data = carry + block
        carry = b""
        if skipping:
            end = data.find(b"\n")
            skipping = end < 0 and not final
            if skipping:
                continue
            data, line_base = data[end + 1 :] if end >= 0 else b"", line_base + 1
        data, carry, overlong = _whole_lines(data, final)
        if not data and not overlong and not final:
            continue
        bad: list[BadLine] = []
        batch, lines = parse_chunk(data, line_base, bad.append)
        if first:
            _refuse_what_is_no_candump(path, data, len(batch), bad)
        first = first and len(batch) == 0 and not bad
        for b in bad:
            on_bad(b)
        line_base += lines
        if len(batch):
            yield batch
        if overlong:
            reason = f"longer than {MAX_LINE_BYTES} bytes: not a candump line"
            on_bad(BadLine(line_base, overlong[:60].decode(errors="replace"), reason))
            skipping = True
        if damage is not None:
            # The frames before the damage are out; then the error, with where it was found.
            msg = f"{path}: cannot read past line {line_base - 1}: {damage}"
            raise LogError(msg) from damage
        if final:
            return


def _refuse_what_is_no_candump(path: Path, data: bytes, frames: int, bad: list[BadLine]) -> None:
    """The start of a file: binary data, or bad lines and no frame, is no candump log."""
    if b"\0" in data[:4096]:
        raise LogError(f"{path}: not a candump log (binary data)")
    if frames == 0 and bad:
        b = bad[0]
        msg = f"{path}: not a candump log (line {b.line}: {b.reason}: {b.text[:60]!r})"
        raise LogError(msg)


def _whole_lines(data: bytes, final: bool) -> tuple[bytes, bytes, bytes]:
    """The whole lines of ``data``, and the piece of a line carried to the next read.

    The third value is that piece instead, when it is already longer than a line may be. At
    the end of the file everything is lines.
    """
    if final:
        return data, b"", b""
    cut = data.rfind(b"\n")
    lines, carry = (b"", data) if cut < 0 else (data[: cut + 1], data[cut + 1 :])
    if len(carry) > MAX_LINE_BYTES:
        return lines, b"", carry
    return lines, carry, b""


def _read(f: _Readable, size: int) -> tuple[bytes, Exception | None]:
    """Up to ``size`` bytes, and the error that stopped the read early (a damaged ``.gz``).

    Read in pieces, so that what was decompressed before the damage is not lost with it.
    """
    parts: list[bytes] = []
    got = 0
    while got < size:
        try:
            part = f.read1(min(size - got, 1 << 20))
        except (OSError, EOFError) as err:  # a truncated or corrupt .gz
            return b"".join(parts), err
        if not part:
            break
        parts.append(part)
        got += len(part)
    return b"".join(parts), None


class _Template:
    """Where the fields of one line shape are: every line of that length and shape shares it."""

    __slots__ = ("data", "dot", "flag", "hsh", "length", "rp", "sp1", "sp2")

    def __init__(self, line: bytes) -> None:
        m = _LINE.fullmatch(line)
        if m is None or m.group(5) != b"#" or m.group(6)[:1] == b"R" or b"_" in m.group(6):
            raise ValueError
        # Every character of the shape is checked: nothing after the data or the flag (trailing
        # blanks are not a shape: they would leave what other lines hold there unread), and
        # exactly one space before a flag.
        end = m.end(7) if m.group(7) is not None else m.end(6)
        if end != len(line) or (m.group(7) is not None and m.start(7) != m.end(6) + 1):
            raise ValueError
        self.length = len(line)
        self.dot = m.end(1)
        self.rp = m.end(2)
        self.sp1 = m.start(3) - 1
        self.sp2 = m.start(4) - 1
        self.hsh = m.start(5)
        self.data = (m.start(6), m.end(6))
        self.flag = m.group(7) is not None
        ident, data = m.group(4), m.group(6)
        digits = len(m.group(1)) + len(m.group(2))
        if (
            len(ident) not in (3, 8)
            or len(data) % 2
            or len(data) > 16
            or digits > 18
            or m.start(3) != self.rp + 2
            or m.start(4) != m.end(3) + 1
        ):
            raise ValueError


def parse_chunk(buf: bytes, line_base: int, on_bad: OnBad) -> tuple[FrameBatch, int]:  # noqa: PLR0915
    """Parse whole lines; return the frames and how many lines the chunk held.

    Lines are grouped by length; in each group, the lines that share the first line's shape
    (its separators in the same columns, every field of the right characters) are parsed as one
    matrix, column by column. The rest are parsed one at a time.
    """
    a = np.frombuffer(buf, np.uint8)
    nl = np.flatnonzero(a == 10)
    ends = nl if len(a) == 0 or a[-1] == 10 else np.append(nl, len(a))
    n = len(ends)
    if n == 0:
        return empty_batch(), 0
    starts = np.concatenate(([0], nl[: n - 1] + 1)).astype(np.intp)
    ends = ends.astype(np.intp)
    if b"\r" in buf:  # CRLF line ends (a search in C first: most logs have none)
        ends = ends - ((ends > starts) & (a[np.maximum(ends - 1, 0)] == 13))
    lengths = ends - starts

    t = np.zeros(n, np.float64)
    t_ns = np.zeros(n, np.int64)
    ident = np.zeros(n, np.uint64)
    data = np.zeros((n, 8), np.uint8)
    length = np.zeros(n, np.int16)
    eight = np.zeros(n, np.bool_)
    direction = np.zeros(n, np.int8)
    channel = np.zeros(n, np.int32)
    valid = np.zeros(n, np.bool_)
    names: list[str] = []

    # 16-bit keys sort by radix, in linear time (no line of a frame is that long).
    order = np.argsort(np.minimum(lengths, 32767).astype(np.int16), kind="stable")
    sorted_lengths = lengths[order]
    cuts = np.flatnonzero(np.diff(sorted_lengths)) + 1
    for rows in np.split(order, cuts):
        width = int(lengths[rows[0]])
        if width == 0:
            continue
        template = _template_of(buf, starts, ends, rows)
        if template is None:
            continue
        # Every line of the group at once, through a view of the chunk whose item k is the
        # ``width`` bytes from offset k: one gather of whole lines, a copy each, as items of
        # ``width`` bytes rather than rows of bytes or characters (docs/benchmarks.md).
        items = np.ndarray((len(a) - width + 1,), np.dtype((np.void, width)), buf, 0, (1,))
        g = items[starts[rows]].view(np.uint8).reshape(len(rows), width)
        hexed = _hex_fields(g, template)
        # The fields before the id column by column (all of them where the hex was not read).
        m = np.ascontiguousarray((g if hexed is None else g[:, : template.hsh + 1]).T)
        v = _digit_values(m, template, hexed is None)
        ok = _shape_ok(m, v, g, template, hexed is None)
        r = rows[ok]
        if not ok.all():
            m, v, g = m[:, ok], v[:, ok], g[ok]
            if hexed is not None:
                hexed = hexed[0][ok], hexed[1][ok]
        parsed = _fill(
            m, v, g, hexed, r, template, (t, t_ns), ident, data, length, eight, direction,
            channel, names,
        )  # fmt: skip
        valid[r[parsed]] = True
    valid &= ~(~eight & (ident > 0x7FF))  # a 3-digit id above 0x7FF is not a frame
    valid &= (ident & _OVER_29_BITS) == 0  # nor one with bits above the error flag (slow path)

    is_error = valid & eight & ((ident & CAN_ERR_FLAG) != 0)
    index = np.flatnonzero(valid)

    def kept(column: npt.NDArray[_T]) -> npt.NDArray[_T]:
        return column if len(index) == n else column[index]  # every line a frame: no copy

    batch = FrameBatch(
        t=kept(t),
        t_ns=kept(t_ns),
        channel=kept(channel),
        channels=names,
        arbitration_id=kept(np.where(is_error, ident & CAN_EFF_MASK, ident)).astype(np.uint32),
        is_extended=kept(valid & eight & ~is_error),
        is_remote=np.zeros(len(index), np.bool_),
        is_error=kept(is_error),
        is_fd=np.zeros(len(index), np.bool_),
        length=kept(length),
        data=kept(data),
        line=line_base + index.astype(np.int64),
        direction=kept(direction),
    )
    extra: list[tuple[int, float, str, int, bool, bool, bool, bool, bytes, int, int]] = []
    for i in np.flatnonzero((lengths > 0) & ~valid).tolist():
        text = buf[starts[i] : ends[i]]
        frame = _parse_line(text)
        if isinstance(frame, str):
            on_bad(BadLine(line_base + i, text.decode("ascii", "replace"), frame))
            continue
        extra.append((i, *frame))
    if extra:
        batch = _merge(batch, extra, line_base)
    return batch, n


def _template_of(
    buf: bytes, starts: npt.NDArray[np.intp], ends: npt.NDArray[np.intp], rows: npt.NDArray[np.intp]
) -> _Template | None:
    """The shape of the first few lines of a group that has one."""
    for i in rows[:4].tolist():
        try:
            return _Template(buf[starts[i] : ends[i]])
        except ValueError:
            continue
    return None


def _hex_fields(
    g: npt.NDArray[np.uint8], tp: _Template
) -> tuple[npt.NDArray[np.uint64], npt.NDArray[np.uint8]] | None:
    """The id and the data of every line of a group (``g``: a line a row), in C.

    ``binascii.unhexlify`` of the group's id columns and of its data columns: a call each for
    all the lines, checking every character. None when a line has something else there (then
    the group's lines are checked one by one, digit by digit).
    """
    k = g.shape[0]
    digits = tp.hsh - tp.sp2 - 1
    text = np.full((k, digits + digits % 2), ord("0"), np.uint8)  # an even count: "0" first
    text[:, digits % 2 :] = g[:, tp.sp2 + 1 : tp.hsh]
    d0, d1 = tp.data
    try:
        ident = binascii.unhexlify(text.data)
        data = binascii.unhexlify(np.ascontiguousarray(g[:, d0:d1]).data) if d1 > d0 else b""
    except binascii.Error:
        return None
    value = np.frombuffer(ident, ">u2" if digits == 3 else ">u4").astype(np.uint64)
    return value, np.frombuffer(data, np.uint8).reshape(k, (d1 - d0) // 2)


def _digit_values(m: npt.NDArray[np.uint8], tp: _Template, hex_too: bool) -> npt.NDArray[np.uint8]:
    """The value of every digit of the template's numbers (10 or more: not a digit there).

    The timestamp's decimal digits by a subtraction (what is not ``0``-``9`` wraps to 10 or
    more); ``hex_too``: the id's and the data's hex digits by a table lookup (255: not a hex
    digit). The other positions (the channel, the separators) are left unset: nothing reads a
    value there.
    """
    v = np.empty_like(m)
    np.subtract(m[1 : tp.rp], ord("0"), out=v[1 : tp.rp])  # the dot too: never read
    if hex_too:
        np.take(_HEX, m[tp.sp2 + 1 : tp.hsh], out=v[tp.sp2 + 1 : tp.hsh])
        d0, d1 = tp.data
        if d1 > d0:
            np.take(_HEX, m[d0:d1], out=v[d0:d1])
    return v


def _shape_ok(
    m: npt.NDArray[np.uint8],
    v: npt.NDArray[np.uint8],
    g: npt.NDArray[np.uint8],
    tp: _Template,
    hex_too: bool,
) -> npt.NDArray[np.bool_]:
    """Which lines of a group have the template's shape, every field well formed.

    ``m`` holds the lines column by column (one row per character position), ``v`` the value
    of every digit, ``g`` the lines as rows; ``hex_too``: the id and the data are checked here
    (else they were read whole, every character checked).
    """
    ok: npt.NDArray[np.bool_] = (
        (m[0] == ord("(")) & (m[tp.dot] == ord(".")) & (m[tp.rp] == ord(")"))
    )
    ok &= (m[tp.sp1] == 32) & (m[tp.sp2] == 32) & (m[tp.hsh] == ord("#"))
    ok &= v[1 : tp.dot].max(axis=0) < 10
    ok &= v[tp.dot + 1 : tp.rp].max(axis=0) < 10
    ok &= m[tp.sp1 + 1 : tp.sp2].min(axis=0) > 32
    d0, d1 = tp.data
    if hex_too:
        ok &= v[tp.sp2 + 1 : tp.hsh].max(axis=0) < 16
        if d1 > d0:
            ok &= v[d0:d1].max(axis=0) < 16
    if tp.flag:
        last = g[:, tp.length - 1]
        ok &= (g[:, d1] == 32) & ((last == ord("R")) | (last == ord("T")))
    return ok


def _number(v: npt.NDArray[np.uint8], base: int) -> npt.NDArray[np.float64]:
    """The digits (one row per position) of each line as a number: exact below 2**53."""
    # Digit by digit, not a matrix product: numpy's BLAS would leave its threads spinning on
    # the core the Parquet writers need (0.6 s of CPU in a million-frame decode).
    out = np.zeros(v.shape[1], np.float64)
    for row in v:
        out *= base
        out += row
    return out


def _fill(  # noqa: PLR0913, PLR0917 (the columns being filled)
    m: npt.NDArray[np.uint8],
    v: npt.NDArray[np.uint8],
    g: npt.NDArray[np.uint8],
    hexed: tuple[npt.NDArray[np.uint64], npt.NDArray[np.uint8]] | None,
    r: npt.NDArray[np.intp],
    tp: _Template,
    times: tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]],
    ident: npt.NDArray[np.uint64],
    data: npt.NDArray[np.uint8],
    length: npt.NDArray[np.int16],
    eight: npt.NDArray[np.bool_],
    direction: npt.NDArray[np.int8],
    channel: npt.NDArray[np.int32],
    names: list[str],
) -> npt.NDArray[np.bool_]:
    """Parse the lines of one shape, field by field; return those parsed (the rest: slow)."""
    if not len(r):
        return np.zeros(0, np.bool_)
    fl = tp.rp - tp.dot - 1
    scale = float(10**fl)
    # All the timestamp's digits as one integer, exact below 2**53 (the rest go to the slow
    # path, whose float() does it); one division by a power of ten then rounds correctly: the
    # double that float() of the text gives.
    whole, frac = _number(v[1 : tp.dot], 10), _number(v[tp.dot + 1 : tp.rp], 10)
    exact = whole * scale + frac
    t, t_ns = times
    t[r] = exact / scale
    # Nanoseconds from the digits, as integers (a fraction past 9 digits is cut to ns).
    to_ns = 10 ** (9 - fl) if fl <= 9 else 1
    frac_ns = frac.astype(np.int64) * to_ns if fl <= 9 else frac.astype(np.int64) // 10 ** (fl - 9)
    t_ns[r] = whole.astype(np.int64) * 1_000_000_000 + frac_ns
    width = tp.hsh - tp.sp2 - 1
    eight[r] = width == 8
    d0, d1 = tp.data
    if hexed is None:
        ident[r] = _number(v[tp.sp2 + 1 : tp.hsh], 16).astype(np.uint64)
        data[r, : (d1 - d0) // 2] = ((v[d0:d1:2] << 4) | v[d0 + 1 : d1 : 2]).T
    else:
        ident[r] = hexed[0]
        size = (d1 - d0) // 2
        if size:  # eight bytes a frame as one 64-bit word: a scatter of words, not of bytes
            words = hexed[1] if size == 8 else np.zeros((len(r), 8), np.uint8)
            if size < 8:
                words[:, :size] = hexed[1]
            data.view("<u8")[r, 0] = np.ascontiguousarray(words).view("<u8")[:, 0]
    length[r] = (d1 - d0) // 2
    if tp.flag:
        direction[r] = np.where(g[:, tp.length - 1] == ord("R"), RX, TX)
    chars = m[tp.sp1 + 1 : tp.sp2]
    cw = chars.shape[0]
    if cw <= 8:  # a name in one integer: unique() on integers is fast
        packed = np.zeros((len(r), 8), np.uint8)
        packed[:, :cw] = chars.T
        keys = packed.view("<u8").ravel()
        if (keys == keys[0]).all():  # one channel (most logs): no sort
            codes, inverse = keys[:1], np.zeros(len(keys), np.intp)
        else:
            codes, inverse = np.unique(keys, return_inverse=True)
        found = [int(c).to_bytes(8, "little")[:cw] for c in codes]
    else:
        uniq, inverse = np.unique(chars.T, axis=0, return_inverse=True)
        found = [bytes(u) for u in uniq]
    lookup = []
    for raw in found:
        name = raw.decode("ascii", "replace")
        if name not in names:
            names.append(name)
        lookup.append(names.index(name))
    channel[r] = np.asarray(lookup, np.int32)[inverse.ravel()]
    # Past 2**53 the digits are not exact in a double; past MAX_NS_SECONDS the nanoseconds are
    # not an int64: both go to the slow path.
    fits: npt.NDArray[np.bool_] = (exact < 2**53) & (whole <= MAX_NS_SECONDS)
    return fits


def _parse_line(  # noqa: PLR0911, PLR0912 (one return per reason a line is refused)
    text: bytes,
) -> tuple[float, str, int, bool, bool, bool, bool, bytes, int, int] | str:
    """One line the fast path did not take: the frame, or why it is not one."""
    m = _LINE.fullmatch(text)
    if m is None:
        return "not a candump line"
    whole, frac, channel, ident_text, sep, body, flag = m.groups()
    t = float(whole + b"." + frac)
    if int(whole) > MAX_NS_SECONDS:
        return "a timestamp past 9223372035 s (April 2262: nanoseconds past 64 bits)"
    ident = int(ident_text, 16)
    if len(ident_text) == 3:
        if ident > 0x7FF:
            return "a 3-digit id above 0x7FF"
        extended = error = False
    elif len(ident_text) == 8:
        if ident & _OVER_29_BITS:
            return f"the id {ident_text.decode()} has bits above the 29 of an extended id"
        error = bool(ident & CAN_ERR_FLAG)
        extended = not error
        ident &= CAN_EFF_MASK
    else:
        return "the id must have 3 or 8 hex digits"
    remote = fd = False
    if sep == b"##":
        if not body or _HEX[body[0]] > 15:
            return "CAN FD data without its flags digit"
        body = body[1:]
        fd = True
    if not fd and body[:1] == b"R":
        remote = True
        dlc, _, raw_dlc = body[1:].partition(b"_")
        if dlc and not (len(dlc) == 1 and dlc.isdigit() and int(dlc) <= 8):
            return "a remote frame's length must be one digit 0-8"
        # can-utils' R8_<raw DLC 9-F>: a length of 8 with the raw DLC the controller sent.
        if b"_" in body and (
            dlc != b"8" or len(raw_dlc) != 1 or _HEX[raw_dlc[0]] not in range(9, 16)
        ):
            return "a remote frame's raw DLC follows a length of 8 and is one hex digit 9-F"
        data = bytes(int(dlc) if dlc else 0)
    else:
        if not fd and b"_" in body:  # len8_dlc: 8 bytes and the raw DLC after an underscore
            body, _, dlc = body.partition(b"_")
            if len(body) != 16 or len(dlc) != 1 or _HEX[dlc[0]] > 15:
                return "a raw DLC suffix needs 8 data bytes and one hex digit"
        if not _HEXDATA.fullmatch(body):
            return "the data must be pairs of hex digits"
        data = bytes.fromhex(body.decode("ascii"))
        if fd and len(data) not in FD_LENGTHS:
            return f"{len(data)} bytes is not a CAN FD length"
        if not fd and len(data) > 8:
            return "more than 8 data bytes in a classic frame"
    channel_name = channel.decode("ascii", "replace")
    ns = int(whole) * 1_000_000_000 + int((frac + b"000000000")[:9])
    return (t, channel_name, ident, extended, remote, error, fd, data, _dir(flag), ns)


def _dir(flag: bytes | None) -> int:
    return {b"R": RX, b"T": TX}.get(flag or b"", 0)


def _merge(
    batch: FrameBatch,
    extra: list[tuple[int, float, str, int, bool, bool, bool, bool, bytes, int, int]],
    line_base: int,
) -> FrameBatch:
    """The fast rows and the others, back in line order."""
    width = max(8, *(len(e[8]) for e in extra))
    names = list(batch.channels)
    codes = {name: i for i, name in enumerate(names)}
    m = len(extra)
    data = np.zeros((m, width), np.uint8)
    channel = np.zeros(m, np.int32)
    for k, e in enumerate(extra):
        code = codes.setdefault(e[2], len(codes))
        if code == len(names):
            names.append(e[2])
        channel[k] = code
        data[k, : len(e[8])] = np.frombuffer(e[8], np.uint8)
    fast_data = batch.data
    if width > fast_data.shape[1]:
        fast_data = np.pad(fast_data, ((0, 0), (0, width - fast_data.shape[1])))
    line = np.concatenate((batch.line, np.array([line_base + e[0] for e in extra], np.int64)))
    order = np.argsort(line, kind="stable")

    def cat(
        fast: npt.NDArray[np.generic], slow: list[object], dtype: type
    ) -> npt.NDArray[np.generic]:
        return np.concatenate((fast, np.array(slow, dtype)))[order]

    return FrameBatch(
        t=cat(batch.t, [e[1] for e in extra], np.float64),
        t_ns=cat(
            batch.t_ns if batch.t_ns is not None else np.zeros(0, np.int64),
            [e[10] for e in extra],
            np.int64,
        ),
        channel=np.concatenate((batch.channel, channel))[order],
        channels=names,
        arbitration_id=cat(batch.arbitration_id, [e[3] for e in extra], np.uint32),
        is_extended=cat(batch.is_extended, [e[4] for e in extra], np.bool_),
        is_remote=cat(batch.is_remote, [e[5] for e in extra], np.bool_),
        is_error=cat(batch.is_error, [e[6] for e in extra], np.bool_),
        is_fd=cat(batch.is_fd, [e[7] for e in extra], np.bool_),
        length=cat(batch.length, [len(e[8]) for e in extra], np.int16),
        data=np.concatenate((fast_data, data))[order],
        line=line[order],
        direction=cat(batch.direction, [e[9] for e in extra], np.int8),
    )
