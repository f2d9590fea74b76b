"""A second gateway on the same DDS domain refuses to start, and the first one says so loudly.

Covers the hostile-input list's item 3. The first gateway runs in the test's process; the
second is ``vigateway run`` in a process of its own on the same domain (another virtual bus:
the CAN side cannot tell), as a second vehicle PC on the same network would be.
"""

from __future__ import annotations

import asyncio
import os
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds", reason="the ros2 extra is not installed")

from .rig import ROOT, config, domain_id, gateway

pytestmark = pytest.mark.asyncio


def _config_file(tmp: Path, domain: int) -> Path:
    path = tmp / "second.toml"
    path.write_text(
        '[platform]\nname = "reference"\n[link]\nudp_port = 0\n'
        f'[ros2]\nenabled = true\ndomain_id = {domain}\ninterface = "lo"\n'
    )
    return path


async def test_a_second_gateway_on_the_domain_does_not_start(tmp_path: Path) -> None:
    domain = domain_id()
    async with gateway(config(domain)) as (system, _monitor):
        g = system.gateway
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "vigateway",
            "run",
            "--config",
            str(_config_file(tmp_path, domain)),
            "-i",
            "virtual",
            "-c",
            f"second-{os.getpid()}",
            cwd=ROOT,
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE,
        )
        try:
            out, err = await asyncio.wait_for(proc.communicate(), 60)
        finally:
            if proc.returncode is None:
                proc.kill()
        text = (out + err).decode()
        assert proc.returncode != 0, text
        assert "another vehicle interface is on DDS domain" in text, text
        assert "not starting" in text
        assert "/vehicle/status/velocity_status" in text  # it names what the other one has
        assert "Traceback" not in text
        # The first one saw the second while it was there, and said so (within its next look).
        end = time.monotonic() + 10
        while g.counts["ros2_other_gateway"] == 0 and time.monotonic() < end:
            await asyncio.sleep(0.1)
        assert g.counts["ros2_other_gateway"] >= 1, dict(g.counts)
        assert not system.task.done()  # and drove on: saying so is all it does
