"""The demo, the README's main job, runs the whole story (in real time, about 20 s)."""

from __future__ import annotations

import importlib.util
import math
import re
from pathlib import Path

import can
import pytest

from vigateway.cli import main


def test_demo_tells_the_whole_story(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    record = tmp_path / "demo.log"
    plot = tmp_path / "demo.png"
    args = ["demo", "--record", str(record)]
    has_matplotlib = importlib.util.find_spec("matplotlib") is not None
    if has_matplotlib:
        args += ["--plot", str(plot)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "engage: DBW engaged" in out
    assert "the gateway clamps it to 3 m/s2" in out
    # 0.6 rad clamped to 0.331 by the state machine; at 10 m/s the envelope's 5 m/s^2 of lateral
    # acceleration allow about 0.13 rad, and the vehicle steers that far.
    assert "the safety state machine clamps it to 0.331 rad" in out
    allowed = re.search(r"the envelope lets ([\d.]+) rad through at ([\d.]+) m/s", out)
    assert allowed is not None
    angle, speed = float(allowed[1]), float(allowed[2])
    assert speed**2 * math.tan(angle) / 2.8 == pytest.approx(5.0, rel=0.02)  # the reference car
    steered = re.search(r"tire angle ([\d.]+) rad", out)
    assert steered is not None
    assert float(steered[1]) == pytest.approx(angle, abs=0.01)
    assert "removed, the gear stays DRIVE" in out
    assert "plausibility findings: none: the car did as asked" in out
    assert "headlights ON with them" in out
    assert re.search(r"watchdog: \d+ ms after the last command -> smooth stop, hazards on", out)
    assert re.search(r"\d+ clamp reports in this stage:\n.*one per command", out)
    assert re.search(r"high_frequency_steer_command for \d+ commands", out)
    assert "blinker HAZARD, brake held (holding)" in out
    assert "remove_gear_command: 1" in out
    assert "wipers_on_headlights_on: 1" in out
    # The log is a candump -L file that python-can reads back, both directions in it.
    frames = list(can.LogReader(str(record)))
    assert {f.arbitration_id for f in frames} >= {0x100, 0x102, 0x200, 0x201, 0x202}
    assert any(not f.is_rx for f in frames)
    assert any(f.is_rx for f in frames)
    assert {f.channel for f in frames} == {"vigateway"}  # the demo's bus, not a made-up vcan0
    stamps = [f.timestamp for f in frames]
    assert stamps == sorted(stamps)  # one clock for both directions: never backwards
    if has_matplotlib:
        assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
