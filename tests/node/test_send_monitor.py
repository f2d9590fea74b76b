"""``vigateway send`` and ``vigateway monitor`` against a running gateway."""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import os
import re
import socket
from pathlib import Path
from typing import Any

import pytest

from vigateway.cli import build_parser, main
from vigateway.cli.monitor import REASONS, SafetyReports, monitor, render
from vigateway.cli.send import send, state_command
from vigateway.messages import Blinker, Gear, Headlight, Wiper
from vigateway.safety.supervisor import StopReason

from .harness import loop_ns, running


def _send_args(port: int, *options: str) -> argparse.Namespace:
    return build_parser().parse_args(["send", "--port", str(port), *options])


async def _send(port: int, *options: str) -> tuple[int, list[dict[str, Any]], str]:
    """Run ``send``: its exit status, the JSON lines it printed, its summary line."""
    out, err = io.StringIO(), io.StringIO()
    status = await send(_send_args(port, *options), out, err, clock=loop_ns)
    return status, [json.loads(line) for line in out.getvalue().splitlines()], err.getvalue()


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_send_prints_the_safety_reports_it_causes() -> None:
    async with running() as rig:
        _, port = rig.gateway.link.udp_address or ("", 0)
        drive = ["--engage", "--gear", "drive", "--accel", "6", "--speed", "5"]
        status, lines, summary = await _send(port, *drive, "--duration", "0.5")
        assert status == 0, summary
        assert any(r.get("report") == "clamp_past_threshold" for r in lines)
        assert rig.gateway.platform.engaged
        # subscribe, engage, the state command, 25 commands; and the last status, after the
        # stack fell silent: the watchdog's stop.
        found = re.fullmatch(r"sent (\d+), accepted \1, refused 0; gateway (.*)\n", summary)
        assert found is not None, summary
        assert 25 <= int(found[1]) <= 30, summary
        assert found[2] == "holding, engaged, stale_commands"


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
@pytest.mark.parametrize(
    ("kind", "options"),
    [
        ("basic", ["--speed", "3", "--accel", "1"]),
        ("raw", ["--throttle", "30"]),
        ("high_level", ["--speed", "3", "--curvature", "0.01"]),
    ],
)
async def test_send_drives_every_kind_of_gateway(kind: str, options: list[str]) -> None:
    async with running(node={"control_command": kind}) as rig:
        _, port = rig.gateway.link.udp_address or ("", 0)
        status, _, summary = await _send(
            port, "--kind", kind, "--engage", "--gear", "drive", *options, "--duration", "3"
        )
        assert status == 0, summary
        assert "refused 0" in summary, summary
        assert rig.ecu.model.velocity_mps > 0.5


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_a_command_of_the_wrong_kind_is_refused_and_says_so() -> None:
    async with running(node={"control_command": "raw"}) as rig:
        _, port = rig.gateway.link.udp_address or ("", 0)
        status, lines, summary = await _send(port, "--speed", "2", "--duration", "0.3")
        assert status == 1, summary
        codes = {line["code"] for line in lines if line["type"] == "error"}
        assert len(codes) == 1, codes
        assert f"({codes.pop()} " in summary, summary
        assert not rig.gateway.platform.engaged


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_hazards_off_after_a_watchdog_stop() -> None:
    async with running() as rig:
        _, port = rig.gateway.link.udp_address or ("", 0)
        await _send(port, "--engage", "--gear", "drive", "--speed", "3", "--duration", "2")
        await rig.until(lambda: str(rig.gateway.supervisor.phase) == "holding")
        await rig.until(lambda: rig.ecu.model.blinker == Blinker.HAZARD)
        status, _, summary = await _send(port, "--engage", "--hazards", "off", "--duration", "2")
        assert status == 0, summary
        await rig.until(lambda: rig.ecu.model.blinker == Blinker.OFF)


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_send_with_no_gateway_says_so() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:  # bound, never answers
        silent.bind(("127.0.0.1", 0))
        port = silent.getsockname()[1]
        status, lines, summary = await _send(port, "--duration", "30", "--timeout", "1")
    assert status == 1
    assert lines == []
    assert summary == f"error: no gateway answered at 127.0.0.1:{port} within 1 s\n"


def test_send_state_options_are_the_message_values() -> None:
    def state(*options: str) -> dict[str, object] | None:
        return state_command(_send_args(1, *options))

    assert state() is None
    assert state("--hazards", "on") == {
        "type": "vehicle_state_command",
        "gear": 0,
        "blinker": Blinker.HAZARD,
        "headlight": 0,
        "wiper": 0,
    }
    for gear in Gear:
        if gear is not Gear.NO_COMMAND:
            assert state("--gear", gear.name.lower())["gear"] == gear  # type: ignore[index]
    for enum, option in ((Blinker, "--blinker"), (Headlight, "--headlight"), (Wiper, "--wiper")):
        for value in enum:  # type: ignore[attr-defined]
            if value.name != "NO_COMMAND":
                got = state(option, value.name.lower())
                assert got is not None
                assert got[option[2:]] == value
    assert state("--hazards", "off")["blinker"] == Blinker.OFF  # type: ignore[index]
    with pytest.raises(SystemExit):
        _send_args(1, "--hazards", "on", "--blinker", "left")


