"""``vigateway send`` and ``vigateway monitor`` against a running gateway."""

from __future__ import annotations

import io
import json
from collections import deque
from pathlib import Path

import pytest

from vigateway.cli import build_parser, main
from vigateway.cli.monitor import monitor, render
from vigateway.cli.send import send

from .harness import running


@pytest.mark.asyncio
async def test_send_prints_the_safety_reports_it_causes() -> None:
    async with running() as rig:
        _, port = rig.gateway.link.udp_address or ("", 0)
        args = build_parser().parse_args(
            [
                "send",
                "--port",
                str(port),
                "--engage",
                "--gear",
                "drive",
                "--accel",
                "6",
                "--speed",
                "5",
                "--duration",
                "0.5",
            ]
        )
        out = io.StringIO()
        assert await send(args, out) == 0
        lines = [json.loads(line) for line in out.getvalue().splitlines()]
        assert any(r.get("report") == "clamp_past_threshold" for r in lines)
        assert rig.gateway.platform.engaged


@pytest.mark.asyncio
async def test_send_a_script(tmp_path: Path) -> None:
    script = tmp_path / "stack.jsonl"
    script.write_text(
        "# a stand-in stack\n"
        '{"type": "ackermann_control_command", "longitudinal": {"speed": 2.0}}\n'
        '{"type": "vehicle_state_command", "horn": true}\n'
    )
    async with running() as rig:
        _, port = rig.gateway.link.udp_address or ("", 0)
        args = build_parser().parse_args(
            ["send", "--port", str(port), "--script", str(script), "--duration", "0.3"]
        )
        out = io.StringIO()
        await send(args, out)
        errors = [json.loads(line) for line in out.getvalue().splitlines()]
        assert {e["code"] for e in errors if e["type"] == "error"} == {"feature_not_enabled"}


def test_a_bad_script_line_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    script = tmp_path / "stack.jsonl"
    script.write_text('{"type": "vehicle_state_command"}\n{"type": "warp_drive"}\n')
    assert main(["send", "--script", str(script)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {script}: line 2: Invalid value 'warp_drive'")


@pytest.mark.asyncio
async def test_monitor_prints_reports_as_json_lines() -> None:
    async with running() as rig:
        host, port = rig.gateway.link.udp_address or ("", 0)
        out = io.StringIO()
        await monitor(host, port, 1.5, out)
        kinds = {json.loads(line)["type"] for line in out.getvalue().splitlines()}
        assert {"status", "vehicle_odometry", "vehicle_state_report"} <= kinds


def test_render_the_screen() -> None:
    screen = render(
        {
            "status": {
                "phase": "holding",
                "engaged": True,
                "reason": "stale_commands",
                "critical": [],
                "stale_reports": [],
            },
            "vehicle_odometry": {"velocity_mps": 0.0, "front_wheel_angle_rad": 0.01},
            "vehicle_state_report": {
                "gear": 1,
                "blinker": 4,
                "headlight": 1,
                "wiper": 1,
                "fuel": 75,
                "mode": 1,
            },
            "platform_report": {
                "dbw_engaged": True,
                "driver_override": False,
                "faults": {"brake": True},
            },
        },
        deque(
            [
                {
                    "report": "clamp_past_threshold",
                    "field": "acceleration",
                    "requested": 6.0,
                    "applied": 3.0,
                }
            ]
        ),
    )
    assert "phase holding  engaged True  reason stale_commands" in screen
    assert "faults brake" in screen
    assert "clamp_past_threshold acceleration: 6.0 -> 3.0" in screen
    assert render({}, deque()) == "waiting for the gateway ..."


@pytest.mark.asyncio
async def test_send_signs_with_a_key_file(tmp_path: Path) -> None:
    key_file = tmp_path / "link.key"
    key_file.write_bytes(b"q" * 32)
    key_file.chmod(0o600)
    async with running(link={"key_file": str(key_file)}) as rig:
        _, port = rig.gateway.link.udp_address or ("", 0)
        args = build_parser().parse_args(
            [
                "send",
                "--port",
                str(port),
                "--key-file",
                str(key_file),
                "--engage",
                "--gear",
                "drive",
                "--speed",
                "2",
                "--duration",
                "0.5",
            ]
        )
        out = io.StringIO()
        await send(args, out)
        assert rig.gateway.platform.engaged
        assert rig.gateway.link.counts["accepted"] > 10
        counts = rig.gateway.link.counts
        assert counts["rejected_bad_mac"] == counts["rejected_replay"] == 0
