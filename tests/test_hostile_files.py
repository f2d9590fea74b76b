"""Hostile files and options: a clear one-line error, never a traceback or a hang.

The hostile-input list's item 12 (and the key, config and mapping halves of item 8's start-up).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from vigateway.cli import main
from vigateway.config import load_config
from vigateway.errors import ConfigError
from vigateway.link.auth import load_key
from vigateway.small_files import read_small_file


@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    path = tmp_path / "fifo.toml"
    os.mkfifo(path)
    return path


def test_a_fifo_is_refused_without_hanging(fifo: Path) -> None:
    with pytest.raises(ConfigError, match=r"fifo\.toml: not a regular file"):
        load_config(fifo)
    with pytest.raises(ConfigError, match="not a regular file"):
        read_small_file(fifo)


def test_a_device_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"/dev/zero: not a regular file"):
        load_config("/dev/zero")


def test_a_huge_file_is_refused(tmp_path: Path) -> None:
    big = tmp_path / "big.toml"
    with big.open("wb") as f:
        f.truncate(17 * 1024 * 1024)
    with pytest.raises(ConfigError, match="too large"):
        load_config(big)


def test_a_directory_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"not a regular file|cannot read"):
        load_config(tmp_path)


def test_a_key_file_that_is_a_fifo_or_a_device(fifo: Path) -> None:
    fifo.chmod(0o600)
    with pytest.raises(ConfigError, match="not a regular file"):
        load_key(fifo)


def test_toml_nested_thousands_deep(tmp_path: Path) -> None:
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ConfigError, match=r"deep\.toml: not valid TOML"):
        load_config(deep)


def test_a_mapping_that_is_a_fifo(tmp_path: Path, fifo: Path) -> None:
    config = tmp_path / "car.toml"
    config.write_text(f'[platform]\nmapping = "{fifo}"\n')
    with pytest.raises(ConfigError, match="not a regular file"):
        main(["--debug", "check", "--config", str(config)])


def test_a_dbc_that_is_a_fifo(
    tmp_path: Path, fifo: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "car.toml"
    config.write_text(f'[platform]\ndbc = "{fifo}"\n')
    assert main(["check", "--config", str(config)]) == 2
    assert "not a regular file" in capsys.readouterr().err


@pytest.mark.parametrize("port", ["70000", "-1", "1e20", "http"])
def test_a_port_out_of_range_is_an_option_error(
    port: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        main(["run", "--config", "configs/sim.toml", "--port", port])
    assert info.value.code == 2
    assert "not a port number" in capsys.readouterr().err


@pytest.mark.parametrize("rate", ["0", "-5", "nan", "inf"])
def test_send_needs_a_positive_rate(rate: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["send", "--rate", rate])
    assert "not a number > 0" in capsys.readouterr().err


@pytest.mark.parametrize("option", ["--plot", "--record"])
def test_demo_outputs_are_checked_before_it_runs(
    option: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "no" / "such" / "out.png"
    assert main(["demo", option, str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ")
    assert "no such directory" in err
    assert err.count("\n") == 1


def test_a_taken_port_is_one_line_and_nothing_runs(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        proc = subprocess.run(
            [
                *(sys.executable, "-m", "vigateway", "run"),
                *("--config", "configs/sim.toml", "--port", str(port)),
            ],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert lines == [f"error: cannot listen on udp 127.0.0.1:{port}: Address already in use"]
    assert "Traceback" not in proc.stdout


def test_run_checks_its_record_path_before_it_opens_a_bus(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "no" / "frames.log"
    assert main(["run", "--config", "configs/sim.toml", "--record", str(missing)]) == 2
    assert "--record: no such directory" in capsys.readouterr().err


def test_a_replay_dbc_that_is_a_fifo(
    tmp_path: Path, fifo: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "drive.log"
    log.write_text("(1.0) vcan0 200#0000000000000000\n")
    assert main(["replay", "decode", str(log), "--dbc", str(fifo)]) == 2
    assert "not a regular file" in capsys.readouterr().err
