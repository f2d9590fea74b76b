"""The command line: the demo runs the real safety core; errors are one line."""

from __future__ import annotations

import argparse
import io
import math
import os
import re
import subprocess
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from vigateway.bus import BusSettings, open_bus
from vigateway.cli import build_parser, main
from vigateway.cli.options import bus_settings
from vigateway.config import load_config
from vigateway.errors import ConfigError
from vigateway.node.assembly import config_bus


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


def test_explain_at_30_mps_shows_the_envelope_within_4_mps2(
    capsys: pytest.CaptureFixture[str],
) -> None:
    main(["explain", "--speed", "30"])
    out = capsys.readouterr().out
    line = re.search(
        r"envelope at 30 m/s: steer 0.331 rad -> ([\d.]+) rad: lateral acceleration "
        r"([\d.]+) m/s2 \(limit 4\), its change at most ([\d.]+) m/s3 \(limit 6\)",
        out,
    )
    assert line is not None
    # 0.331 rad at 30 m/s would be 110 m/s^2 (2.7 m wheelbase): now the limit, reached at 6 m/s^3.
    assert float(line[2]) <= 4.0
    assert float(line[2]) == pytest.approx(4.0)
    assert float(line[3]) <= 6.0
    assert 900 * math.tan(float(line[1])) / 2.7 == pytest.approx(4.0, abs=0.05)
    assert "limited by: lateral_acceleration, lateral_jerk" in out


