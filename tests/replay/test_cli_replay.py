"""``vigateway replay``: decode, vi, play and gateway, as a user runs them."""

from __future__ import annotations

import gzip
import json
import math
import os
import uuid
from datetime import UTC, datetime
from pathlib import Path

import can
import cantools
import pyarrow.parquet as pq
import pytest

from vigateway.cli import main

from .logs import REALDATA, honda_readonly, vehicle_log

ROOT = Path(__file__).resolve().parents[2]
DBC = ROOT / "dbc" / "vigateway_dbw.dbc"
DB = cantools.database.load_file(str(DBC))

MIXED = """\
(1733000000.000100) can0 200#E803000000000000
(1733000000.000200) can0 7FF#0102
this is not a frame
(1733000000.000300) can0 200#E803
(1733000000.000400) vcan1 201#0102030405060708 R

(1733000000.000500) can0 200#R
(1733000000.000600) can0 20000004#0000000000000000
(1733000000.000700) can0 00000200#0A00000000000000 T\r
(1733000000.000800) can0 203##1000102030405060708090A0B0C0D0E0F
(1733000000.000900) can0 200#E8030000000000
"""


def _jsonl(text: str) -> list[dict[str, object]]:
    return [json.loads(line) for line in text.splitlines() if line]


def _expected(t: float, ident: int, data: bytes, channel: str = "can0") -> dict[str, object]:
    message = DB.get_message_by_frame_id(ident)
    signals = DB.decode_message(ident, data, decode_choices=False)
    return {"t": t, "channel": channel, "id": ident, "message": message.name, "signals": signals}


def test_decode_to_jsonl_reports_bad_lines_and_counts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "mixed.log"
    log.write_text(MIXED)
    assert main(["replay", "decode", str(log), "--dbc", str(DBC)]) == 0
    out, err = capsys.readouterr()
    records = _jsonl(out)
    assert records[0] == _expected(1733000000.0001, 0x200, bytes.fromhex("E803000000000000"))
    assert records[1] == _expected(
        1733000000.0004, 0x201, bytes.fromhex("0102030405060708"), "vcan1"
    )
    # A CAN FD frame longer than its message: cut to the message, as cantools does.
    fd = bytes(range(16))
    assert records[2] == _expected(1733000000.0008, 0x203, fd[:8])
    assert records[0]["signals"]["VelocityMps"] == 10.0  # type: ignore[index]
    assert len(records) == 3  # the extended 0x200 is no reference message (cantools agrees)
    assert f"{log}:3: not a candump line, skipped" in err
    assert "9 frames, 3 decoded, 1 malformed lines skipped, 2 of unknown ids" in err
    assert "short_VEH_Odometry: 2" in err  # 2-byte and 7-byte frames of an 8-byte message
    assert "1 error frames, 1 remote" in err


def test_strict_makes_a_bad_line_an_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "mixed.log"
    log.write_text(MIXED)
    assert main(["replay", "decode", str(log), "--dbc", str(DBC), "--strict"]) == 2
    assert f"error: {log}:3: not a candump line" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["parquet", "csv"])
