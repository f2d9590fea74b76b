"""`vigateway run --config configs/ros2.toml`, as shipped, driven by a ROS 2 node."""

from __future__ import annotations

import asyncio
import signal
import sys
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds", reason="the ros2 extra is not installed")

from .rig import ROOT, domain_id, events, node

pytestmark = pytest.mark.asyncio


async def test_the_shipped_config_is_driven_by_a_ros2_node(tmp_path: Path) -> None:
    domain = domain_id()
    shipped = (ROOT / "configs" / "ros2.toml").read_text()
    assert "domain_id = 0\n" in shipped
    config = tmp_path / "ros2.toml"
    config.write_text(shipped.replace("domain_id = 0\n", f"domain_id = {domain}\n"))
    gw = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "vigateway", "run", "--config", str(config), "--port", "0",
        cwd=ROOT, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT,
    )  # fmt: skip
    assert gw.stdout is not None
    try:
        lines: list[str] = []
        while not any("ros2_listening" in line for line in lines):
            line = (await asyncio.wait_for(gw.stdout.readline(), 60)).decode()
            assert line, "".join(lines)
            lines.append(line)
        proc = await node(tmp_path, "--domain", str(domain), "--drive", "3", "--timeout", "60")
        got = await events(proc, 90)
        assert [e["event"] for e in got] == ["engaged", "drove", "hazards"], got
        assert got[1]["top_mps"] > 1.0
    finally:
        if gw.returncode is None:
            gw.send_signal(signal.SIGTERM)
        out, _ = await asyncio.wait_for(gw.communicate(), 60)
    assert gw.returncode == 0, out.decode()[-3000:]
