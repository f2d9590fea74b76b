"""The gateway, the simulated vehicle and a client, in one process, on a clock the test controls.

Everything real: a CAN bus that delivers on the loop (:mod:`tests.node.loopbus`, a unique
channel per test), UDP on loopback (a free port), the gateway's four tasks and the vehicle's ECU
on the running loop. Every clock is the loop's: the gateway's, the vehicle's, the client's
stamps and the test's waits. Under ``looptime`` (``pytest.mark.looptime``) the loop's time is
virtual: it moves only when every task waits, so a loaded CPU changes the wall time and nothing
else.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass
from typing import Any

import can
import msgspec
import structlog
import structlog.testing

from vigateway.bus import BusSettings
from vigateway.config import parse_config
from vigateway.link.client import GatewayClient
from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    Gear,
    LongitudinalCommand,
    VehicleStateCommand,
)
from vigateway.node.gateway import Gateway
from vigateway.node.in_process import local_system
from vigateway.platforms.dbc import DbcPlatform
from vigateway.platforms.interface import FrameSender
from vigateway.sim.ecu import SimEcu

from .loopbus import LoopBus
from .monitor import RaptorMonitor, SafetyMonitor, monitor_for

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
    """A command the client stamps when it sends it (with the loop's clock)."""
    return AckermannControlCommand(
        stamp_ns=0,
        lateral=AckermannLateralCommand(steering_tire_angle=steer),
        longitudinal=LongitudinalCommand(speed=speed, acceleration=accel),
    )


@dataclass
class Rig:
    gateway: Gateway
    ecu: SimEcu
    client: GatewayClient
    shutdown: asyncio.Event
    task: asyncio.Task[None]
    channel: str
    """The bus channel: another bus on it (:meth:`node`) is another node."""
    monitor: SafetyMonitor | RaptorMonitor

    def node(self) -> can.BusABC:
        """Another node on the rig's bus."""
        return LoopBus(self.channel)

    def now_ns(self) -> int:
        """The rig's clock (the loop's)."""
        return loop_ns()

    async def stream(
        self, seconds: float, make: Callable[[], object] = drive, rate_hz: float = 50
    ) -> None:
        """Send commands at ``rate_hz`` for ``seconds``."""
        loop = asyncio.get_running_loop()
        end = loop.time() + seconds
        while loop.time() < end:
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
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout
        while not condition():
            if loop.time() > end:
                raise AssertionError("condition not reached in time")
            await asyncio.sleep(0.01)

    async def engage_and_drive(self, seconds: float = 1.0) -> None:
        self.engage()
        await self.stream(seconds)
        assert self.gateway.platform.engaged
        assert self.ecu.model.dbw_engaged


class Recorder(can.Listener):
    """The frames another node heard, with the rig's time it heard each."""

    def __init__(self) -> None:
        self.frames: list[tuple[int, can.Message]] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append((loop_ns(), msg))


@contextlib.contextmanager
def recorded(rig: Rig) -> Iterator[Recorder]:
    """Every frame on the rig's bus while it is open, heard by another node."""
    bus = rig.node()
    recorder = Recorder()
    notifier = can.Notifier(bus, [recorder], loop=asyncio.get_running_loop())
    try:
        yield recorder
    finally:
        notifier.stop()
        bus.shutdown()


@contextlib.contextmanager
def captured_logs() -> Iterator[list[dict[str, Any]]]:
    """Every log event while it is open, at every level.

    ``structlog.testing.capture_logs`` replaces the processors only: a level filter that an
    earlier test's command line configured (``vigateway.log``) would still drop warnings.
    """
    before = structlog.get_config()
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.NOTSET))
    try:
        with structlog.testing.capture_logs() as logs:
            yield logs
    finally:
        structlog.configure(**before)


def loop_ns() -> int:
    """The running loop's time in ns: the clock of everything in the rig."""
    return round(asyncio.get_running_loop().time() * 1e9)


def _loop_bus(settings: BusSettings) -> can.BusABC:
    return LoopBus(settings.channel)


@contextlib.asynccontextmanager
async def running(
    wrap_send: Callable[[FrameSender], FrameSender] | None = None,
    open_bus: Callable[[BusSettings], can.BusABC] | None = None,
    **sections: dict[str, object],
) -> AsyncIterator[Rig]:
    """The rig, with ``node={...}``, ``link={...}``, ``platform={...}`` ... changed.

    The safety monitor on the bus is the platform's (the reference protocol's or Raptor's).
    """
    config = parse_config(BASE)
    for name, changes in sections.items():
        current = getattr(config, name)
        if dataclasses.is_dataclass(current):
            section = dataclasses.replace(current, **changes)  # type: ignore[type-var]
        else:
            section = msgspec.structs.replace(current, **changes)
        config = dataclasses.replace(config, **{name: section})
    monitor: SafetyMonitor | RaptorMonitor | None = None
    try:
        async with local_system(
            config,
            wrap_send=wrap_send,
            open_bus=open_bus or _loop_bus,
            open_vehicle_bus=_loop_bus,
            interface="loop",
            clock=loop_ns,
        ) as system:
            g = system.gateway
            assert isinstance(g.platform, DbcPlatform)
            monitor = monitor_for(
                system.channel, g.config, g.platform.mapping.dbc_path, open_bus=LoopBus
            )
            yield Rig(
                g, system.ecu, system.client, system.shutdown, system.task, system.channel, monitor
            )
    finally:
        if monitor is not None:
            monitor.close()
    # Reached when the test passed: the frames it caused must have been safe, too.
    assert monitor is not None
    monitor.assert_clean()
