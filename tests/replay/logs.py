"""Logs for the replay tests, written as candump -L lines."""

from __future__ import annotations

from pathlib import Path

import pytest

from vigateway.config import parse_config
from vigateway.platforms.dbc import DbcPlatform
from vigateway.platforms.factory import build_platform
from vigateway.sim.ecu import SimEcu

CONFIG = parse_config('[platform]\nname = "reference"\n')
MS = 1_000_000
T0 = 1_733_000_000.0
REALDATA = Path(__file__).resolve().parents[3] / "shared" / "realdata"


def reference_mapping() -> DbcPlatform:
    platform = build_platform(CONFIG, lambda frame: None)
    assert isinstance(platform, DbcPlatform)
    return platform


def vehicle_log(path: Path, seconds: float = 2.0, *, speed: float = 5.0) -> list[str]:
    """The reference vehicle's reports as the simulated ECU sends them, moving at ``speed``."""
    ecu = SimEcu(reference_mapping().mapping)
    ecu.model.velocity_mps = speed
    lines = []
    now = 0
    while now <= seconds * 1e9:
        ecu.model.velocity_mps = speed  # held: no commands arrive in a log
        for frame in ecu.due_reports(now):
            t = T0 + now / 1e9
            lines.append(f"({t:.6f}) vcan0 {frame.arbitration_id:03X}#{frame.data.hex().upper()} R")
        now += 5 * MS
    path.write_text("\n".join(lines) + "\n")
    return lines


HONDA_MAPPING = """
# A read-only view of a 2019 Honda Civic (opendbc's DBC): enough to replay a recording.
[platform]
name = "honda_civic_readonly"
dbc = "{dbc}"
wheelbase_m = 2.7
steering_ratio = 15.3

[[rx]]
message = "ENGINE_DATA"
cycle_ms = 10
counter = "COUNTER"
signals.XMISSION_SPEED = {{ field = "odometry.velocity_mps", scale = 3.6 }}

[[rx]]
message = "STEERING_SENSORS"
cycle_ms = 10
counter = "COUNTER"
[rx.signals.STEER_ANGLE]
field = "odometry.front_wheel_angle_rad"
steering_ratio = true
degrees = true
"""


def honda_readonly(tmp_path: Path) -> tuple[Path, Path]:
    """A real Honda log and a config of its read-only view (skips where the data is absent)."""
    log = REALDATA / "candump_real" / "honda_civic_typeR_2019__candump-2023-01-19_131743.log"
    dbc = REALDATA / "opendbc" / "cantools_patched"
    dbc = dbc / "honda_civic_hatchback_ex_2017_can_generated.patched.dbc"
    if not log.exists() or not dbc.exists():
        pytest.skip("the shared real data (a Honda log and opendbc's DBC) is absent")
    (tmp_path / "honda.toml").write_text(HONDA_MAPPING.format(dbc=dbc.as_posix()))
    config = tmp_path / "honda_config.toml"
    config.write_text(
        '[platform]\nname = "dbc"\nmapping = "honda.toml"\n[watchdog]\nstartup_timeout_ms = 500\n'
    )
    return log, config
