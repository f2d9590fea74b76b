"""``replay decode --out x.mcap``: a channel per message, as cantools decodes the same log.

Read back twice: with Foxglove's ``mcap`` library, and with a reader of the MCAP records
written here from the specification (the magic, the records, chunks decompressed with zstd):
a file only one library can read would not be MCAP.
"""

from __future__ import annotations

import gzip
import io
import json
import math
import struct
from collections import Counter
from pathlib import Path
from typing import Any

import can
import cantools
import pytest

from vigateway.cli import main
from vigateway.replay.mcap_out import RAW_TOPIC

from .logs import REALDATA, T0, reference_mapping, vehicle_log

mcap_reader = pytest.importorskip("mcap.reader", reason="the mcap library is not installed")
mcap_exceptions = pytest.importorskip("mcap.exceptions", reason="the mcap library is absent")
zstandard = pytest.importorskip("zstandard", reason="zstandard is not installed")

CIVIC_LOG = REALDATA / "candump_real" / "honda_civic_typeR_2019__candump-2023-01-19_131743.log"
PATCHED = REALDATA / "opendbc" / "cantools_patched"
CIVIC_DBC = PATCHED / "honda_civic_hatchback_ex_2017_can_generated.patched.dbc"


def _decode(log: Path, dbc: Path, out: Path, *extra: str) -> int:
    return main(["replay", "decode", str(log), "--dbc", str(dbc), "--out", str(out), *extra])


def _by_topic(path: Path) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    """Every message of the file by topic, with its log time, as the mcap library reads it."""
    out: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    with path.open("rb") as f:
        for _schema, channel, message in mcap_reader.make_reader(f).iter_messages():
            out.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    return out


def _cantools(log: Path, dbc: Path) -> dict[str, list[dict[str, Any]]]:
    """cantools' decoding of every frame of the log whose id the DBC knows, by message."""
    db = cantools.database.load_file(str(dbc), strict=False)
    out: dict[str, list[dict[str, Any]]] = {}
    with can.CanutilsLogReader(str(log)) as reader:
        for frame in reader:
            try:
                message = db.get_message_by_frame_id(frame.arbitration_id)
            except KeyError:
                continue
            values = message.decode(bytes(frame.data), decode_choices=False)
            out.setdefault(message.name, []).append(values)
    return out


def _same(ours: Any, theirs: Any) -> bool:
    if isinstance(ours, str):  # a non-finite float, spelled out (JSON has none)
        return isinstance(theirs, float) and str(theirs) == ours
    if isinstance(theirs, float):
        return math.isclose(ours, theirs, rel_tol=0, abs_tol=0) or ours == theirs
    return bool(ours == theirs)


@pytest.fixture
def civic() -> tuple[Path, Path]:
    if not CIVIC_LOG.exists() or not CIVIC_DBC.exists():
        pytest.skip("the shared real data (the Civic log and opendbc's DBC) is absent")
    return CIVIC_LOG, CIVIC_DBC


@pytest.fixture
def civic_mcap(tmp_path: Path, civic: tuple[Path, Path]) -> Path:
    """The Civic log decoded to MCAP by the command line."""
    out = tmp_path / "civic.mcap"
    assert _decode(*civic, out) == 0
    return out


def test_the_civic_log_has_cantools_messages_and_values_channel_by_channel(
    civic: tuple[Path, Path], civic_mcap: Path
) -> None:
    log, dbc = civic
    ours = _by_topic(civic_mcap)
    theirs = _cantools(log, dbc)
    assert set(ours) - {RAW_TOPIC} == set(theirs)
    for name, rows in theirs.items():
        got = [values for _, values in ours[name]]
        assert len(got) == len(rows), name
        for mine, reference in zip(got, rows, strict=True):
            assert set(mine) == set(reference), name
            assert all(_same(mine[k], v) for k, v in reference.items()), (name, mine, reference)
    frames = sum(1 for line in log.read_text().splitlines() if line.startswith("("))
    assert len(ours[RAW_TOPIC]) == frames
    # Log time is the frame's time: the file's messages go forwards with the log.
    times = [t for t, _ in ours[RAW_TOPIC]]
    assert times == sorted(times)
    first = log.read_text().split(")", 1)[0].lstrip("(")
    seconds, fraction = first.split(".")
    assert times[0] == int(seconds) * 1_000_000_000 + int(fraction.ljust(9, "0"))


def test_every_message_is_valid_for_its_schema(civic_mcap: Path) -> None:
    with civic_mcap.open("rb") as f:
        reader = mcap_reader.make_reader(f)
        checked = Counter[str]()
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            assert schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            spec = json.loads(schema.data)
            data = json.loads(message.data)
            assert set(data) <= set(spec["properties"])
            assert set(spec.get("required", [])) <= set(data)
            for key, value in data.items():
                assert _valid(value, spec["properties"][key]), (channel.topic, key, value)
            checked[channel.topic] += 1
        summary = reader.get_summary()
    assert summary is not None
    assert summary.statistics is not None
    assert summary.statistics.message_count == sum(checked.values())


