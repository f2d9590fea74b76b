"""A decoder compiled from a cantools database: whole columns of frames at once, exactly.

For each message of at most 8 bytes the signals become shifts and masks on the frame as one
64-bit word (little-endian for Intel signals, big-endian for Motorola), then sign extension,
IEEE floats, and the scaling that cantools applies — the same conversion objects
(``BaseConversion.factory``), the same operations in the same order, so every value equals
``Message.decode(data, decode_choices=False)``: integers stay integers (int64/uint64, Python
ints past 64 bits), scaled values are the same doubles. Simple multiplexing (one multiplexer
signal) is vectorized: a signal is present where the multiplexer's value is one of its ids, and
a frame whose value is none of them is an error, as cantools says. Messages longer than 8 bytes,
nested multiplexers and containers are decoded frame by frame with cantools itself.

Frames shorter than their message are errors (cantools' "Wrong data size"); longer ones are cut
to the message's length, as cantools' ``decode_message`` does (``strict_length``: refused, as
the ``cantools decode`` command line does).

J1939 (a message whose ``VFrameFormat`` is ``J1939PG``, every message of a DBC whose
``ProtocolType`` is ``J1939``, or every extended message with ``j1939=True``): a frame matches
by its parameter group number, whatever its priority and source address and, for PDU1 (PF below
240), its destination; ``source_address`` and ``destination_address`` (255, global, for PDU2)
are columns beside the signals. Multi-packet transport (BAM, CMDT) is not reassembled: a
message longer than 8 bytes is matched only by frames of its own length.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import cantools
import numpy as np
import numpy.typing as npt
from cantools.database.conversion import (
    BaseConversion,
    IdentityConversion,
    LinearIntegerConversion,
)

from vigateway.replay.columns import FrameBatch

Column = npt.NDArray[Any]


@dataclass
class Decoded:
    """The frames of one message in a batch.

    Row numbers in the batch, then one column per signal; ``present`` masks a column that
    multiplexing leaves out of some frames.
    """

    message: str
    frame_id: int
    rows: npt.NDArray[np.intp]
    columns: dict[str, Column]
    present: dict[str, npt.NDArray[np.bool_]] = field(default_factory=dict)


@dataclass
class _Signal:
    name: str
    shift: int
    mask: np.uint64
    big_endian: bool
    length: int
    signed: bool
    is_float: bool
    conversion: BaseConversion
    mux_ids: frozenset[int] | None


class _Message:
    def __init__(self, message: cantools.database.Message) -> None:
        self.message = message
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.signals = [_compile(s) for s in message.signals]
        multiplexers = [s for s in message.signals if s.is_multiplexer]
        self.mux: str | None = multiplexers[0].name if multiplexers else None
        # The multiplexer values cantools accepts: every signal's ids, and the multiplexer's
        # own choices (a value with no signals of its own).
        ids = {i for s in message.signals for i in (s.multiplexer_ids or ())}
        if multiplexers and multiplexers[0].choices:
            ids |= {int(k) for k in multiplexers[0].choices}
        self.mux_ids = np.array(sorted(ids), np.int64)
        self.vectorized = (
            self.length <= 8
            and not message.is_container
            and len(multiplexers) <= 1
            and all(s.multiplexer_ids is None for s in multiplexers)
            and all(s.multiplexer_signal in (None, self.mux) for s in message.signals)
            and self._layout_ok()
        )

    def _layout_ok(self) -> bool:
        """No signal past the message's length, none overlapping another it appears with.

        cantools cannot unpack those ("unpacking failed"); they go frame by frame, to cantools.
        """
        fixed = 0
        branches: dict[int, int] = {}
        for s in self.signals:
            bits = _bits(s)
            if bits >> (8 * self.length):
                return False
            if s.mux_ids is None:
                if fixed & bits:
                    return False
                fixed |= bits
                continue
            for i in s.mux_ids:
                if branches.get(i, 0) & bits:
                    return False
                branches[i] = branches.get(i, 0) | bits
        return not any(fixed & b for b in branches.values())


def _bits(s: _Signal) -> int:
    """The signal's bits, numbered byte * 8 + bit (bit 0 the least significant)."""
    out = 0
    for k in range(s.shift, s.shift + s.length):
        out |= 1 << ((7 - k // 8) * 8 + k % 8 if s.big_endian else k)
    return out


_EXTENDED = 0x80000000


def _key(frame_id: int, extended: bool) -> int:
    return frame_id | _EXTENDED if extended or frame_id > 0x7FF else frame_id


def pgn(frame_id: Any) -> Any:  # noqa: ANN401 (an int or a numpy array of them)
    """A 29-bit id's parameter group number: no priority, no source, no PDU1 destination."""
    pf = (frame_id >> 16) & 0xFF
    pdu1 = pf < 240
    ps = (frame_id >> 8) & 0xFF
    base = (frame_id >> 8) & 0x3FF00  # reserved, data page and PF
    return base | (ps * (1 - pdu1) if isinstance(pdu1, bool) else np.where(pdu1, 0, ps))


def _is_j1939(db: cantools.database.can.Database, m: cantools.database.can.Message) -> bool:
    dbc = getattr(db, "dbc", None)
    protocol = dbc.attributes.get("ProtocolType") if dbc is not None else None
    value = getattr(protocol, "value", None)
    return m.is_extended_frame and (m.protocol == "j1939" or value == "J1939")


def _compile(signal: cantools.database.Signal) -> _Signal:
    big = signal.byte_order == "big_endian"
    if big:
        msb = 8 * (signal.start // 8) + (7 - signal.start % 8)  # from the first byte's MSB
        shift = 64 - msb - signal.length
    else:
        shift = signal.start
    conversion = BaseConversion.factory(
        scale=signal.scale, offset=signal.offset, choices=None, is_float=signal.is_float
    )
    mux_ids = frozenset(signal.multiplexer_ids) if signal.multiplexer_ids is not None else None
    return _Signal(
        name=signal.name,
        shift=shift,
        mask=np.uint64((1 << signal.length) - 1),
        big_endian=big,
        length=signal.length,
        signed=signal.is_signed,
        is_float=signal.is_float,
        conversion=conversion,
        mux_ids=mux_ids,
    )


def _addresses(decoded: Decoded, batch: FrameBatch) -> None:
    """A J1939 message's source and destination addresses as two more columns."""
    ids = batch.arbitration_id[decoded.rows].astype(np.int64)
    pdu1 = ((ids >> 16) & 0xFF) < 240
    for name, column in (
        ("source_address", ids & 0xFF),
        ("destination_address", np.where(pdu1, (ids >> 8) & 0xFF, 0xFF)),
    ):
        taken = name in decoded.columns
        decoded.columns[f"j1939_{name}" if taken else name] = column


class Decoder:
    """Decodes batches of frames against a database; counts what it could not decode."""

    def __init__(
        self,
        db: cantools.database.can.Database,
        *,
        messages: set[str] | None = None,
        signals: set[str] | None = None,
        strict_length: bool = False,
        j1939: bool = False,
    ) -> None:
        chosen = [m for m in db.messages if messages is None or m.name in messages]
        self.strict_length = strict_length
        """Refuse frames longer than their message too (as the ``cantools decode`` CLI does)."""
        self._chosen = {_key(m.frame_id, m.is_extended_frame): m for m in chosen}
        self._keys = np.array(sorted(self._chosen), np.uint64)
        # A standard id's code (its key's place in ``_keys``; len(_keys): none has it).
        self._standard = np.full(
            0x800, len(self._keys), np.uint16 if len(self._keys) < 2**16 - 1 else np.intp
        )
        standard = self._keys[self._keys < 0x800]
        self._standard[standard] = np.arange(len(standard))
        pgn_matched = [m for m in chosen if _is_j1939(db, m) or (j1939 and m.is_extended_frame)]
        # A PGN the DBC gives twice (one message per source): a frame of another source decodes
        # as the first of them, each exact id as its own.
        by_pgn: dict[int, int] = {}
        for m in pgn_matched:
            by_pgn.setdefault(int(pgn(m.frame_id)), _key(m.frame_id, extended=True))
        self._pgns = np.array(sorted(by_pgn), np.uint64)
        self._pgn_codes = np.searchsorted(self._keys, [by_pgn[p] for p in sorted(by_pgn)])
        self._j1939_keys = frozenset(_key(m.frame_id, extended=True) for m in pgn_matched)
        self.messages: dict[int, _Message] = {}
        """The messages compiled so far: each on its first frame (a short log of a large DBC
        compiles a few of its hundreds)."""
        self.signals = signals
        self.counts: Counter[str] = Counter()
        """frames, decoded, unknown_id, remote, error_frame, and errors per message."""

    def decode(self, batch: FrameBatch) -> list[Decoded]:
        """Every frame of the batch that a chosen message knows, by message."""
        self.counts["frames"] += len(batch)
        plain = ~batch.is_remote & ~batch.is_error
        self.counts["remote"] += int(batch.is_remote.sum())
        self.counts["error_frame"] += int(batch.is_error.sum())
        # cantools' lookup: an extended frame, or any id above 0x7FF, matches extended messages.
        ids = batch.arbitration_id.astype(np.uint64)
        ids = np.where(batch.is_extended | (ids > 0x7FF), ids | np.uint64(_EXTENDED), ids)
        rows_all = np.flatnonzero(plain)
        # Group the frames by message: each frame's place among the chosen messages' sorted
        # keys (one past the last: none has its id), sorted by radix.
        codes = self._codes(ids[rows_all])
        if len(self._pgns):
            self._by_pgn(codes, ids[rows_all])
        order = rows_all[np.argsort(codes, kind="stable")]
        sizes = np.bincount(codes, minlength=len(self._keys) + 1)
        ends = np.cumsum(sizes).tolist()
        self.counts["unknown_id"] += int(sizes[-1])
        out: list[Decoded] = []
        # Each frame's first 8 bytes as one 64-bit word, for the whole batch at once: a
        # message's frames are then a gather of words, not of rows of bytes (docs/benchmarks.md).
        words = np.ascontiguousarray(batch.data[:, :8]).view("<u8").ravel()
        for code in np.flatnonzero(sizes[:-1]).tolist():
            rows = order[ends[code] - int(sizes[code]) : ends[code]]
            key = int(self._keys[code])
            decoded = self._message(self._compiled(key), batch, rows, words)
            if decoded is not None:
                if key in self._j1939_keys:
                    _addresses(decoded, batch)
                out.append(decoded)
        return out

    def _codes(self, ids: npt.NDArray[np.uint64]) -> npt.NDArray[Any]:
        """Each id's place among the chosen messages' sorted keys; one past the last: unknown.

        Standard ids by a table of 2,048 (one gather: ``np.unique`` sorted the 64-bit ids, 5.8
        ms a chunk of 190,000 frames), extended ones by a binary search of the keys.
        """
        keys, table = self._keys, self._standard
        standard = ids < len(table)
        if standard.all():
            return table[ids]
        codes = np.full(len(ids), len(keys), table.dtype)
        codes[standard] = table[ids[standard]]
        extended = np.flatnonzero(~standard)
        if len(keys):
            at = np.searchsorted(keys, ids[extended])
            found = keys[np.minimum(at, len(keys) - 1)] == ids[extended]
            codes[extended[found]] = at[found]
        return codes

    def _by_pgn(self, codes: npt.NDArray[Any], ids: npt.NDArray[np.uint64]) -> None:
        """The extended frames no id matched, matched by their PGN (in place)."""
        unknown = np.flatnonzero((codes == len(self._keys)) & (ids > 0x7FF))
        if not len(unknown):
            return
        pgns = pgn(ids[unknown] & np.uint64(0x1FFFFFFF))
        at = np.minimum(np.searchsorted(self._pgns, pgns), len(self._pgns) - 1)
        found = self._pgns[at] == pgns
        codes[unknown[found]] = self._pgn_codes[at[found]]

    def _compiled(self, key: int) -> _Message:
        message = self.messages.get(key)
        if message is None:
            message = self.messages[key] = _Message(self._chosen[key])
        return message

    def _message(
        self,
        m: _Message,
        batch: FrameBatch,
        rows: npt.NDArray[np.intp],
        words: npt.NDArray[np.uint64],
    ) -> Decoded | None:
        short = batch.length[rows] < m.length
        if short.any():
            self.counts[f"short_{m.name}"] += int(short.sum())
            rows = rows[~short]
        if self.strict_length:
            long = batch.length[rows] > m.length
            if long.any():
                self.counts[f"long_{m.name}"] += int(long.sum())
                rows = rows[~long]
        if not len(rows):
            return None
        if not m.vectorized:
            return self._one_by_one(m, batch, rows)
        little = words[rows]
        big = little.byteswap() if any(s.big_endian for s in m.signals) else little
        raw = {s.name: _raw(s, big if s.big_endian else little) for s in m.signals}
        present: dict[str, npt.NDArray[np.bool_]] = {}
        odd: Decoded | None = None
        if m.mux is not None:
            mux = raw[m.mux]
            ok = np.isin(mux, m.mux_ids)
            if not ok.all():
                # A value cantools has no branch for: cantools decides (almost always an error).
                odd = self._one_by_one(m, batch, rows[~ok])
                rows = rows[ok]
                if not len(rows):
                    return odd  # none left here: no table of no rows
                raw = {k: v[ok] for k, v in raw.items()}
                mux = raw[m.mux]
            for s in m.signals:
                if s.mux_ids is not None:
                    present[s.name] = np.isin(mux, np.fromiter(s.mux_ids, np.int64))
        chosen = [s for s in m.signals if self.signals is None or s.name in self.signals]
        columns = {s.name: _scaled(s, raw[s.name]) for s in chosen}
        self.counts["decoded"] += len(rows)
        kept = {k: v for k, v in present.items() if k in columns}
        decoded = Decoded(m.name, m.frame_id, rows, columns, kept)
        return decoded if odd is None else _merge(decoded, odd)

    def _one_by_one(
        self, m: _Message, batch: FrameBatch, rows: npt.NDArray[np.intp]
    ) -> Decoded | None:
        names = [
            s.name for s in m.message.signals if self.signals is None or s.name in self.signals
        ]
        values: dict[str, list[Any]] = {n: [] for n in names}
        kept = []
        for i in rows.tolist():
            data = bytes(batch.data[i, : batch.length[i]])
            try:
                decoded = m.message.decode(data, decode_choices=False)
            except (cantools.database.DecodeError, ValueError, KeyError):
                self.counts[f"refused_{m.name}"] += 1
                continue
            assert isinstance(decoded, dict)  # noqa: S101 (not a container: decode_containers is off)
            kept.append(i)
            for n in names:
                values[n].append(decoded.get(n))
        if not kept:
            return None
        self.counts["decoded"] += len(kept)
        columns: dict[str, Column] = {}
        present: dict[str, npt.NDArray[np.bool_]] = {}
        for n in names:
            mask = np.array([v is not None for v in values[n]], np.bool_)
            columns[n] = _column([0 if v is None else v for v in values[n]])
            if not mask.all():
                present[n] = mask
        return Decoded(m.name, m.frame_id, np.array(kept, np.intp), columns, present)


def _merge(a: Decoded, b: Decoded) -> Decoded:
    """Two decodings of one message's frames, back in frame order."""
    rows = np.concatenate((a.rows, b.rows))
    order = np.argsort(rows, kind="stable")
    n_a, n_b = len(a.rows), len(b.rows)
    columns: dict[str, Column] = {}
    present: dict[str, npt.NDArray[np.bool_]] = {}
    for name in [*a.columns, *(n for n in b.columns if n not in a.columns)]:  # signal order
        ca = a.columns.get(name, np.zeros(n_a, np.int64))
        cb = b.columns.get(name, np.zeros(n_b, np.int64))
        if ca.dtype != cb.dtype:
            ca, cb = ca.astype(object), cb.astype(object)
        columns[name] = np.concatenate((ca, cb))[order]
        pa = a.present.get(name, np.full(n_a, name in a.columns))
        pb = b.present.get(name, np.full(n_b, name in b.columns))
        mask = np.concatenate((pa, pb))[order]
        if not mask.all():
            present[name] = mask
    return Decoded(a.message, a.frame_id, rows[order], columns, present)


def _column(values: list[Any]) -> Column:
    """A column of cantools values: int64/uint64 or float64 where exact, else Python objects."""
    if all(type(v) is int for v in values):
        if all(-(2**63) <= v < 2**63 for v in values):
            return np.array(values, np.int64)
        if all(0 <= v < 2**64 for v in values):
            return np.array(values, np.uint64)
        return np.array(values, object)
    if all(type(v) is float for v in values):
        return np.array(values, np.float64)
    return np.array(values, object)


def _raw(s: _Signal, word: npt.NDArray[np.uint64]) -> Column:
    """The raw value of a signal in every frame: int64 (uint64 for unsigned 64 bits), float64."""
    bits = (word >> np.uint64(s.shift)) & s.mask
    if s.is_float:
        if s.length == 32:
            with np.errstate(invalid="ignore"):  # a signalling NaN stays a NaN, quietly
                return bits.astype(np.uint32).view(np.float32).astype(np.float64)
        return bits.view(np.float64)
    if s.signed:
        if s.length == 64:
            return bits.view(np.int64)
        # Two's complement: (b ^ 2**(L-1)) - 2**(L-1) is b - 2**L where the sign bit is set,
        # b where it is not, modulo 2**64: as int64, the signed value.
        sign = np.uint64(1 << (s.length - 1))
        bits ^= sign
        bits -= sign
        return bits.view(np.int64)
    if s.length == 64:
        return bits
    return bits.view(np.int64)  # below 2**63: the same bits as int64


def _scaled(s: _Signal, raw: Column) -> Column:  # noqa: PLR0911 (one per conversion kind)
    """The ``raw_to_scaled`` of cantools on a column, operation for operation."""
    conv = s.conversion
    if isinstance(conv, IdentityConversion):
        return raw
    scale, offset = conv.scale, conv.offset
    if isinstance(conv, LinearIntegerConversion):
        # Python ints: exact whatever the size; int64 while it cannot overflow.
        bound = (1 << s.length) * abs(scale) + abs(offset)
        if bound < 2**63 and raw.dtype != np.uint64:
            return raw * np.int64(scale) + np.int64(offset)
        return np.array([int(v) * scale + offset for v in raw.tolist()], object)
    if s.is_float:
        with np.errstate(invalid="ignore", over="ignore"):  # NaN and inf scale as in Python
            return raw * float(scale) + float(offset)
    if isinstance(scale, int):
        # int * int is exact in Python, then one conversion to float for the float offset.
        if (1 << s.length) * abs(scale) < 2**63 and raw.dtype != np.uint64:
            product = raw * np.int64(scale)
            return product.astype(np.float64) + float(offset)
        return np.array([float(int(v) * scale) + offset for v in raw.tolist()], np.float64)
    # The int64 -> float64 conversion inside the product (as astype does it), one pass fewer.
    scaled = np.multiply(raw, float(scale), dtype=np.float64)
    scaled += float(offset)
    return scaled
