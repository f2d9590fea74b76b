"""J1939: frames match their message by PGN, whatever their priority, source and destination.

cantools' test DBC ``j1939.dbc`` has a PDU1 message (``Message1``, PF 0x34: the id's PS byte
is a destination) and a PDU2 one (``Message2``, PF 0xF0: PS is part of the PGN), both marked
``J1939PG``. The log is written here with several priorities and source addresses, and
``Message1`` sent to two destinations; cantools decodes by the exact id only, so the reference
values are cantools' decoding of the payload with the message's own id.
"""

from __future__ import annotations

import json
from pathlib import Path

import cantools
import pyarrow.parquet as pq
import pytest

from vigateway.cli import main
from vigateway.replay.compiled import pgn

from .logs import REALDATA

J1939_DBC = REALDATA / "cantools_tests" / "dbc" / "j1939.dbc"


def _id(priority: int, pf: int, ps: int, source: int, dp: int = 1) -> int:
    return priority << 26 | dp << 24 | pf << 16 | ps << 8 | source


# (id, payload): Message1 (PDU1, PF 0x34) from three sources to two destinations at three
# priorities; Message2 (PDU2, PF 0xF0, PS 0x10) from two sources; a PGN the DBC lacks; a
# standard frame.
FRAMES = [
    (_id(5, 0x34, 0x02, 0x01), "7F00000000000000"),
    (_id(3, 0x34, 0x07, 0x33), "8000000000000000"),
    (_id(7, 0x34, 0x02, 0xFE), "0100000000000000"),
    (_id(5, 0xF0, 0x10, 0x02), "FF00000000000000"),
    (_id(6, 0xF0, 0x10, 0x9A), "0500000000000000"),
    (_id(5, 0xF0, 0x11, 0x02), "0500000000000000"),  # PS 0x11: another PGN (PDU2)
    (0x123, "0102030405060708"),
]


@pytest.fixture
def j1939_log(tmp_path: Path) -> Path:
    if not J1939_DBC.exists():
        pytest.skip("the shared real data (cantools' j1939.dbc) is absent")
    lines = []
    for k, (ident, data) in enumerate(FRAMES):
        name = f"{ident:08X}" if ident > 0x7FF else f"{ident:03X}"
        lines.append(f"(1700000000.{k:06d}) can0 {name}#{data}")
    log = tmp_path / "j1939.log"
    log.write_text("\n".join(lines) + "\n")
    return log


def _expected() -> list[dict[str, object]]:
    db = cantools.database.load_file(str(J1939_DBC))
    by_pgn = {int(pgn(m.frame_id)): m for m in db.messages}
    out = []
    for ident, data in FRAMES:
        message = by_pgn.get(int(pgn(ident))) if ident > 0x7FF else None
        if message is None:
            continue
        pf = (ident >> 16) & 0xFF
        signals = message.decode(bytes.fromhex(data), decode_choices=False)
        assert isinstance(signals, dict)
        signals |= {
            "source_address": ident & 0xFF,
            "destination_address": (ident >> 8) & 0xFF if pf < 240 else 0xFF,
        }
        out.append({"id": ident, "message": message.name, "signals": signals})
    return out


def test_every_frame_decodes_by_its_pgn_with_its_addresses(j1939_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.jsonl"
    assert (
        main(["replay", "decode", str(j1939_log), "--dbc", str(J1939_DBC), "--out", str(out)]) == 0
    )
    got = [json.loads(line) for line in out.read_text().splitlines()]
    assert [{k: g[k] for k in ("id", "message", "signals")} for g in got] == _expected()
    assert len(got) == 5  # the unknown PGN and the standard frame are not the DBC's
    assert {g["signals"]["destination_address"] for g in got if g["message"] == "Message1"} == {
        0x02,
        0x07,
    }


def test_the_addresses_are_columns_of_the_dataset(j1939_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    args = ["replay", "decode", str(j1939_log), "--dbc", str(J1939_DBC), "--out", str(out)]
    assert main([*args, "--format", "parquet"]) == 0
    table = pq.read_table(out / "message=Message1").to_pydict()
    assert table["source_address"] == [0x01, 0x33, 0xFE]
    assert table["destination_address"] == [0x02, 0x07, 0x02]
    other = pq.read_table(out / "message=Message2").to_pydict()
    assert other["source_address"] == [0x02, 0x9A]
    assert other["destination_address"] == [0xFF, 0xFF]  # PDU2: to all


def test_without_j1939_only_the_exact_ids_match(tmp_path: Path) -> None:
    """A DBC that does not say J1939 matches ids exactly, unless asked with --j1939."""
    if not J1939_DBC.exists():
        pytest.skip("the shared real data (cantools' j1939.dbc) is absent")
    text = J1939_DBC.read_text().replace('"VFrameFormat"', '"NotTheFrameFormat"')
    plain = tmp_path / "plain.dbc"
    plain.write_text(text)
    log = tmp_path / "x.log"
    log.write_text(
        f"(1.000000) can0 {_id(5, 0x34, 0x02, 0x01):08X}#7F00000000000000\n"
        f"(1.000001) can0 {_id(4, 0x34, 0x02, 0x44):08X}#7F00000000000000\n"
    )
    for extra, decoded in (([], 1), (["--j1939"], 2)):
        out = tmp_path / f"o{len(extra)}.jsonl"
        args = ["replay", "decode", str(log), "--dbc", str(plain), "--out", str(out), *extra]
        assert main(args) == 0
        assert len(out.read_text().splitlines()) == decoded


def test_the_addresses_are_in_the_mcap_schema(j1939_log: Path, tmp_path: Path) -> None:
    reader = pytest.importorskip("mcap.reader", reason="the mcap library is not installed")
    out = tmp_path / "j.mcap"
    args = ["replay", "decode", str(j1939_log), "--dbc", str(J1939_DBC), "--out", str(out)]
    assert main(args) == 0
    with out.open("rb") as f:
        for schema, channel, message in reader.make_reader(f).iter_messages():
            if channel.topic == "can_frames":
                continue
            properties = json.loads(schema.data)["properties"]
            assert set(json.loads(message.data)) <= set(properties)
            assert properties["source_address"] == {"type": "integer"}
