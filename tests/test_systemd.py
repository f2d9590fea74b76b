"""The systemd unit passes ``systemd-analyze verify``; the network files name their interfaces."""

from __future__ import annotations

import configparser
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SYSTEMD = Path(__file__).resolve().parents[1] / "systemd"


def test_unit_verifies(tmp_path: Path) -> None:
    analyze = shutil.which("systemd-analyze")
    if analyze is None:
        pytest.skip("systemd-analyze is not installed")
    vigateway = Path(sys.executable).with_name("vigateway")
    if not vigateway.exists():
        pytest.skip(f"{vigateway} is not installed (pip install -e .)")
    text = (SYSTEMD / "vigateway.service").read_text()
    unit = tmp_path / "vigateway.service"
    unit.write_text(text.replace("/usr/local/bin/vigateway", str(vigateway)))
    result = subprocess.run(
        [analyze, "verify", str(unit)], capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stderr
    assert "vigateway.service" not in result.stderr  # no warning about the unit itself


def test_unit_is_notify_with_watchdog() -> None:
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.read(SYSTEMD / "vigateway.service")
    service = unit["Service"]
    assert service["Type"] == "notify"
    assert service["WatchdogSec"] == "2s"
    assert service["Restart"] == "on-failure"
    assert "vigateway run --config" in service["ExecStart"]


@pytest.mark.parametrize(
    ("name", "section", "key", "value"),
    [
        ("80-can0.network", "Match", "Name", "can0"),
        ("80-can0.network", "CAN", "BitRate", "500K"),
        ("80-vcan0.netdev", "NetDev", "Kind", "vcan"),
        ("80-vcan0.network", "Match", "Name", "vcan0"),
    ],
)
def test_network_files(name: str, section: str, key: str, value: str) -> None:
    parser = configparser.ConfigParser(strict=False, interpolation=None)
    parser.read(SYSTEMD / name)
    assert parser[section][key] == value
