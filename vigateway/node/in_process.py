"""A whole system in one process: the gateway, the simulated vehicle and a link client.

On python-can's virtual bus (a channel of its own) and UDP on loopback (a free port). Used by
``vigateway demo`` and the end-to-end tests; nothing in it is a stand-in.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import time
import uuid
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import can
import msgspec

from vigateway.bus import BusSettings
from vigateway.config import Config
from vigateway.link.client import GatewayClient
from vigateway.node.assembly import open_system
from vigateway.node.gateway import Gateway
from vigateway.node.record import Recorder
from vigateway.platforms.interface import FrameSender
from vigateway.sim.ecu import SimEcu

if TYPE_CHECKING:
    from vigateway.node.record_mcap import McapRecorder


def _plain(settings: BusSettings) -> can.BusABC:
    return can.Bus(interface=settings.interface, channel=settings.channel)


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
async def local_system(  # noqa: PLR0913 (the test harness's options, by keyword)
    config: Config,
    *,
    recorder: Recorder | McapRecorder | None = None,
    wrap_send: Callable[[FrameSender], FrameSender] | None = None,
    open_bus: Callable[[BusSettings], can.BusABC] = _plain,
    open_vehicle_bus: Callable[[BusSettings], can.BusABC] = _plain,
    interface: str = "virtual",
    clock: Callable[[], int] = time.monotonic_ns,
) -> AsyncIterator[LocalSystem]:
    """Start everything; on exit, stop the gateway in order, then the vehicle.

    On a channel of its own of an in-process ``interface`` (python-can's virtual bus; the tests
    bring one that delivers on the loop). ``open_bus`` opens the gateway's bus on it (and again
    when the gateway reopens it), ``open_vehicle_bus`` the vehicle's own bus on the channel.
    ``clock`` is everyone's monotonic clock, the client's stamps too.
    """
    channel = f"vigateway-{uuid.uuid4().hex[:12]}"
    link = msgspec.structs.replace(config.link, udp_port=0)
    config = dataclasses.replace(config, link=link)
    settings = BusSettings(interface=interface, channel=channel)
    async with open_system(
        config,
        bus=settings,
        sim=True,
        recorder=recorder,
        wrap_send=wrap_send,
        open_bus=open_bus,
        open_vehicle_bus=open_vehicle_bus,
        clock=clock,
    ) as system:
        gateway, ecu = system.gateway, system.ecu
        assert ecu is not None  # noqa: S101 (sim=True)
        host, port = gateway.link.udp_address or ("", 0)
        client = await GatewayClient.connect(host, port)
        client.clock = clock
        try:
            await client.subscribe()
            while gateway.platform.odometry is None:
                if system.task.done():
                    system.task.result()  # the gateway failed: raise its error
                await asyncio.sleep(0.01)
            yield LocalSystem(gateway, ecu, client, system.shutdown, channel, system.task)
        finally:
            system.shutdown.set()
            with contextlib.suppress(Exception, asyncio.CancelledError):  # a test cancelled it
                await asyncio.wait_for(system.task, 60)
            client.close()