def test_explain_takes_the_envelope_of_its_config(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "car.toml"
    cfg.write_text(
        "[platform]\nwheelbase_m = 3.0\n[envelope]\nlat_acc_mps2 = [[0, 2.0], [40, 1.0]]\n"
    )
    main(["explain", "--speed", "20", "--config", str(cfg)])
    assert "lateral acceleration 1.50 m/s2 (limit 1.5)" in capsys.readouterr().out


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


@pytest.mark.parametrize("ms", ["0", "-5", "nan", "inf", "soon", "1e9"])
def test_sim_rejects_a_bad_enable_timeout(capsys: pytest.CaptureFixture[str], ms: str) -> None:
    with pytest.raises(SystemExit) as info:
        main(["sim", "--config", "configs/vcan0.toml", "--enable-timeout", ms])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"{ms!r} is not a time in (0, 3.6e+06] milliseconds" in err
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


def test_every_option_and_subcommand_has_a_help_text() -> None:
    missing = []
    for parser in _parsers(build_parser()):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                missing += [
                    f"{parser.prog} {c.dest}" for c in action._choices_actions if not c.help
                ]
            elif not action.help:
                missing.append(f"{parser.prog} {action.option_strings or action.dest}")
    assert missing == []


def test_names_lists_do_not_swallow_the_logs() -> None:
    argv = ["replay", "decode", "--messages", "A,B", "--messages", "C", "x.log", "--dbc", "d"]
    args = build_parser().parse_args(argv)
    assert args.messages == ["A", "B", "C"]
    assert args.logs == ["x.log"]
    with pytest.raises(SystemExit):
        build_parser().parse_args(["replay", "decode", "x.log", "--dbc", "d", "--signals", ","])


def _options(parser: argparse.ArgumentParser) -> set[str]:
    return {option for action in parser._actions for option in action.option_strings}


def test_bus_options_are_python_cans() -> None:
    import can.cli  # noqa: PLC0415

    reference = argparse.ArgumentParser()
    can.cli.add_bus_arguments(reference)
    theirs = _options(reference) - {"-h", "--help"}
    assert {"-i", "-c", "-b", "--fd", "--data-bitrate", "--bus-kwargs"} <= theirs
    subcommands = {p.prog.removeprefix("vigateway "): p for p in _parsers(build_parser())}
    for name in ("run", "sim", "replay play"):
        assert theirs <= _options(subcommands[name]), name


def test_bus_options_override_the_config(tmp_path: Path) -> None:
    config_file = tmp_path / "car.toml"
    config_file.write_text(
        '[bus]\ninterface = "socketcan"\nchannel = "can0"\nbitrate = 500000\n'
        "[bus.kwargs]\nreceive_own_messages = false\n"
    )
    base = config_bus(load_config(config_file))
    assert base == BusSettings(
        "socketcan", "can0", 500000, kwargs=(("receive_own_messages", False),)
    )
    channel = f"cli-{uuid.uuid4().hex}"
    argv = ["run", "--config", str(config_file), "-i", "virtual", "-c", channel, "-b", "250000"]
    argv += ["--fd", "--data-bitrate", "2000000", "--bus-kwargs", "receive_own_messages=True"]
    settings = bus_settings(build_parser().parse_args(argv), base)
    assert settings == BusSettings(
        "virtual",
        channel,
        250000,
        fd=True,
        data_bitrate=2000000,
        kwargs=(("receive_own_messages", True),),
    )
    bus = open_bus(settings)  # the keywords reach python-can's bus class
    try:
        assert bus.receive_own_messages is True  # type: ignore[attr-defined]
    finally:
        bus.shutdown()
    # Nothing given: the config's bus as it is.
    assert (
        bus_settings(build_parser().parse_args(["run", "--config", str(config_file)]), base) == base
    )


def _modules_after(argv: list[str]) -> set[str]:
    """The heavy modules a command line imports (in a fresh interpreter)."""
    code = (
        "import sys\n"
        "from vigateway.cli import main\n"
        "try:\n"
        f"    main({argv!r})\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = ('numpy', 'pyarrow', 'cantools', 'can', 'asyncio',\n"
        "         'vigateway.replay', 'vigateway.node')\n"
        "print('imported:', *(m for m in heavy if m in sys.modules))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    (line,) = [ln for ln in done.stdout.splitlines() if ln.startswith("imported:")]
    return set(line.split()[1:])


def test_only_the_subcommand_asked_for_is_imported() -> None:
    assert _modules_after(["--version"]) == set()
    assert _modules_after(["send", "--help"]) & {"numpy", "pyarrow", "vigateway.replay"} == set()
    assert _modules_after(["run", "--help"]) & {"numpy", "pyarrow", "vigateway.replay"} == set()
    assert {"numpy", "vigateway.replay"} <= _modules_after(["replay", "decode", "--help"])


def test_debug_goes_before_or_after_the_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (
        ["--debug", "check", "--config", "/nonexistent"],
        ["check", "--config", "/nonexistent", "--debug"],
    ):
        with pytest.raises(ConfigError):
            main(argv)
    assert main(["check", "--config", "/nonexistent"]) == 2
    assert capsys.readouterr().err.startswith("error: /nonexistent: cannot read")
    assert build_parser().parse_args(["replay", "decode", "x.log", "--dbc", "y", "--debug"]).debug


def test_the_demo_plot_shows_the_phases_and_the_stop() -> None:
    pytest.importorskip("matplotlib")
    from vigateway.cli.demo import _Run, _Sample, figure  # noqa: PLC0415

    run = _Run(system=None, out=io.StringIO())  # type: ignore[arg-type] (only the samples)
    phases = ["waiting"] + ["active"] * 10 + ["stopping"] * 10 + ["holding"] * 5
    for k, phase in enumerate(phases):
        requested = (5.0, 1.0, 0.0) if k <= 12 else (math.nan,) * 3
        run.samples.append(_Sample(k * 0.1, requested, (5.0, 1.0, 0.0), (4.0, 1.0, 0.0), phase))
    run.last_command_t, run.stop_t = 1.2, 1.4
    run.events.append((0.3, "clamp_past_threshold (acceleration)"))
    fig = figure(run)
    speed = fig.axes[0]
    spans = {p.get_label(): p for p in speed.patches}
    assert set(spans) == {"phase: active", "phase: stopping", "phase: holding"}
    lines = {line.get_label(): line for line in speed.get_lines()}
    assert lines["the stack's last command"].get_xdata()[0] == 1.2
    assert lines["watchdog stop: first stop frame"].get_xdata()[0] == 1.4
    requested = lines["requested by the stack"].get_ydata()
    assert not any(math.isnan(v) for v in requested[:13])
    assert all(math.isnan(v) for v in requested[13:])  # not drawn after the stack fell silent
    assert fig.texts[0].get_text().startswith("vigateway demo: ")  # the title
    assert [ax.get_ylabel() for ax in fig.axes] == [
        "speed [m/s]",
        "acceleration [m/s²]",
        "tire angle [rad]",
    ]


def test_shell_completion_completes_subcommands_and_their_options(tmp_path: Path) -> None:
    pytest.importorskip("argcomplete")
    out = tmp_path / "completions"

    def complete(line: str) -> set[str]:
        env = {
            **os.environ,
            "_ARGCOMPLETE": "1",
            "COMP_LINE": line,
            "COMP_POINT": str(len(line)),
            "_ARGCOMPLETE_STDOUT_FILENAME": str(out),
        }
        subprocess.run([sys.executable, "-m", "vigateway"], env=env, check=True, timeout=120)
        return set(out.read_text().replace("\v", " ").split())

    assert complete("vigateway se") == {"send"}
    assert complete("vigateway send --ha") == {"--hazards"}
    assert complete("vigateway replay decode --me") == {"--messages"}
    assert {"socketcan", "virtual"} <= complete("vigateway run -i ")


def test_the_manual_page_has_every_subcommand_and_option(tmp_path: Path) -> None:
    manpage = pytest.importorskip("argparse_manpage.manpage")
    page = str(manpage.Manpage(build_parser()))
    for name, parser in {p.prog: p for p in _parsers(build_parser())}.items():
        assert name in page
        for option in _options(parser) - {"-h", "--help"}:
            assert option.replace("-", r"\-") in page or option in page, (name, option)


@pytest.mark.parametrize(
    "argv",
    [
        ["replay", "play", "x.log", "--start", "nan"],  # hung on a long log, exited 0 on a short
        ["replay", "play", "x.log", "--stop", "inf"],
        ["replay", "play", "x.log", "--speed", "1e-300"],  # OverflowError in the player
        ["replay", "play", "x.log", "--speed", "0"],
        ["replay", "play", "x.log", "--skip-first", "-1"],
        ["replay", "gateway", "x.log", "--config", "c.toml", "--speed", "1e-300"],
        ["replay", "gateway", "x.log", "--config", "c.toml", "--speed", "1e400"],
        ["sim", "--duration", "inf"],
        ["sim", "--duration", "nan"],
    ],
)
def test_every_number_option_refuses_nan_infinity_and_overflow(
    capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {argv[-2]}: not " in err
    assert "Traceback" not in err


def test_a_number_option_at_its_bounds_is_taken() -> None:
    parser = build_parser()
    args = parser.parse_args(["replay", "play", "x.log", "--speed", "1000", "--start=-1e12"])
    assert (args.speed, args.start) == (1000.0, -1e12)