def test_a_bad_script_line_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    script = tmp_path / "stack.jsonl"
    script.write_text('{"type": "vehicle_state_command"}\n{"type": "warp_drive"}\n')
    assert main(["send", "--script", str(script)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {script}: line 2: Invalid value 'warp_drive'")


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_monitor_prints_reports_as_json_lines() -> None:
    async with running() as rig:
        host, port = rig.gateway.link.udp_address or ("", 0)
        out = io.StringIO()
        assert await monitor(host, port, 1.5, out) == 0
        kinds = {json.loads(line)["type"] for line in out.getvalue().splitlines()}
        assert {"status", "vehicle_odometry", "vehicle_state_report"} <= kinds


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_monitor_with_no_gateway_says_so() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))
        port = silent.getsockname()[1]
        out, err = io.StringIO(), io.StringIO()
        assert await monitor("127.0.0.1", port, None, out, timeout=2, err=err) == 1
    assert out.getvalue() == ""
    assert err.getvalue() == f"error: no gateway answered at 127.0.0.1:{port} within 2 s\n"


def _clamp(requested: float) -> dict[str, Any]:
    return {
        "type": "safety_report",
        "report": "clamp_past_threshold",
        "field": "acceleration",
        "requested": requested,
        "applied": 3.0,
    }


def test_render_the_screen() -> None:
    reports = SafetyReports()
    for requested in (6.0, 7.0, 8.0):
        reports.add(_clamp(requested))
    reports.add({**_clamp(0.9), "report": "high_frequency_content", "field": "steering"})
    latest = {
        "status": {
            "phase": "holding",
            "engaged": True,
            "reason": "stale_commands",
            "critical": [],
            "stale_reports": ["vehicle_odometry"],
        },
        "vehicle_odometry": {"velocity_mps": 0.0, "front_wheel_angle_rad": 0.01},
        "vehicle_state_report": {
            "gear": 1,
            "blinker": 4,
            "headlight": 1,
            "wiper": 99,
            "fuel": 75,
            "mode": 1,
        },
        "platform_report": {
            "dbw_engaged": True,
            "driver_override": False,
            "faults": {"brake": True},
        },
    }
    screen = render(latest, reports)
    lines = screen.splitlines()
    assert lines[0] == "holding, engaged: the stack fell silent  STALE vehicle_odometry"
    assert (
        lines[2]
        == "gear DRIVE  blinker HAZARD  headlight OFF  wiper 99?  mode AUTONOMOUS  fuel 75%"
    )
    assert "faults brake" in lines[3]
    # one line per kind, the most recent first, with its count and last values
    assert lines[-2:] == [
        "      1x high_frequency_content steering: 0.9 -> 3.0",
        "      3x clamp_past_threshold acceleration: 8.0 -> 3.0",
    ]
    assert "\x1b[1;31mSTALE vehicle_odometry\x1b[0m" in render(latest, reports, color=True)
    assert render({}, SafetyReports()) == "waiting for the gateway ..."


def test_the_safety_report_table_is_bounded() -> None:
    reports = SafetyReports()
    for i in range(1000):
        reports.add({**_clamp(1.0), "field": f"f{i}"})
    assert len(reports.lines()) == 8
    assert reports.lines()[0].endswith("f999: 1.0 -> 3.0")


def test_every_stop_reason_has_words() -> None:
    assert set(REASONS) == set(StopReason)


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_send_signs_with_a_key_file(tmp_path: Path) -> None:
    key_file = tmp_path / "link.key"
    key_file.write_bytes(b"q" * 32)
    key_file.chmod(0o600)
    async with running(link={"key_file": str(key_file)}) as rig:
        _, port = rig.gateway.link.udp_address or ("", 0)
        options = ["--engage", "--gear", "drive", "--speed", "2", "--duration", "0.5"]
        # Without the key: every datagram refused, and the exit status says so.
        status, lines, summary = await _send(port, *options)
        assert status == 1
        assert {line["code"] for line in lines} == {"auth_required"}
        assert re.match(r"sent \d+, accepted 0, refused (\d+) \(auth_required \1\)\n", summary)
        assert not rig.gateway.platform.engaged
        status, _, summary = await _send(port, *options, "--key-file", str(key_file))
        assert status == 0, summary
        assert rig.gateway.platform.engaged
        assert rig.gateway.link.counts["accepted"] > 10
        counts = rig.gateway.link.counts
        assert counts["rejected_bad_mac"] == counts["rejected_replay"] == 0


@pytest.mark.asyncio
async def test_a_rate_near_zero_still_ends_at_the_timeout() -> None:
    # Real time: one command, then no sleep of 1e300 seconds (the wait is bounded by the end).
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))
        port = silent.getsockname()[1]
        options = ["--rate", "1e-300", "--duration", "0.5", "--timeout", "0.3"]
        out, err = io.StringIO(), io.StringIO()
        status = await asyncio.wait_for(send(_send_args(port, *options), out, err), 60)
    assert status == 1
    assert err.getvalue().startswith("error: no gateway answered")


@pytest.mark.parametrize("path", ["/dev/zero", "fifo", "binary"])
def test_a_script_that_is_no_small_text_file_is_one_error_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], path: str
) -> None:
    # /dev/zero once grew the process by 5.4 GB in 8 s; a FIFO with no writer would hang.
    if path == "fifo":
        path = str(tmp_path / "stack.jsonl")
        os.mkfifo(path)
    elif path == "binary":
        path = str(tmp_path / "stack.jsonl")
        Path(path).write_bytes(b"\xff\xfe{}\n")
    assert main(["send", "--script", path]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: ")
    assert "Traceback" not in err
