"""WATCHDOG=1 comes from the TX cycle: when the cycle is stuck, the pings stop (and systemd,
after ``WatchdogSec``, kills and restarts the gateway)."""

from __future__ import annotations

import asyncio
import socket
import threading
from collections.abc import Callable
from pathlib import Path

import can
import pytest

from tests.node.harness import running
from vigateway.node.sdnotify import SdNotify
from vigateway.platforms.interface import FrameSender


class _Gate:
    """A send that hangs (as a driver call can) while ``stuck`` is set."""

    def __init__(self, marker: Callable[[bytes], None]) -> None:
        self.stuck = threading.Event()
        self.release = threading.Event()
        self.entered = threading.Event()
        self._marker = marker

    def wrap(self, send: FrameSender) -> FrameSender:
        def gated(frame: can.Message) -> None:
            if self.stuck.is_set():
                self.stuck.clear()
                self._marker(b"TEST=stuck")  # in order with the notifications: same socket
                self.entered.set()
                self.release.wait(10)
                self._marker(b"TEST=released")
            send(frame)

        return gated


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_watchdog_pings_stop_while_the_tx_cycle_is_stuck(tmp_path: Path) -> None:
    path = str(tmp_path / "notify.sock")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(path)
    server.settimeout(0.1)
    marker_sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    got: list[str] = []
    done = threading.Event()

    def collect() -> None:
        while not done.is_set():
            try:
                got.append(server.recv(4096).decode())
            except TimeoutError:
                continue

    thread = threading.Thread(target=collect, daemon=True)
    thread.start()
    gate = _Gate(lambda data: marker_sock.sendto(data, path) and None)
    try:
        async with running(wrap_send=gate.wrap) as rig:
            notify = SdNotify({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "40000"})
            assert notify.watchdog_interval_s == 0.02
            rig.gateway.watchdog.notify = notify
            await rig.until(lambda: got.count("WATCHDOG=1") >= 5)
            gate.stuck.set()
            # The next send hangs the loop; a thread lets it go after a while.
            releaser = threading.Timer(0.5, gate.release.set)
            releaser.start()
            await rig.until(lambda: "TEST=released" in got)
            count = len(got)
            await rig.until(lambda: got[count:].count("WATCHDOG=1") >= 3)
            releaser.join()
    finally:
        done.set()
        thread.join()
        server.close()
        marker_sock.close()
    stuck, released = got.index("TEST=stuck"), got.index("TEST=released")
    assert "WATCHDOG=1" in got[:stuck]
    assert "WATCHDOG=1" not in got[stuck:released]
    assert "WATCHDOG=1" in got[released:]


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_watchdog_pings_stop_when_only_the_tx_task_hangs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The loop runs on (the link answers, the watchdog task ticks), the TX cycle does not."""
    path = str(tmp_path / "notify.sock")
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as server:
        server.bind(path)
        server.setblocking(False)

        seen = [0]

        def pings() -> int:
            """WATCHDOG=1 so far."""
            while True:
                try:
                    seen[0] += server.recv(4096) == b"WATCHDOG=1"
                except BlockingIOError:
                    return seen[0]

        async with running() as rig:
            g = rig.gateway
            g.watchdog.notify = SdNotify({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "40000"})
            await rig.until(lambda: pings() >= 3)
            hang = asyncio.Event()

            async def hung(deadline: float, earliest_prompt: float) -> bool:
                await hang.wait()
                return False

            monkeypatch.setattr(g.schedule, "wait_for_cycle", hung)
            await asyncio.sleep(0.1)  # the cycle in flight ends, the next one hangs
            before = pings()
            cycles = g.counts["tx_ok"] + g.counts["tx_not_engaged"]
            await asyncio.sleep(0.3)
            assert pings() == before
            assert g.counts["tx_ok"] + g.counts["tx_not_engaged"] == cycles
            rig.client.drain()
            await rig.client.wait_for("status")  # the rest of the gateway goes on (1 Hz)
            monkeypatch.undo()
            hang.set()
            await rig.until(lambda: pings() >= before + 3)
