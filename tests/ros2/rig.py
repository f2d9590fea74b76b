"""The ROS 2 tests' rig: a domain of their own on loopback, multicast off, a gateway on it.

Every test takes a fresh DDS domain id (from the process id and a counter: parallel runs do not
meet) and writes Cyclone DDS's XML for the processes it starts (``CYCLONEDDS_URI``); the gateway
builds the same from its ``[ros2]`` section. The gateway runs in the test's process on
python-can's virtual bus with the simulated vehicle, in real time (DDS has no other clock); the
waits are generous, for a loaded machine.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import itertools
import json
import os
import sys
import uuid
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import msgspec

from tests.node.harness import BASE
from tests.node.monitor import SafetyMonitor
from vigateway.bus import BusSettings
from vigateway.config import Config, parse_config
from vigateway.node.assembly import System, open_system

ROOT = Path(__file__).resolve().parents[2]
DBC = ROOT / "dbc" / "vigateway_dbw.dbc"
_counter = itertools.count()


def domain_id() -> int:
    """A domain of this test's own (1 to 200)."""
    return 1 + (os.getpid() * 7 + next(_counter)) % 200


def cyclone_xml(tmp: Path) -> Path:
    """Cyclone DDS's configuration for the test's other processes: loopback, no multicast."""
    path = tmp / "cyclonedds.xml"
    path.write_text(
        '<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface name="lo"/>'
        "</Interfaces><AllowMulticast>false</AllowMulticast></General><Discovery>"
        "<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>100"
        '</MaxAutoParticipantIndex><Peers><Peer address="127.0.0.1"/></Peers></Discovery>'
        "</Domain></CycloneDDS>"
    )
    return path


def config(domain: int, **ros2: object) -> Config:
    """The end-to-end tests' config, on ROS time, the ROS 2 link on ``domain``."""
    base = parse_config(BASE)
    return dataclasses.replace(
        base,
        node=msgspec.structs.replace(base.node, stamp_clock="realtime"),
        # Real time on a loaded machine: a little more slack than the virtual-time tests'.
        watchdog=msgspec.structs.replace(base.watchdog, command_timeout_ms=300),
        ros2=msgspec.structs.replace(base.ros2, enabled=True, domain_id=domain, **ros2),
    )


@contextlib.asynccontextmanager
async def gateway(cfg: Config) -> AsyncIterator[tuple[System, SafetyMonitor]]:
    """The gateway and the simulated vehicle on a fresh virtual bus; the monitor beside them."""
    channel = f"ros2-{uuid.uuid4().hex}"
    monitor = SafetyMonitor(channel, cfg, DBC)
    try:
        async with open_system(
            cfg, bus=BusSettings(interface="virtual", channel=channel), sim=True
        ) as system:
            yield system, monitor
    finally:
        monitor.close()
    monitor.assert_clean()
    # The gateway ended as it should: its orderly stop and the link's close raised nothing.
    assert system.task.done()
    assert system.task.exception() is None, repr(system.task.exception())


async def node(tmp: Path, *args: str) -> asyncio.subprocess.Process:
    """``python -m tests.ros2.standin ARGS`` with the test's DDS configuration."""
    env = os.environ | {"CYCLONEDDS_URI": cyclone_xml(tmp).as_uri()}
    return await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "tests.ros2.standin",
        *args,
        cwd=ROOT,
        env=env,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
    )


async def events(proc: asyncio.subprocess.Process, timeout: float) -> list[dict[str, Any]]:
    """Every JSON line the stand-in printed, once it ended (killed after ``timeout``)."""
    try:
        out, err = await asyncio.wait_for(proc.communicate(), timeout)
    except TimeoutError:
        proc.kill()
        out, err = await proc.communicate()
    lines = [json.loads(line) for line in out.decode().splitlines() if line.startswith("{")]
    assert proc.returncode == 0, (lines, err.decode()[-2000:])
    return lines
