"""The candump reader: every line shape, against python-can's reader where both read it."""

from __future__ import annotations

from pathlib import Path

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vigateway.replay.candump import _parse_line, parse_chunk, read_candump
from vigateway.replay.columns import RX, TX, BadLine

LINES = [
    "(1733000000.000100) can0 123#DEADBEEF",  # classic
    "(1733000000.000200) can0 12345678#0102",  # extended
    "(1733000000.000300) can0 123#",  # no data
    "(1733000000.000400) can0 123#R",  # remote
    "(1733000000.000500) can0 123#R5",  # remote with a length
    "(1733000000.000600) can0 123##1" + "AA" * 12,  # CAN FD, 12 bytes
    "(1733000000.000700) can0 20000080#0000000000000000",  # an error frame
    "(1733000000.123456789) can0 123#01",  # nanoseconds: past 53 bits, the slow path
    "(1733000000.000800) longchannelname0 123#01",  # a channel name longer than 8
    "(1733000000.000900) can0 7FF#0102030405060708 T",  # a direction flag
]


def test_every_shape_as_python_can_reads_it(tmp_path: Path) -> None:
    log = tmp_path / "shapes.log"
    log.write_text("\n".join(LINES) + "\n")
    ours = list(read_candump(log))
    frames = [(b, i) for b in ours for i in range(len(b))]
    theirs = list(can.CanutilsLogReader(str(log)))
    assert len(frames) == len(theirs) == len(LINES)
    for (b, i), m in zip(frames, theirs, strict=True):
        assert b.t[i] == m.timestamp
        assert bool(b.is_error[i]) == m.is_error_frame
        if m.is_error_frame:
            # python-can keeps no error class; ours keeps it in the id, as SocketCAN gives it.
            assert int(b.arbitration_id[i]) == 0x80
            continue
        assert int(b.arbitration_id[i]) == m.arbitration_id
        assert bool(b.is_extended[i]) == m.is_extended_id
        assert bool(b.is_remote[i]) == m.is_remote_frame
        assert bool(b.is_error[i]) == m.is_error_frame
        assert bool(b.is_fd[i]) == m.is_fd
        assert b.channels[b.channel[i]] == m.channel
        if not m.is_remote_frame:
            assert bytes(b.data[i, : b.length[i]]) == bytes(m.data)
        else:
            assert b.length[i] == m.dlc


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("garbage", "not a candump line"),
        ("(1733000000.0001) can0 12#01", "the id must have 3 or 8 hex digits"),
        ("(1733000000.0001) can0 800#01", "a 3-digit id above 0x7FF"),
        ("(1733000000.0001) can0 123#010", "the data must be pairs of hex digits"),
        ("(1733000000.0001) can0 123#0102030405060708AA", "more than 8 data bytes"),
        ("(1733000000.0001) can0 123##1" + "AA" * 9, "9 bytes is not a CAN FD length"),
        ("(1733000000.0001) can0 123##", "CAN FD data without its flags digit"),
        ("(1733000000.0001) can0 123#R9", "a remote frame's length must be one digit 0-8"),
        ("(1733000000.0001) can0 123#01_9", "a raw DLC suffix needs 8 data bytes"),
        ("(1733000000.0001) can0 123#0G", "the data must be pairs of hex digits"),
    ],
)
def test_bad_lines_are_reported_with_their_number_and_reason(line: str, reason: str) -> None:
    bad: list[BadLine] = []
    good = "(1733000000.000100) can0 123#01"
    batch, lines = parse_chunk(f"{good}\n{line}\n{good}\n".encode(), 10, bad.append)
    assert lines == 3
    assert len(batch) == 2
    assert batch.line.tolist() == [10, 12]
    assert len(bad) == 1
    assert bad[0].line == 11
    assert bad[0].reason.startswith(reason)


def test_a_raw_dlc_suffix_keeps_the_eight_bytes() -> None:
    batch, _ = parse_chunk(b"(1733000000.0001) can0 123#0102030405060708_9\n", 1, print)
    assert bytes(batch.data[0, : batch.length[0]]) == bytes(range(1, 9))