def _valid(value: Any, prop: dict[str, Any]) -> bool:
    kinds = prop["type"] if isinstance(prop["type"], list) else [prop["type"]]
    checks = {
        "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
        "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
        "string": lambda v: isinstance(v, str) and v in prop.get("enum", [v]),
        "boolean": lambda v: isinstance(v, bool),
    }
    return any(checks[k](value) for k in kinds)


def test_another_reader_of_the_records_finds_the_same_channels_and_counts(
    civic_mcap: Path,
) -> None:
    library = {topic: len(rows) for topic, rows in _by_topic(civic_mcap).items()}
    assert _records(civic_mcap.read_bytes()) == library


_MAGIC = b"\x89MCAP0\r\n"


def _records(data: bytes) -> dict[str, int]:
    """Messages per topic, from the MCAP records themselves (the specification's layout)."""
    assert data[:8] == _MAGIC
    assert data[-8:] == _MAGIC
    topics: dict[int, str] = {}
    counts: Counter[str] = Counter()

    def walk(body: bytes, at: int, end: int) -> int:
        while at < end:
            op, length = struct.unpack_from("<BQ", body, at)
            record = body[at + 9 : at + 9 + length]
            at += 9 + length
            if op == 0x02:  # Footer: the data section is over
                return at
            if op == 0x04:  # Channel: id, schema id, topic
                (cid,) = struct.unpack_from("<H", record, 0)
                (n,) = struct.unpack_from("<I", record, 4)
                topics[cid] = record[8 : 8 + n].decode()
            elif op == 0x05:  # Message
                (cid,) = struct.unpack_from("<H", record, 0)
                counts[topics[cid]] += 1
            elif op == 0x06:  # Chunk: times, sizes, crc, compression, then the records
                (n,) = struct.unpack_from("<I", record, 28)
                compression = record[32 : 32 + n].decode()
                (size,) = struct.unpack_from("<Q", record, 32 + n)
                packed = record[40 + n : 40 + n + size]
                inner = zstandard.ZstdDecompressor().decompressobj().decompress(packed)
                assert compression == "zstd"
                walk(inner, 0, len(inner))
        return at

    walk(data, 8, len(data) - 8)
    return dict(counts)


def test_a_file_cut_short_is_read_up_to_the_damage_with_an_error(tmp_path: Path) -> None:
    """A minute of the vehicle's reports: chunks of 1 MiB, the file cut in its last one."""
    mapping = reference_mapping().mapping
    log = tmp_path / "v.log"
    vehicle_log(log, seconds=60.0)
    out = tmp_path / "v.mcap"
    assert _decode(log, mapping.dbc_path, out) == 0
    whole = sum(len(rows) for rows in _by_topic(out).values())
    cut = out.read_bytes()[: out.stat().st_size * 2 // 3]
    read: list[int] = []
    with pytest.raises((mcap_exceptions.McapError, struct.error)):  # the library stops there
        _read_into(read, cut)
    assert 0 < len(read) < whole


def _read_into(read: list[int], data: bytes) -> None:
    """Read as a stream, as a tool does with a file still being written or cut short."""
    stream = mcap_reader.NonSeekingReader(io.BytesIO(data))
    read.extend(1 for _ in stream.iter_messages(log_time_order=False))


def test_a_damaged_log_gives_a_whole_file_of_the_frames_before(tmp_path: Path) -> None:
    mapping = reference_mapping().mapping
    lines = vehicle_log(tmp_path / "v.log", seconds=2.0)
    packed = gzip.compress(("\n".join(lines) + "\n").encode())
    damaged = tmp_path / "v.log.gz"
    damaged.write_bytes(packed[: len(packed) // 2])
    out = tmp_path / "v.mcap"
    code = _decode(damaged, mapping.dbc_path, out)
    assert code != 0
    got = _by_topic(out)  # a whole file: its summary written, readable by the library
    assert 0 < len(got[RAW_TOPIC]) < len(lines)
    assert got[RAW_TOPIC][0][0] == round(T0 * 1e9)


def test_mcap_needs_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mapping = reference_mapping().mapping
    vehicle_log(tmp_path / "v.log", seconds=0.1)
    code = main(
        ["replay", "decode", str(tmp_path / "v.log"), "--dbc", str(mapping.dbc_path),
         "--format", "mcap"]
    )  # fmt: skip
    assert code == 2
    assert "--out FILE.mcap" in capsys.readouterr().err


def test_the_format_follows_the_suffix_and_jobs_give_the_same_bytes(tmp_path: Path) -> None:
    mapping = reference_mapping().mapping
    log = tmp_path / "v.log"
    vehicle_log(log, seconds=1.0)
    one, two = tmp_path / "one.mcap", tmp_path / "two.MCAP"
    assert _decode(log, mapping.dbc_path, one, "--jobs", "1") == 0
    assert _decode(log, mapping.dbc_path, two, "--jobs", "2") == 0
    assert one.read_bytes()[:8] == _MAGIC
    assert one.read_bytes() == two.read_bytes()