def test_tables_per_message_hold_what_jsonl_holds(
    tmp_path: Path, kind: str, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "vehicle.log"
    vehicle_log(log, 1.0)
    out = tmp_path / "out"
    assert (
        main(["replay", "decode", str(log), "--dbc", str(DBC), "--out", str(out), "--format", kind])
        == 0
    )
    assert main(["replay", "decode", str(log), "--dbc", str(DBC)]) == 0
    records = _jsonl(capsys.readouterr().out)
    files = sorted(str(p.relative_to(out)) for p in out.rglob(f"*.{kind}"))
    messages = ("Dbw", "Odometry", "StateReport", "WheelSpeeds")
    assert files == [f"message=VEH_{n}/part-0.{kind}" for n in messages]
    odometry = [r for r in records if r["message"] == "VEH_Odometry"]
    path = out / "message=VEH_Odometry" / f"part-0.{kind}"
    if kind == "parquet":
        table = pq.read_table(path).to_pylist()
    else:
        import pyarrow.csv as pacsv  # noqa: PLC0415

        table = pacsv.read_csv(path).to_pylist()
    assert len(table) == len(odometry) == 51
    for row, record in zip(table, odometry, strict=True):
        assert row["t"] == record["t"]
        assert row["timestamp"] == datetime.fromtimestamp(record["t"], UTC)  # µs: exact here
        assert row["log"] == str(log)
        assert row["channel"] == "vcan0"
        assert row["frame_id"] == record["id"]
        for name, value in record["signals"].items():  # type: ignore[union-attr]
            assert row[name] == value


def test_filters_and_their_mistakes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "vehicle.log"
    vehicle_log(log, 0.5)
    args = ["replay", "decode", str(log), "--dbc", str(DBC)]
    assert main([*args, "--messages", "VEH_Odometry", "--signals", "VelocityMps"]) == 0
    records = _jsonl(capsys.readouterr().out)
    assert {r["message"] for r in records} == {"VEH_Odometry"}
    assert all(r["signals"] == {"VelocityMps": 5.0} for r in records)
    assert main([*args, "--messages", "VEH_Odometri"]) == 2
    assert (
        "no message 'VEH_Odometri' in the DBC (did you mean 'VEH_Odometry'?)"
        in capsys.readouterr().err
    )


def test_empty_truncated_gzipped_and_foreign_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    empty = tmp_path / "empty.log"
    empty.write_text("")
    assert main(["replay", "decode", str(empty), "--dbc", str(DBC)]) == 0
    assert "0 frames" in capsys.readouterr().err
    truncated = tmp_path / "truncated.log"
    truncated.write_text("(1733000000.000100) can0 200#E803000000000000\n(1733000000.0002")
    assert main(["replay", "decode", str(truncated), "--dbc", str(DBC)]) == 0
    out, err = capsys.readouterr()
    assert len(_jsonl(out)) == 1
    assert ":2: not a candump line" in err
    packed = tmp_path / "vehicle.log.gz"
    with gzip.open(packed, "wt") as f:
        f.write(MIXED)
    assert main(["replay", "decode", str(packed), "--dbc", str(DBC)]) == 0
    assert len(_jsonl(capsys.readouterr().out)) == 3
    binary = tmp_path / "image.log"
    binary.write_bytes(bytes(range(256)) * 10)
    assert main(["replay", "decode", str(binary), "--dbc", str(DBC)]) == 2
    assert "not a candump log" in capsys.readouterr().err
    assert main(["replay", "decode", str(tmp_path / "missing.log"), "--dbc", str(DBC)]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["replay", "decode", str(empty), "--dbc", str(tmp_path / "no.dbc")]) == 2
    assert "no.dbc: DBC not found" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["logfile.asc", "test_CanMessage.blf", "test_CanMessage.trc"])