def test_direction_flags_and_mixed_lengths_in_one_chunk() -> None:
    text = (
        "(1733000000.000100) can0 123#01 R\n"
        "(1733000000.000200) can0 123#0102 T\n"
        "(1733000000.000300) can1 7FF#0102030405060708\n"
        "(1733000000.000400) can0 123#01 R\n"
    )
    batch, _ = parse_chunk(text.encode(), 1, lambda bad: None)
    assert batch.direction.tolist() == [RX, TX, 0, RX]
    assert batch.length.tolist() == [1, 2, 8, 1]
    assert [batch.channels[c] for c in batch.channel] == ["can0", "can0", "can1", "can0"]
    assert batch.line.tolist() == [1, 2, 3, 4]  # log order, though parsed by length


def test_chunks_split_at_line_ends_and_number_lines_across_them(tmp_path: Path) -> None:
    log = tmp_path / "long.log"
    lines = [f"(1733000000.{k:06d}) can0 123#{k % 256:02X}" for k in range(5000)]
    lines[3000] = "broken"
    log.write_text("\n".join(lines) + "\n")
    bad: list[BadLine] = []
    batches = list(read_candump(log, on_bad=bad.append, chunk_bytes=4096))
    assert len(batches) > 10
    assert sum(len(b) for b in batches) == 4999
    assert [x.line for x in bad] == [3001]
    data = [int(b.data[i, 0]) for b in batches for i in range(len(b))]
    assert data == [k % 256 for k in range(5000) if k != 3000]


@pytest.mark.parametrize("size", [5_000, 4096 * 3 + 17, 2_000_000])
@pytest.mark.parametrize("where", ["middle", "last"])
def test_an_overlong_line_is_one_bad_line_and_the_rest_is_read(
    tmp_path: Path, size: int, where: str
) -> None:
    # A 300 MB line once cost 10-16 s and 750 MB: each read copied the carried piece again.
    log = tmp_path / "huge.log"
    lines = [f"(1733000000.{k:06d}) can0 123#{k % 256:02X}" for k in range(3000)]
    at = 1500 if where == "middle" else 2999
    lines[at] = "(1733000000.000000) can0 123#" + "A" * size
    log.write_text("\n".join(lines) + ("\n" if where == "middle" else ""))
    bad: list[BadLine] = []
    batches = list(read_candump(log, on_bad=bad.append, chunk_bytes=4096))
    assert [x.line for x in bad] == [at + 1]
    if size > 2 * 4096:  # never held whole: refused for its length as it streams by
        assert bad[0].reason == "longer than 4096 bytes: not a candump line"
    data = [int(b.data[i, 0]) for b in batches for i in range(len(b))]
    assert data == [k % 256 for k in range(3000) if k != at]
    numbers = [int(b.line[i]) for b in batches for i in range(len(b))]
    assert numbers == [k + 1 for k in range(3000) if k != at]  # the lines after keep theirs


def _parse(*lines: str) -> tuple[list[tuple[int, bool, int, bytes, int]], list[BadLine]]:
    bad: list[BadLine] = []
    batch, _ = parse_chunk(("\n".join(lines) + "\n").encode(), 1, bad.append)
    frames = [
        (
            int(batch.line[i]),
            bool(batch.is_remote[i]),
            int(batch.length[i]),
            bytes(batch.data[i, : batch.length[i]]),
            int(batch.direction[i]),
        )
        for i in range(len(batch))
    ]
    return frames, bad


