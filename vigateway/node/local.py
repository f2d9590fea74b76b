"""A whole system in one process: the gateway, the simulated vehicle and a link client.

On python-can's virtual bus (a channel of its own) and UDP on loopback (a free port). Used by
``vigateway demo`` and the end-to-end tests; nothing in it is a stand-in.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import uuid
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

import can
import msgspec

from vigateway.bus import ManagedBus
from vigateway.config import Config
from vigateway.link.client import GatewayClient
from vigateway.node.gateway import Gateway
from vigateway.node.record import Recorder
from vigateway.platforms.base import FrameSender
from vigateway.platforms.dbc import DbcPlatform
from vigateway.platforms.factory import build_platform
from vigateway.sim.ecu import SimEcu, serve


def _virtual(channel: str) -> can.BusABC:
    return can.Bus(interface="virtual", channel=channel)


@dataclass
class LocalSystem:
    """The running parts."""

    gateway: Gateway
    ecu: SimEcu
    client: GatewayClient
    shutdown: asyncio.Event
    channel: str
    """The virtual bus channel (another bus opened on it sees every frame)."""
    task: asyncio.Task[None]
    """The gateway's run (it ends with the gateway's error, if the gateway fails)."""


@contextlib.asynccontextmanager
async def local_system(
    config: Config,
    *,
    recorder: Recorder | None = None,
    wrap_send: Callable[[FrameSender], FrameSender] | None = None,
    open_bus: Callable[[str], can.BusABC] = _virtual,
) -> AsyncIterator[LocalSystem]:
    """Start everything; on exit, stop the gateway in order, then the vehicle.

    ``open_bus`` opens the gateway's bus on a virtual channel (and again when the gateway
    reopens it); the vehicle has a plain virtual bus of its own on the channel.
    """
    channel = f"vigateway-{uuid.uuid4().hex[:12]}"
    link = msgspec.structs.replace(config.link, udp_port=0)
    config = dataclasses.replace(config, link=link)
    b = config.bus
    bus = ManagedBus(
        lambda: open_bus(channel), retries=b.send_retries, retry_delay_s=b.send_retry_ms / 1000
    )
    vehicle_bus = _virtual(channel)
    send: FrameSender = bus
    if recorder is not None:
        send = recorder.sender(send)
    if wrap_send is not None:
        send = wrap_send(send)
    platform = build_platform(config, send)
    assert isinstance(platform, DbcPlatform)  # noqa: S101 (the simulated vehicle needs a mapping)
    gateway = Gateway(config, bus, platform, recorder=recorder)
    ecu = SimEcu(platform.mapping)
    shutdown, sim_stop = asyncio.Event(), asyncio.Event()
    sim = asyncio.create_task(serve(vehicle_bus, ecu, sim_stop), name="sim")
    task = asyncio.create_task(gateway.run(shutdown), name="gateway")
    client: GatewayClient | None = None
    try:
        while gateway.link.udp_address is None:
            if task.done():
                task.result()  # the gateway failed to start: raise its error
            await asyncio.sleep(0.01)
        host, port = gateway.link.udp_address
        client = await GatewayClient.connect(host, port)
        await client.subscribe()
        while gateway.platform.odometry is None:
            await asyncio.sleep(0.01)
        yield LocalSystem(gateway, ecu, client, shutdown, channel, task)
    finally:
        shutdown.set()
        with contextlib.suppress(Exception, asyncio.CancelledError):  # a test cancelled it
            await asyncio.wait_for(task, 60)
        if client is not None:
            client.close()
        sim_stop.set()
        await sim
        bus.shutdown()
        vehicle_bus.shutdown()
