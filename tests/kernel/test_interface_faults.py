"""The interface under the gateway fails the way the kernel fails it.

- ``ip link set IF down`` (sends fail with ``ENETDOWN``), then ``up``;
- ``ip link del IF`` (``ENXIO``/``ENODEV``), then the interface comes back (a USB adapter
  unplugged and plugged in again);
- a TX queue that refuses frames (``ENOBUFS`` from a ``tbf`` queueing discipline that drops
  what it cannot send).

Each is the critical stop; once the bus is back the gateway reopens it and stays disengaged
until an explicit engage. The vehicle is on the far side of a ``vxcan`` pair or of the kernel's
CAN gateway (``can-gw``), so that only the gateway's interface fails, as on a car.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest

from vigateway.link.client import GatewayClient

from .rig import (
    engage,
    gateway,
    join,
    moving,
    processes,
    seconds,
    sh,
    status,
    streaming,
    vcan,
    vehicle,
    vxcan,
)

pytestmark = [pytest.mark.kernel, pytest.mark.asyncio]


def _counter(s: dict[str, Any], name: str) -> int:
    return int(s["counters"].get(name, 0))


async def _bus_error_stop(client: GatewayClient, bus_state: str) -> dict[str, Any]:
    return await status(
        client,
        lambda s: (
            "bus_error" in s["critical"]
            and s["bus"] == bus_state
            and s["phase"] in ("stopping", "holding")
        ),
        seconds(5),
    )


async def _resumes_only_after_engage(client: GatewayClient, *, reopened: bool = True) -> None:
    """Back on the bus (after a reopen: disengaged); fresh commands alone do not resume; an
    engage does. Without a reopen the vehicle may have stayed engaged or dropped out on its own
    (its command timeout, while most frames were refused): either is right."""
    await status(
        client, lambda s: s["bus"] == "ok" and not (reopened and s["engaged"]), seconds(10)
    )
    client.drain()
    await asyncio.sleep(seconds(1))  # fresh commands, no engage
    statuses = [m for m in client.drain() if m["type"] == "status"]
    assert statuses
    assert all(s["phase"] != "active" for s in statuses), statuses[-1]
    engage(client)
    await status(client, lambda s: s["phase"] == "active" and s["engaged"], seconds(10))


@contextlib.asynccontextmanager
async def _driving_across_vxcan(workdir: Path) -> AsyncIterator[tuple[str, GatewayClient]]:
    """The gateway on one end of a vxcan pair, the vehicle on the other, the car moving; yields
    the gateway's interface and the stack's client (still streaming)."""
    with vxcan() as (near, far):
        async with processes() as procs:
            await vehicle(procs, far, workdir)
            _gw, client = await gateway(procs, near, workdir)
            async with streaming(client):
                await moving(client)
                yield near, client


async def test_interface_down_then_up(tmp_path: Path) -> None:
    async with _driving_across_vxcan(tmp_path) as (near, client):
        sh("ip", "link", "set", near, "down")
        await _bus_error_stop(client, "gone")
        # A raw socket binds to a down interface: the reopen waits for it to be up.
        down = await status(client, lambda s: _counter(s, "bus_reopen_failed") >= 2, seconds(10))
        assert _counter(down, "bus_reopened") == 0, down["counters"]
        sh("ip", "link", "set", near, "up")
        back = await status(client, lambda s: _counter(s, "bus_reopened") >= 1, seconds(10))
        assert _counter(back, "bus_gone") == 1, back["counters"]
        await _resumes_only_after_engage(client)


async def test_interface_removed_then_back(tmp_path: Path) -> None:
    with vcan() as car:
        async with processes() as procs:
            await vehicle(procs, car, tmp_path)
            with vcan() as near:
                join(near, car)
                _gw, client = await gateway(procs, near, tmp_path)
                async with streaming(client):
                    await moving(client)
                    sh("ip", "link", "del", near)  # can-gw forgets its routes with it
                    await _bus_error_stop(client, "gone")
                    await status(
                        client, lambda s: _counter(s, "bus_reopen_failed") >= 2, seconds(10)
                    )
                    sh("ip", "link", "add", near, "type", "vcan")
                    sh("ip", "link", "set", near, "up")
                    join(near, car)
                    await status(client, lambda s: _counter(s, "bus_reopened") >= 1, seconds(10))
                    await _resumes_only_after_engage(client)


async def test_a_tx_queue_that_refuses_frames(tmp_path: Path) -> None:
    async with _driving_across_vxcan(tmp_path) as (near, client):
        # About 8 frames/s pass the filter; the gateway sends about 110: the rest are
        # refused with ENOBUFS, retried, then failed cycles in a row are critical.
        tbf = ("tbf", "rate", "1kbit", "burst", "32", "limit", "32")
        sh("tc", "qdisc", "add", "dev", near, "root", *tbf)
        stop = await _bus_error_stop(client, "send_failing")
        assert _counter(stop, "tx_retry") > 0, stop["counters"]
        assert _counter(stop, "tx_failed") > 0, stop["counters"]
        assert _counter(stop, "bus_gone") == 0, stop["counters"]
        sh("tc", "qdisc", "del", "dev", near, "root")
        await _resumes_only_after_engage(client, reopened=False)