@pytest.mark.parametrize("first", ["(1.0) x 4C4# ", "(1.0) x 4C4#  ", "(1.0) x 4C4#00\t"])
def test_a_first_line_with_trailing_blanks_is_no_shape_for_the_others(first: str) -> None:
    # Every line of the same length as the first: each read as what it is, or refused.
    width = len(first)
    others = {
        "4FE#R": (True, 0, b"", 0),  # a remote frame, not a 0-byte data frame
        "4C4#00 T": (False, 1, b"\x00", TX),  # the direction flag kept
        "4C4#0011": (False, 2, b"\x00\x11", 0),
    }
    lines = [first]
    for body in others:
        line = f"(0.0) x {body}"
        lines.append(line + " " * (width - len(line)) if len(line) < width else line)
    frames, bad = _parse(*lines)
    assert bad == []
    got = {lines[f[0] - 1].split()[2]: f[1:] for f in frames}
    for body, want in others.items():
        if len(f"(0.0) x {body}") <= width:
            assert got[body.split()[0]] == want, body


@pytest.mark.parametrize("body", ["4C4#001", "4C4#00Z", "4C4#00#"])
def test_a_line_of_the_first_ones_length_is_checked_to_its_end(body: str) -> None:
    frames, bad = _parse("(1.0) x 4C4#00 ", f"(1.0) x {body}")  # both 15 characters
    assert [f[:4] for f in frames] == [(1, False, 1, b"\x00")]
    assert [b.line for b in bad] == [2]


def test_a_flag_after_a_first_line_with_two_trailing_blanks_is_kept() -> None:
    frames, bad = _parse("(1.0) x 4C4#00  ", "(1.0) x 4C4#00 T")  # both 16 characters
    assert bad == []
    assert [f[4] for f in frames] == [0, TX]


def test_a_remote_frame_with_a_raw_dlc() -> None:
    frames, bad = _parse("(1.0) can0 123#R8_9", "(1.0) can0 123#R8_F", "(1.0) can0 123#R")
    assert bad == []
    assert [(f[1], f[2]) for f in frames] == [(True, 8), (True, 8), (True, 0)]
    _, bad = _parse("(1.0) can0 123#R7_9", "(1.0) can0 123#R8_8", "(1.0) can0 123#R8_")
    assert [b.line for b in bad] == [1, 2, 3]
    assert all("raw DLC" in b.reason for b in bad)


def test_a_log_of_remote_frames_with_raw_dlcs_is_a_log(tmp_path: Path) -> None:
    log = tmp_path / "rtr.log"
    log.write_text("(1.0) can0 123#R8_9\n(2.0) can0 124#R8_A\n")
    (batch,) = read_candump(log)
    assert batch.arbitration_id.tolist() == [0x123, 0x124]
    assert batch.is_remote.all()


@pytest.mark.parametrize("ident", ["40000123", "80000123", "C0000000", "FFFFFFFF", "60000001"])
def test_an_id_over_29_bits_is_refused_with_its_line(ident: str) -> None:
    frames, bad = _parse("(1.0) can0 12345678#00", f"(2.0) can0 {ident}#00", "(3.0) can0 1FFFFFFF#")
    assert [f[0] for f in frames] == [1, 3]
    assert [b.line for b in bad] == [2]
    assert "bits above the 29 of an extended id" in bad[0].reason


@pytest.mark.parametrize("stamp", ["90000000000000.1", "9223372036.000001", "1" * 40 + ".5"])
def test_a_timestamp_past_the_nanosecond_range_is_refused_with_its_line(stamp: str) -> None:
    frames, bad = _parse("(9223372035.999999) can0 123#01", f"({stamp}) can0 123#01")
    assert [f[0] for f in frames] == [1]
    assert [b.line for b in bad] == [2]
    assert "April 2262" in bad[0].reason
    batch, _ = parse_chunk(b"(9223372035.999999) can0 123#01\n", 1, print)
    assert batch.t_ns is not None
    assert batch.t_ns.tolist() == [9_223_372_035_999_999_000]


_NOISE = list(b"0123456789abcdefABCDEFgG#R_T.() \t:/@`\x00\x7f\x80\xff")


