"""The JSONL writer formats rows from templates: the bytes are those of one dict per row
encoded by msgspec (the writer it replaced, kept here as the reference)."""

from __future__ import annotations

import glob
import io
import random
from pathlib import Path
from typing import Any

import can
import cantools
import msgspec
import pytest

from vigateway.replay.candump import read_candump
from vigateway.replay.columns import FrameBatch, batch_of
from vigateway.replay.compiled import Decoded, Decoder
from vigateway.replay.output import JsonlWriter, _json_values

from .logs import REALDATA, vehicle_log
from .test_cli_replay import FLOATS_DBC, MUX_DBC

ROOT = Path(__file__).resolve().parents[2]
CANTOOLS_DBC = REALDATA / "cantools_tests" / "dbc"


def _reference(batch: FrameBatch, decoded: list[Decoded]) -> bytes:
    """A dict per row, encoded by msgspec, in log order."""
    records: list[tuple[int, dict[str, Any]]] = []
    for d in decoded:
        values = {n: _json_values(c) for n, c in d.columns.items()}
        for k, row in enumerate(d.rows.tolist()):
            signals = {n: v[k] for n, v in values.items() if n not in d.present or d.present[n][k]}
            record = {
                "t": float(batch.t[row]),
                "channel": batch.channels[int(batch.channel[row])],
                "id": int(batch.arbitration_id[row]),
                "message": d.message,
                "signals": signals,
            }
            records.append((row, record))
    records.sort(key=lambda r: r[0])
    return b"".join(msgspec.json.encode(r) + b"\n" for _, r in records)


def _same(db: cantools.database.can.Database, batches: list[FrameBatch]) -> int:
    decoder = Decoder(db)
    out = io.BytesIO()
    writer = JsonlWriter(None)
    writer._file, writer._own = out, False
    want = b""
    for batch in batches:
        decoded = decoder.decode(batch)
        writer.write(batch, decoded)
        want += _reference(batch, decoded)
    assert out.getvalue() == want
    return len(want.splitlines())


def test_generated_logs_mux_and_non_finite_floats(tmp_path: Path) -> None:
    log = tmp_path / "vehicle.log"
    vehicle_log(log, 2.0)
    db = cantools.database.load_file(str(ROOT / "dbc" / "vigateway_dbw.dbc"))
    assert _same(db, list(read_candump(log))) > 100
    rng = random.Random(7)  # noqa: S311 (test data)
    for text in (MUX_DBC, FLOATS_DBC):
        db = cantools.database.load_string(text, "dbc")
        frames = [
            can.Message(
                timestamp=1_733_000_000 + k / 7,
                arbitration_id=m.frame_id,
                is_extended_id=m.is_extended_frame,
                data=bytes([rng.choice([1, 2, 7, rng.getrandbits(8)])])
                + bytes(rng.getrandbits(8) for _ in range(m.length - 1)),
                channel=rng.choice(["can0", 'we"ird,\\name%b']),
            )
            for k, m in enumerate(db.messages * 300)
        ]
        assert _same(db, [batch_of(frames)]) > 0


@pytest.mark.parametrize("name", sorted(glob.glob(str(CANTOOLS_DBC / "*.dbc")))[:40] or ["-"])
def test_cantools_test_dbcs_with_random_frames(name: str) -> None:
    if name == "-":
        pytest.skip(f"{CANTOOLS_DBC} is absent (the shared real data)")
    try:
        db = cantools.database.load_file(name, strict=False)
    except Exception as err:  # the fixtures cantools itself refuses
        pytest.skip(f"cantools does not load it: {err}")
    rng = random.Random(name)  # noqa: S311 (test data)
    frames = [
        can.Message(
            timestamp=k * 0.001,
            arbitration_id=m.frame_id,
            is_extended_id=m.is_extended_frame,
            data=bytes(rng.getrandbits(8) for _ in range(m.length)),
            is_fd=m.length > 8,
        )
        for k, m in enumerate([m for m in db.messages if not m.is_container] * 20)
    ]
    if frames:
        _same(db, [batch_of(frames)])


def test_a_real_log(tmp_path: Path) -> None:
    log = REALDATA / "candump_real" / "honda_civic_typeR_2019__turnonanddrive.log"
    dbc = REALDATA / "opendbc" / "cantools_patched"
    dbc = dbc / "honda_civic_hatchback_ex_2017_can_generated.patched.dbc"
    if not (log.exists() and dbc.exists()):
        pytest.skip("the shared real data (a Honda log and opendbc's DBC) is absent")
    assert (
        _same(cantools.database.load_file(str(dbc), strict=False), list(read_candump(log))) > 1000
    )


def test_a_multiplexer_with_more_branches_than_a_word_has_bits() -> None:
    signals = "".join(f' SG_ S{i} m{i} : 8|8@1+ (1,0) [0|255] "" X\n' for i in range(1, 71))
    text = (
        f'VERSION ""\nBU_: X\nBO_ 256 Big: 8 X\n SG_ Sel M : 0|8@1+ (1,0) [0|255] "" X\n{signals}'
    )
    db = cantools.database.load_string(text, "dbc")
    frames = [
        can.Message(
            timestamp=k,
            arbitration_id=0x100,
            is_extended_id=False,
            data=bytes([sel, k % 256]) + bytes(6),
        )
        for k, sel in enumerate([*range(1, 71), *range(70, 0, -1)])
    ]
    assert _same(db, [batch_of(frames)]) == 140
