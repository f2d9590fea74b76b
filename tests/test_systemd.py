"""The systemd files: the unit template verifies, the user and the modules are declared, the
network files name their interfaces, and the unit's command line is one ``vigateway`` takes."""

from __future__ import annotations

import configparser
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from vigateway.cli import build_parser

SYSTEMD = Path(__file__).resolve().parents[1] / "systemd"
TEMPLATE = SYSTEMD / "vigateway@.service"


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.skip(f"{name} is not installed")
    return path


def _unit() -> configparser.ConfigParser:
    # Repeated keys (empty CapabilityBoundingSet= resets) are allowed in units.
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.optionxform = str  # type: ignore[assignment,method-assign]
    unit.read(TEMPLATE)
    return unit


@pytest.mark.parametrize("instance", ["can0", "vcan0"])
def test_template_verifies(tmp_path: Path, instance: str) -> None:
    analyze = _tool("systemd-analyze")
    vigateway = Path(sys.executable).with_name("vigateway")
    if not vigateway.exists():
        pytest.skip(f"{vigateway} is not installed (pip install -e .)")
    text = TEMPLATE.read_text().replace("/opt/vigateway/bin/vigateway", str(vigateway))
    (tmp_path / TEMPLATE.name).write_text(text)
    unit = tmp_path / f"vigateway@{instance}.service"
    result = subprocess.run(
        [analyze, "verify", str(unit)], capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stderr
    assert "vigateway@" not in result.stderr  # no warning about the unit itself


def test_template_is_notify_bound_to_its_interface() -> None:
    unit = _unit()
    service = unit["Service"]
    assert service["Type"] == "notify"
    assert service["WatchdogSec"] == "2s"
    assert service["Restart"] == "on-failure"
    assert unit["Unit"]["BindsTo"] == "sys-subsystem-net-devices-%i.device"
    assert "sys-subsystem-net-devices-%i.device" in unit["Unit"]["After"]
    assert unit["Unit"]["StartLimitBurst"]
    assert "/etc/vigateway/%i.toml" in service["ExecStart"]


def test_template_hardening() -> None:
    service = _unit()["Service"]
    assert service["CapabilityBoundingSet"] == ""  # raw CAN sockets need no capability
    assert service["AmbientCapabilities"] == ""
    assert service["NoNewPrivileges"] == "yes"
    assert service["ProtectSystem"] == "strict"
    assert service["RuntimeDirectory"] == "vigateway/%i"
    families = set(service["RestrictAddressFamilies"].split())
    assert {"AF_CAN", "AF_UNIX", "AF_NETLINK"} <= families
    assert service["IPAddressAllow"] == "localhost"  # INET for the loopback link only
    assert service["User"] == "vigateway"

    # Real-time, low: its deadlines on a loaded PC; children start as ordinary processes.
    assert service["CPUSchedulingPolicy"] == "fifo"
    assert 1 <= int(service["CPUSchedulingPriority"]) <= 20
    assert service["CPUSchedulingResetOnFork"] == "yes"


def test_exec_start_is_a_command_line_vigateway_takes() -> None:
    argv = shlex.split(_unit()["Service"]["ExecStart"].replace("%i", "can0"))
    assert Path(argv[0]).name == "vigateway"
    args = build_parser().parse_args(argv[1:])
    assert args.config == "/etc/vigateway/can0.toml"
    assert args.channel == "can0"


def test_documentation_is_where_the_install_puts_the_readme() -> None:
    readme = (SYSTEMD.parent / "README.md").read_text()
    install = readme.split("## Install on a vehicle PC", 1)[1]
    src = re.search(r"from a clone in\s+`([^`]+)`", install)
    assert src is not None
    assert re.search(rf"pip install [^\n]*{re.escape(src[1])}\s", install)  # the package itself
    documentation = _unit()["Unit"]["Documentation"].split()
    assert f"file://{src[1]}/README.md" in documentation


def test_sysusers_creates_the_user(tmp_path: Path) -> None:
    sysusers = _tool("systemd-sysusers")
    (tmp_path / "etc").mkdir()
    result = subprocess.run(
        [sysusers, f"--root={tmp_path}", str(SYSTEMD / "vigateway.sysusers")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    users = {line.split(":")[0] for line in (tmp_path / "etc/passwd").read_text().splitlines()}
    groups = {line.split(":")[0] for line in (tmp_path / "etc/group").read_text().splitlines()}
    assert "vigateway" in users
    assert "vigateway" in groups


def test_modules_load_file() -> None:
    lines = (SYSTEMD / "vigateway-can.conf").read_text().splitlines()
    modules = {line.strip() for line in lines if line.strip() and not line.startswith("#")}
    assert modules == {"can", "can_raw", "vcan"}


@pytest.mark.parametrize(
    ("name", "section", "key", "value"),
    [
        ("80-can0.network", "Match", "Name", "can0"),
        ("80-can0.network", "CAN", "BitRate", "500K"),
        ("80-can0.network", "CAN", "RestartSec", "100ms"),
        ("80-vcan0.netdev", "NetDev", "Kind", "vcan"),
        ("80-vcan0.network", "Match", "Name", "vcan0"),
    ],
)
def test_network_files(name: str, section: str, key: str, value: str) -> None:
    parser = configparser.ConfigParser(strict=False, interpolation=None)
    parser.read(SYSTEMD / name)
    assert parser[section][key] == value


def test_the_units_exposure_is_at_most_two(tmp_path: Path) -> None:
    """``systemd-analyze security``'s score of the unit as installed (offline: no manager)."""
    analyze = _tool("systemd-analyze")
    unit = tmp_path / "vigateway@vcan0.service"
    unit.write_text(TEMPLATE.read_text())
    result = subprocess.run(
        [analyze, "security", "--offline=true", "--no-pager", str(unit)],
        capture_output=True,
        text=True,
        check=False,
    )
    line = next(ln for ln in result.stdout.splitlines() if "Overall exposure level" in ln)
    score = float(line.split(":", 1)[1].split()[0])
    assert score <= 2.0, line
