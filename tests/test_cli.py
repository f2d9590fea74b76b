"""The command line: the demo runs the real safety core; errors are one line."""

from __future__ import annotations

import argparse
import subprocess
import sys
from collections.abc import Iterator

import pytest

from vigateway.cli import build_parser, main


def test_demo_shows_every_behaviour(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["explain"]) == 0
    out = capsys.readouterr().out
    assert "clamp_past_threshold (acceleration: 5.0 -> 3.0)" in out
    assert "stack asks PARK at 15 m/s -> gear sent: NO_COMMAND" in out
    assert "headlight sent: ON" in out
    assert "flagged after 8 samples" in out
    assert "state_transition_timeout (wiper: LOW -> OFF)" in out
    assert "holding      v=  0.00 m/s  a=-1.00 m/s2" in out
    assert out.count("blinker=HAZARD") >= 10


def test_demo_speed_changes_the_stop(capsys: pytest.CaptureFixture[str]) -> None:
    main(["explain", "--speed", "5"])
    assert "smooth stop from 5 m/s in 3.8 s" in capsys.readouterr().out


@pytest.mark.parametrize("speed", ["nan", "-3", "fast", "99"])
def test_demo_rejects_bad_speed(capsys: pytest.CaptureFixture[str], speed: str) -> None:
    with pytest.raises(SystemExit) as info:
        main(["explain", "--speed", speed])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "expected a speed from 1 to 35 m/s" in err
    assert "Traceback" not in err


def test_module_entry_point_and_version() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "vigateway", "--version"], capture_output=True, text=True, check=True
    )
    assert out.stdout.startswith("vigateway ")


def test_closed_pipe_is_not_an_error() -> None:
    # A fixed command line through the shell, so that `head` closes the pipe early.
    proc = subprocess.run(  # noqa: S602
        f"{sys.executable} -m vigateway explain | head -1",
        shell=True,
        capture_output=True,
        text=True,
        check=True,
    )
    assert proc.stdout.startswith("vigateway explain")
    assert proc.stderr == ""


def _parsers(parser: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _parsers(sub)


def test_every_config_option_says_what_it_is() -> None:
    configs = [
        (parser.prog, action)
        for parser in _parsers(build_parser())
        for action in parser._actions
        if "--config" in action.option_strings
    ]
    assert len(configs) >= 7  # run, sim, check, demo, explain, replay vi, replay gateway
    assert [prog for prog, action in configs if not action.help] == []
