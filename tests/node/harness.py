"""The gateway, the simulated vehicle and a client, in one process on a virtual bus.

Everything real: the python-can virtual bus (a unique channel per test), UDP on loopback (a free
port), the gateway's four tasks and the vehicle's ECU on the running loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import time
import uuid
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

import can
import msgspec

from vigateway.bus import BusSender
from vigateway.client import GatewayClient
from vigateway.config import parse_config
from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    Gear,
    LongitudinalCommand,
    VehicleStateCommand,
)
from vigateway.node.gateway import Gateway
from vigateway.platforms.base import FrameSender
from vigateway.platforms.builtin import ReferencePlatform
from vigateway.sim.ecu import SimEcu, serve

BASE = """
[platform]
name = "reference"
[link]
udp_port = 0
[node]
features = ["gear", "headlights", "wipers", "hazard_lights", "turn_indicators"]
[watchdog]
command_timeout_ms = 200
resume_cycles = 5
"""


def drive(speed: float = 5.0, accel: float = 1.5, steer: float = 0.0) -> AckermannControlCommand:
    return AckermannControlCommand(
        stamp_ns=time.monotonic_ns(),
        lateral=AckermannLateralCommand(steering_tire_angle=steer),
        longitudinal=LongitudinalCommand(speed=speed, acceleration=accel),
    )


@dataclass
class Rig:
    gateway: Gateway
    ecu: SimEcu
    client: GatewayClient
    shutdown: asyncio.Event

    async def stream(
        self, seconds: float, make: Callable[[], object] = drive, rate_hz: float = 50
    ) -> None:
        """Send commands at ``rate_hz`` for ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.client.send(make())
            await asyncio.sleep(1 / rate_hz)

    @contextlib.asynccontextmanager
    async def streaming(self, make: Callable[[], object] = drive) -> AsyncIterator[None]:
        """Keep sending commands at 50 Hz in the background."""
        task = asyncio.create_task(self.stream(3600, make))
        try:
            yield
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    def engage(self) -> None:
        """Engage and ask for Drive (the car starts in Park, which it never leaves by itself)."""
        self.client.engage()
        self.client.send(VehicleStateCommand(gear=Gear.DRIVE))

    async def until(self, condition: Callable[[], bool], timeout: float = 10.0) -> None:
        end = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > end:
                raise AssertionError("condition not reached in time")
            await asyncio.sleep(0.01)

    async def engage_and_drive(self, seconds: float = 1.0) -> None:
        self.engage()
        await self.stream(seconds)
        assert self.gateway.platform.engaged
        assert self.ecu.model.dbw_engaged


@contextlib.asynccontextmanager
async def running(
    wrap_send: Callable[[FrameSender], FrameSender] | None = None,
    **sections: dict[str, object],
) -> AsyncIterator[Rig]:
    """The rig, with ``node={...}``, ``link={...}`` or ``watchdog={...}`` changed."""
    config = parse_config(BASE)
    for name, changes in sections.items():
        section = msgspec.structs.replace(getattr(config, name), **changes)
        config = dataclasses.replace(config, **{name: section})
    channel = f"gw-{uuid.uuid4().hex}"
    bus = can.Bus(interface="virtual", channel=channel)
    vehicle_bus = can.Bus(interface="virtual", channel=channel)
    send: FrameSender = BusSender(bus)
    if wrap_send is not None:
        send = wrap_send(send)
    platform = ReferencePlatform.from_files(send)
    gateway = Gateway(config, bus, platform)
    ecu = SimEcu(platform.mapping)
    shutdown, sim_stop = asyncio.Event(), asyncio.Event()
    sim = asyncio.create_task(serve(vehicle_bus, ecu, sim_stop))
    task = asyncio.create_task(gateway.run(shutdown))
    try:
        while gateway.link.udp_address is None:
            await asyncio.sleep(0.01)
        host, port = gateway.link.udp_address
        client = await GatewayClient.connect(host, port)
        await client.subscribe()
        rig = Rig(gateway, ecu, client, shutdown)
        await rig.until(lambda: gateway.platform.odometry is not None)
        yield rig
        client.close()
    finally:
        shutdown.set()
        with contextlib.suppress(Exception):
            await asyncio.wait_for(task, 30)
        sim_stop.set()
        await sim
        bus.shutdown()
        vehicle_bus.shutdown()
