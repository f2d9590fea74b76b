"""The gateway's MCAP recording: the demo's drive, with what caused what, in time order.

The demo (the scripted stack, the gateway, the simulated vehicle) records to ``demo.mcap``; the
file is read back with Foxglove's ``mcap`` library. The frames are there both ways, the stack's
commands as received, the commands sent after the safety core, the reports, and the phases:
the out-of-range acceleration the stack asked for comes before the clamp report it caused and
the clamped command sent, and the watchdog's stop after the stack's last command.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from vigateway.cli import main

mcap_reader = pytest.importorskip("mcap.reader", reason="the mcap library is not installed")


def _messages(path: Path) -> list[tuple[int, str, dict[str, Any]]]:
    with path.open("rb") as f:
        return [
            (m.log_time, c.topic, json.loads(m.data))
            for _s, c, m in mcap_reader.make_reader(f).iter_messages(log_time_order=False)
        ]


def test_the_demo_recorded_as_mcap_tells_what_caused_what(tmp_path: Path) -> None:
    record = tmp_path / "demo.mcap"
    assert main(["demo", "--record", str(record)]) == 0
    got = _messages(record)
    times = [t for t, _, _ in got]
    assert times == sorted(times)  # one time base, in the order things happened
    topics = {topic for _, topic, _ in got}
    assert {
        "can_frames",
        "stack/ackermann_control_command",
        "stack/mode_change_request",
        "gateway/sent_control",
        "gateway/safety_report",
        "gateway/status",
        "gateway/vehicle_odometry",
    } <= topics
    frames = [body for _, topic, body in got if topic == "can_frames"]
    assert {f["direction"] for f in frames} == {"rx", "tx"}

    def first(topic: str, test: Any = lambda _b: True, after: int = -1) -> int:
        return next(i for i, (_, t, b) in enumerate(got) if i > after and t == topic and test(b))

    # The stack's 6 m/s^2, then the clamp it caused, then the clamped command on the bus.
    asked = first(
        "stack/ackermann_control_command", lambda b: b["longitudinal"]["acceleration"] > 5
    )
    clamp = first("gateway/safety_report", lambda b: b["report"] == "clamp_past_threshold", asked)
    sent = first("gateway/sent_control", lambda b: b["longitudinal"]["acceleration"] >= 2.9, asked)
    assert asked < clamp
    assert asked < sent
    # The stack's last command, then the watchdog's stop (a status with the phase stopping).
    last = max(i for i, (_, t, _b) in enumerate(got) if t == "stack/ackermann_control_command")
    stopping = first("gateway/status", lambda b: b["phase"] == "stopping", -1)
    assert stopping > last
    assert got[stopping][2]["reason"] == "stale_commands"
    assert all(b["phase"] != "stopping" for _, t, b in got[:last] if t == "gateway/status")


def test_an_mcap_recording_does_not_rotate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "sim.toml"
    config.write_text('[platform]\nname = "reference"\n[sim]\nenabled = true\n')
    code = main(
        ["run", "--config", str(config), "--record", str(tmp_path / "x.mcap"),
         "--record-max-bytes", "1000"]
    )  # fmt: skip
    assert code == 2
    assert "does not rotate" in capsys.readouterr().err