@st.composite
def _shape(draw: st.DrawFn) -> tuple[bool, int, bytes, bool, int, bytes]:
    """The widths of a line's fields: lines of one shape and length share a template."""
    return (
        draw(st.booleans()),  # a timestamp of any size, or of today's
        draw(st.sampled_from([1, 3, 6, 6, 9, 10])),
        draw(st.sampled_from([b"can0", b"vcan1", b"x", b"can_long_name0"])),
        draw(st.booleans()),
        draw(st.integers(0, 8)),
        draw(st.sampled_from([b"", b"", b" R", b" T"])),
    )


@st.composite
def _near_lines(draw: st.DrawFn) -> list[bytes]:
    """candump lines of a few shapes, some with one character changed."""
    shapes = draw(st.lists(_shape(), min_size=1, max_size=3))
    lines = []
    for _ in range(draw(st.integers(1, 40))):
        any_time, frac_digits, channel, extended, size, flag = draw(st.sampled_from(shapes))
        whole = draw(st.integers(0, 10**12)) if any_time else 1733000000
        frac = draw(st.integers(0, 10**frac_digits - 1))
        ident = draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
        ident_text = f"{ident:08X}" if extended else f"{ident:03X}"
        if draw(st.booleans()):
            ident_text = ident_text.lower()
        data = draw(st.binary(min_size=size, max_size=size))
        line = b"(%d.%0*d) %s %s#%s%s" % (
            whole,
            frac_digits,
            frac,
            channel,
            ident_text.encode(),
            data.hex().encode(),
            flag,
        )
        if draw(st.integers(0, 3)) == 0:  # one character changed
            at = draw(st.integers(0, len(line) - 1))
            line = line[:at] + bytes([draw(st.sampled_from(_NOISE))]) + line[at + 1 :]
        lines.append(line.replace(b"\n", b" "))
    return lines


@given(_near_lines())
@settings(max_examples=500)
def test_the_column_parse_equals_the_line_by_line_one(lines: list[bytes]) -> None:
    """Every line of a chunk is what the regular-expression path makes of it alone."""
    bad: list[BadLine] = []
    batch, n = parse_chunk(b"\n".join(lines) + b"\n", 1, bad.append)
    assert n == len(lines)
    refused = {b.line for b in bad}
    got = {int(batch.line[i]): i for i in range(len(batch))}
    for k, line in enumerate(lines, start=1):
        want = _parse_line(line)
        if isinstance(want, str):
            assert (k in refused, k in got) == (True, False), line
            continue
        assert (k in refused, k in got) == (False, True), line
        i = got[k]
        t, channel, ident, extended, remote, error, fd, data, direction, ns = want
        assert (batch.t[i], batch.channels[batch.channel[i]]) == (t, channel), line
        assert batch.t_ns is not None
        assert batch.t_ns[i] == ns, line
        assert int(batch.arbitration_id[i]) == ident, line
        flags = (batch.is_extended[i], batch.is_remote[i], batch.is_error[i], batch.is_fd[i])
        assert tuple(map(bool, flags)) == (extended, remote, error, fd), line
        assert bytes(batch.data[i, : batch.length[i]]) == data, line
        assert int(batch.direction[i]) == direction, line


def test_crlf_line_ends_read_as_lf_ones() -> None:
    lines = ["(1733000000.000100) can0 123#DEADBEEF", "(1733000000.000200) can0 12345678#0102 T"]
    lf, _ = parse_chunk(("\n".join(lines) + "\n").encode(), 1, print)
    crlf, _ = parse_chunk(("\r\n".join(lines) + "\r\n").encode(), 1, print)
    mixed, _ = parse_chunk(f"{lines[0]}\r\n{lines[1]}".encode(), 1, print)  # no last newline
    for batch in (crlf, mixed):
        assert batch.t.tolist() == lf.t.tolist()
        assert batch.arbitration_id.tolist() == lf.arbitration_id.tolist() == [0x123, 0x12345678]
        assert batch.data.tolist() == lf.data.tolist()
        assert batch.direction.tolist() == lf.direction.tolist() == [0, TX]