def test_python_can_formats(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    path = REALDATA / "python_can_tests" / name
    if not path.exists():
        pytest.skip(f"{path} is absent (the shared real data is not on this machine)")
    assert main(["replay", "decode", str(path), "--dbc", str(DBC)]) == 0
    frames = sum(1 for _ in can.LogReader(str(path)))
    assert f"{frames} frames" in capsys.readouterr().err


def test_vi_gives_the_vehicle_interface_timeline(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "vehicle.log"
    lines = vehicle_log(log, 3.0, speed=5.0)
    # A corrupted checksum, then a silence of 300 ms: a rejection, and stale reports.
    head, tail = lines[40].split("#")
    flipped = "0" if tail[15] != "0" else "1"  # the checksum byte's last digit
    bad = f"{head}#{tail[:15]}{flipped}{tail[16:]}"
    cut = [ln for ln in lines if not 1.5 <= float(ln[1:18]) - 1733000000.0 < 1.8]
    log.write_text("\n".join([*cut[:40], bad, *cut[40:]]) + "\n")
    config = tmp_path / "vehicle.toml"
    config.write_text('[platform]\nname = "reference"\n')
    assert main(["replay", "vi", str(log), "--config", str(config)]) == 0
    out, err = capsys.readouterr()
    records = _jsonl(out)
    odometry = [r for r in records if r["type"] == "vehicle_odometry"]
    assert odometry
    assert all(r["velocity_mps"] == 5.0 for r in odometry)
    assert any(r["type"] == "vehicle_state_report" for r in records)
    assert any(r["type"] == "platform_report" for r in records)
    assert any(r["type"] == "rejected" and r["reason"] == "bad_checksum" for r in records)
    stale = [r for r in records if r["type"] == "stale"]
    assert any("VEH_Odometry" in r["reports"] for r in stale)  # type: ignore[operator]
    assert stale[-1]["reports"] == []  # fresh again after the silence
    assert "vehicle_odometry" in err
    assert main(["replay", "vi", str(log), "--config", str(config), "--format", "parquet"]) == 2
    assert "--format parquet writes a directory: give --out DIR" in capsys.readouterr().err
    tables = tmp_path / "vi"
    assert main(["replay", "vi", str(log), "--config", str(config), "--out", str(tables)]) == 0
    assert (tables / "vehicle_odometry.parquet").exists()


def test_play_onto_a_bus_in_order_and_looped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "vehicle.log"
    lines = vehicle_log(log, 0.3)
    channel = f"play-{uuid.uuid4().hex}"
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        args = ["replay", "play", str(log), "-i", "virtual", "-c", channel, "--speed", "4"]
        assert main([*args, "--loop", "2"]) == 0
        got = []
        while (msg := listener.recv(0)) is not None:
            got.append(f"{msg.arbitration_id:03X}#{msg.data.hex().upper()}")
    finally:
        listener.shutdown()
    want = [ln.split()[2] for ln in lines]
    assert got == want + want
    assert f"{2 * len(lines)} frames sent" in capsys.readouterr().err


def test_play_schedule_is_absolute_not_a_sleep_per_frame() -> None:
    from vigateway.replay.player import play  # noqa: PLC0415

    now = [0.0]
    sent: list[float] = []

    def clock() -> float:
        return now[0]

    def send(message: can.Message) -> None:
        sent.append(now[0])
        now[0] += 0.004  # every send takes 4 ms: a sleep per frame would drift 4 ms a frame

    frames = [(10.0 + k * 0.01, can.Message(arbitration_id=k)) for k in range(10)]
    stats = play(
        lambda: iter(frames),
        send,
        clock=clock,
        wait_until=lambda deadline: now.__setitem__(0, max(now[0], deadline)),
        skip_s=0.015,
    )
    assert stats.sent == 8
    assert stats.skipped == 2
    # Each deadline from the start, not from the last send: 5, 15, 25 ms ..., never 4 ms later
    # per frame.
    assert sent == pytest.approx([0.005 + k * 0.01 for k in range(8)])
    assert max(stats.lateness_s) == pytest.approx(0.004)


def test_play_cuts_long_gaps_as_can_player_skip_does() -> None:
    from vigateway.replay.player import play  # noqa: PLC0415

    now = [0.0]
    sent: list[float] = []
    # 0.0, 0.1, then an hour of silence, then 3600.1, 3600.2 (log time)
    times = [0.0, 0.1, 3600.1, 3600.2]
    frames = [(t, can.Message(arbitration_id=k)) for k, t in enumerate(times)]
    stats = play(
        lambda: iter(frames),
        lambda _m: sent.append(now[0]),
        clock=lambda: now[0],
        wait_until=lambda deadline: now.__setitem__(0, max(now[0], deadline)),
        loops=2,
        max_gap_s=0.5,
    )
    assert stats.sent == 8
    once = [0.0, 0.1, 0.6, 0.7]
    assert sent == pytest.approx(once + [0.7 + t for t in once])


def test_gateway_against_the_vehicle_side_of_a_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "vehicle.log"
    vehicle_log(log, 1.5)
    config = tmp_path / "vehicle.toml"
    config.write_text('[platform]\nname = "reference"\n[watchdog]\nstartup_timeout_ms = 200\n')
    out = tmp_path / "reports.jsonl"
    assert main(["replay", "gateway", str(log), "--config", str(config), "--out", str(out)]) == 0
    records = _jsonl(out.read_text())
    odometry = [r for r in records if r["type"] == "vehicle_odometry"]
    assert odometry
    assert all(math.isclose(r["velocity_mps"], 5.0) for r in odometry)
    err = capsys.readouterr().err
    # The log's vehicle side comes at its recorded timing from a thread (real time, by nature):
    # on a loaded machine a report can come late enough to be stale, and the gateway then
    # rightly stops. Whatever the load: with no stack it never drives, and nothing is critical
    # at the end (the reports came back).
    (end,) = [line for line in err.splitlines() if line.startswith("gateway at the end: ")]
    assert "phase active" not in end
    assert "critical [], stale []" in end


def test_vi_and_gateway_on_a_real_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log, config = honda_readonly(tmp_path)
    assert main(["replay", "vi", str(log), "--config", str(config)]) == 0
    records = _jsonl(capsys.readouterr().out)
    odometry = [r for r in records if r["type"] == "vehicle_odometry"]
    assert len(odometry) > 100
    db = cantools.database.load_file(
        str(
            REALDATA
            / "opendbc/cantools_patched/honda_civic_hatchback_ex_2017_can_generated.patched.dbc"
        ),
        strict=False,
    )
    engine = db.get_message_by_name("ENGINE_DATA")
    speeds = {
        round(float(engine.decode(bytes.fromhex(line.split("#")[1]))["XMISSION_SPEED"]) / 3.6, 6)
        for line in log.read_text().splitlines()
        if f" {engine.frame_id:03X}#" in line
    }
    assert {round(float(r["velocity_mps"]), 6) for r in odometry} <= speeds  # type: ignore[arg-type]
    assert main(["replay", "gateway", str(log), "--config", str(config)]) == 0
    out, err = capsys.readouterr()
    reported = _jsonl(out)  # the logs went to stderr: stdout is the reports alone
    assert any(r["type"] == "vehicle_odometry" for r in reported)
    assert "gateway reported:" in err


FLOATS_DBC = """VERSION ""
BU_: X
BO_ 256 F: 8 X
 SG_ A : 0|32@1- (1,0) [0|0] "" X
 SG_ B : 32|32@1- (1,0) [0|0] "" X
SIG_VALTYPE_ 256 A : 1;
SIG_VALTYPE_ 256 B : 1;
"""


def test_non_finite_floats_are_strings_in_jsonl_and_floats_in_parquet(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dbc = tmp_path / "floats.dbc"
    dbc.write_text(FLOATS_DBC)
    log = tmp_path / "floats.log"
    log.write_text("(1.0) can0 100#0000807F0000C03F\n(2.0) can0 100#000080FF0000C07F\n")
    assert main(["replay", "decode", str(log), "--dbc", str(dbc)]) == 0
    records = _jsonl(capsys.readouterr().out)
    assert [r["signals"] for r in records] == [{"A": "inf", "B": 1.5}, {"A": "-inf", "B": "nan"}]
    # cantools says the same, as floats
    db = cantools.database.load_file(str(dbc))
    assert db.decode_message(0x100, bytes.fromhex("0000807F0000C03F")) == {"A": math.inf, "B": 1.5}
    out = tmp_path / "out"
    assert main(["replay", "decode", str(log), "--dbc", str(dbc), "--out", str(out)]) == 0
    table = pq.read_table(out / "message=F" / "part-0.parquet")
    a, b = table.column("A").to_pylist(), table.column("B").to_pylist()
    assert a == [math.inf, -math.inf]
    assert b[0] == 1.5
    assert math.isnan(b[1])


MUX_DBC = """VERSION ""
BU_: X
BO_ 256 Mux: 8 X
 SG_ Sel M : 0|8@1+ (1,0) [0|255] "" X
 SG_ A m1 : 8|8@1+ (1,0) [0|255] "" X
 SG_ B m2 : 8|8@1+ (1,0) [0|255] "" X
BO_ 257 Plain: 1 X
 SG_ C : 0|8@1+ (1,0) [0|255] "" X
"""


def test_a_message_whose_every_frame_was_refused_has_no_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dbc = tmp_path / "mux.dbc"
    dbc.write_text(MUX_DBC)
    log = tmp_path / "mux.log"
    log.write_text(
        "(1.0) can0 100#0705000000000000\n(2.0) can0 100#0906000000000000\n(3.0) can0 101#2A\n"
    )
    out = tmp_path / "out"
    assert main(["replay", "decode", str(log), "--dbc", str(dbc), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["_common_metadata", "message=Plain"]
    assert "  Plain: 1" in err
    assert "  Mux: " not in err
    assert "  refused_Mux: 2" in err


IDS_DBC = """VERSION ""
BU_: X
BO_ 291 Std: 1 X
 SG_ S : 0|8@1+ (1,0) [0|255] "" X
BO_ 2147483939 Ext: 1 X
 SG_ E : 0|8@1+ (2,0) [0|510] "" X
"""


def test_the_extended_id_rule_and_strict_length(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dbc = tmp_path / "ids.dbc"
    dbc.write_text(IDS_DBC)  # 0x123 standard and 0x123 extended (291 | 0x80000000)
    log = tmp_path / "ids.log"
    log.write_text("(1.0) can0 123#05\n(2.0) can0 00000123#05\n(3.0) can0 123#0506\n")
    assert main(["replay", "decode", str(log), "--dbc", str(dbc)]) == 0
    records = _jsonl(capsys.readouterr().out)
    assert [(r["message"], r["signals"]) for r in records] == [
        ("Std", {"S": 5}),
        ("Ext", {"E": 10}),  # the extended frame: the extended message
        ("Std", {"S": 5}),  # longer than its message: decoded, as decode_message does
    ]
    db = cantools.database.load_file(str(dbc))
    for frame in can.LogReader(str(log)):
        message = db.get_message_by_frame_id(frame.arbitration_id, frame.is_extended_id)
        name = [r["message"] for r in records if r["t"] == frame.timestamp]
        assert name == [message.name]
    assert main(["replay", "decode", str(log), "--dbc", str(dbc), "--strict-length"]) == 0
    out, err = capsys.readouterr()
    assert len(_jsonl(out)) == 2
    assert "  long_Std: 1" in err


def test_the_default_format_follows_what_out_is(tmp_path: Path) -> None:
    log = tmp_path / "vehicle.log"
    vehicle_log(log, 0.2)
    base = ["replay", "decode", str(log), "--dbc", str(DBC), "--no-progress", "--out"]
    made, existing, file = tmp_path / "new", tmp_path / "folder", tmp_path / "existing"
    existing.mkdir()
    file.write_text("")
    for out in (made, existing, file):
        assert main([*base, str(out)]) == 0
    assert (made / "_common_metadata").exists()  # a new name without a suffix: a dataset
    assert (existing / "_common_metadata").exists()  # a folder: a dataset
    assert file.read_text().startswith('{"t":')  # a file, though it has no suffix: JSONL
    assert main([*base, os.devnull]) == 0  # a device: JSONL, not "cannot create"
