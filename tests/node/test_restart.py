"""A gateway that dies without a word (SIGKILL) and the one that replaces it (systemd's restart).

The vehicle drops out of by-wire on its own once the enable requests stop; the new gateway
starts disengaged, sends disengaged frames, and drives only after an explicit engage.
"""

from __future__ import annotations

import asyncio
import contextlib
import uuid

import pytest

from vigateway.bus import ManagedBus
from vigateway.config import parse_config
from vigateway.link.client import GatewayClient
from vigateway.messages import Gear, VehicleStateCommand
from vigateway.node.gateway import Gateway
from vigateway.platforms.dbc import DbcPlatform
from vigateway.platforms.factory import build_platform
from vigateway.safety.supervisor import Phase
from vigateway.sim.ecu import SimEcu, serve

from .harness import BASE, drive, loop_ns
from .loopbus import LoopBus

CONFIG = parse_config(BASE)


class _Started:
    def __init__(self, channel: str) -> None:
        self.bus = ManagedBus(lambda: LoopBus(channel))
        platform = build_platform(CONFIG, self.bus)
        assert isinstance(platform, DbcPlatform)
        self.platform = platform
        self.gateway = Gateway(CONFIG, self.bus, platform, clock=loop_ns)
        self.shutdown = asyncio.Event()
        self.task = asyncio.create_task(self.gateway.run(self.shutdown))
        self.client: GatewayClient | None = None

    async def connect(self) -> GatewayClient:
        await self.gateway.listening.wait()
        self.client = await GatewayClient.connect(*self.gateway.link.udp_address)
        self.client.clock = loop_ns
        return self.client

    async def kill(self) -> None:
        """As SIGKILL: nothing more goes out, no orderly stop, no last attempt."""
        self.bus.bus.shutdown()
        self.task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await self.task
        if self.client is not None:
            self.client.close()


async def _until(condition: object, timeout: float = 10.0) -> None:
    assert callable(condition)
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while not condition():
        assert loop.time() < end, "condition not reached in time"
        await asyncio.sleep(0.01)


async def _drive(client: GatewayClient, seconds: float) -> None:
    for _ in range(round(seconds * 50)):
        client.send(drive())
        await asyncio.sleep(0.02)


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_a_killed_gateway_is_replaced_by_one_that_starts_disengaged() -> None:
    channel = f"restart-{uuid.uuid4().hex}"
    vehicle_bus = LoopBus(channel)
    ecu = SimEcu(build_platform(CONFIG, lambda f: None).mapping)  # type: ignore[attr-defined]
    stop_vehicle = asyncio.Event()
    vehicle = asyncio.create_task(serve(vehicle_bus, ecu, stop_vehicle, clock=loop_ns))
    first = second = None
    try:
        first = _Started(channel)
        client = await first.connect()
        client.engage()
        client.send(VehicleStateCommand(gear=Gear.DRIVE))
        await _drive(client, 1.5)
        assert ecu.model.dbw_engaged
        assert ecu.model.velocity_mps > 0.5
        await first.kill()
        # The vehicle's own timeout: no enable request for 200 ms -> out of by-wire.
        await _until(lambda: not ecu.model.dbw_engaged)

        second = _Started(channel)
        client = await second.connect()
        g = second.gateway
        await _until(lambda: g.platform.odometry is not None)
        assert not g.platform.engaged
        assert g.supervisor.phase is Phase.WAITING
        await _drive(client, 0.5)  # commands without an engage
        assert not ecu.model.dbw_engaged
        assert ecu.last_decoded["VGW_ControlCmd"].enable is False
        client.engage()
        await _drive(client, 1.0)
        assert ecu.model.dbw_engaged
        assert g.supervisor.phase is Phase.ACTIVE
        second.shutdown.set()
        await second.task
    finally:
        for started in (first, second):
            if started is not None and not started.task.done():
                await started.kill()
            if started is not None:
                if started.client is not None:
                    started.client.close()
                started.bus.shutdown()
        stop_vehicle.set()
        await vehicle
        vehicle_bus.shutdown()
