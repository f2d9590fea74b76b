"""``vigateway run`` as systemd runs it: notify socket, watchdog pings, SIGTERM -> orderly stop."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import sys
from pathlib import Path

import pytest

from vigateway.link.client import GatewayClient
from vigateway.messages import Gear, VehicleStateCommand

from .harness import drive

pytestmark = pytest.mark.asyncio

CONFIG = """
[platform]
name = "reference"
[bus]
interface = "virtual"
channel = "daemon-test"
[link]
udp_port = 0
[node]
features = ["gear"]
[sim]
enabled = true
"""


async def _notifications(sock: socket.socket, want: str, timeout: float) -> list[str]:
    """Datagrams from the notify socket until one contains ``want``."""
    loop = asyncio.get_running_loop()
    seen: list[str] = []
    end = loop.time() + timeout
    while not any(want in s for s in seen):
        left = end - loop.time()
        if left <= 0:
            raise AssertionError(f"no {want} in {seen}")
        data = await asyncio.wait_for(loop.sock_recv(sock, 4096), left)
        seen.append(data.decode())
    return seen


async def test_sd_notify_and_orderly_stop_on_sigterm(tmp_path: Path) -> None:
    config = tmp_path / "vigateway.toml"
    config.write_text(CONFIG)
    notify_path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(notify_path))
    sock.setblocking(False)
    env = {**os.environ, "NOTIFY_SOCKET": str(notify_path), "WATCHDOG_USEC": "400000"}
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "vigateway",
        "run",
        "--config",
        str(config),
        stdout=asyncio.subprocess.PIPE,
        env=env,
    )
    try:
        assert proc.stdout is not None
        port = None
        while port is None:
            line = await asyncio.wait_for(proc.stdout.readline(), 15)
            assert line, "the gateway ended before it listened"
            event = json.loads(line)
            if event["event"] == "link_listening":
                port = int(event["udp"].rsplit(":", 1)[1])
        ready = await _notifications(sock, "READY=1", 15)
        assert any("STATUS=" in s for s in ready)
        client = await GatewayClient.connect("127.0.0.1", port)
        client.engage()
        client.send(VehicleStateCommand(gear=Gear.DRIVE))
        for _ in range(100):  # 2 s of driving
            client.send(drive())
            await asyncio.sleep(0.02)
        pings = await _notifications(sock, "WATCHDOG=1", 5)
        assert pings
        proc.send_signal(signal.SIGTERM)
        stopping = await _notifications(sock, "STOPPING=1", 5)
        assert stopping
        rest = (await asyncio.wait_for(proc.stdout.read(), 30)).decode().splitlines()
        assert await asyncio.wait_for(proc.wait(), 5) == 0
        events = [json.loads(line) for line in rest if line.startswith("{")]
        stop = next(e for e in events if e["event"] == "stopping")
        assert stop["moving"] is True
        holding = [e for e in events if e["event"] == "phase" and e["phase"] == "holding"]
        assert holding
        assert holding[0]["reason"] == "shutdown"
        client.close()
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
        sock.close()
