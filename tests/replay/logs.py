"""Logs for the replay tests, written as candump -L lines."""

from __future__ import annotations

from pathlib import Path

from vigateway.config import parse_config
from vigateway.platforms.dbc import DbcPlatform
from vigateway.platforms.factory import build_platform
from vigateway.sim.ecu import SimEcu

CONFIG = parse_config('[platform]\nname = "reference"\n')
MS = 1_000_000
T0 = 1_733_000_000.0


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
