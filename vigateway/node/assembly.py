"""The one way to build the gateway: bus, platform, gateway and, if asked, the simulated vehicle.

``vigateway run``, ``demo`` and ``replay gateway``, the benchmarks and the test harness all go
through :func:`open_system`, so the bus is opened with the config's send retries everywhere and
the link is known to listen (an event, not a poll) before the caller talks to it.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import can

from vigateway import bus as buses
from vigateway.bus import BusSettings, ManagedBus
from vigateway.config import Config
from vigateway.errors import ConfigError
from vigateway.node import latch_file
from vigateway.node.gateway import Gateway
from vigateway.node.record import Recorder
from vigateway.node.sdnotify import SdNotify
from vigateway.platforms.dbc import DbcPlatform
from vigateway.platforms.factory import build_platform
from vigateway.platforms.interface import FrameSender, PlatformInterface
from vigateway.sim.ecu import SimEcu, serve

if TYPE_CHECKING:
    from vigateway.node.record_mcap import McapRecorder


def _gateway(  # noqa: PLR0913, PLR0917 (open_system's parts, in its order)
    config: Config,
    managed: ManagedBus,
    platform: PlatformInterface,
    notify: SdNotify | None,
    recorder: Recorder | McapRecorder | None,
    clock: Callable[[], int],
) -> Gateway:
    """The gateway, its recorder on it, and an emergency stop held before a restart held again.

    An MCAP recorder takes the gateway's side too.
    """
    gateway = Gateway(config, managed, platform, notify=notify, recorder=recorder, clock=clock)
    if recorder is not None:
        recorder.attach(gateway)
    kept = latch_file.state_path(config.emergency.state_file)
    latch_file.restore(gateway.core.latch, kept)  # a stop held before a restart holds again
    gateway.watchdog.keep = functools.partial(latch_file.save, kept)
    return gateway


@dataclass
class System:
    """A gateway running on its bus (and the simulated vehicle, when there is one)."""

    gateway: Gateway
    bus: ManagedBus
    settings: BusSettings
    """The bus the gateway is on (another bus opened with them is another node)."""
    shutdown: asyncio.Event
    """Set it for the orderly stop."""
    task: asyncio.Task[None]
    """The gateway's run: it ends after the orderly stop, or with the gateway's error."""
    ecu: SimEcu | None = None


def _simulated(platform: DbcPlatform, config: Config) -> SimEcu:
    """The simulated vehicle of a platform, with the config's fault knobs."""
    ecu = SimEcu(platform.mapping)
    ecu.model.unresponsive = config.sim.unresponsive
    ecu.model.steering_unresponsive = config.sim.steering_unresponsive
    ecu.model.speed_mismatch = config.sim.speed_mismatch
    return ecu


def config_bus(config: Config) -> BusSettings:
    """The bus a config names."""
    b = config.bus
    return BusSettings(
        interface=b.interface,
        channel=b.channel,
        bitrate=b.bitrate,
        fd=b.fd,
        data_bitrate=b.data_bitrate,
        kwargs=tuple(b.kwargs.items()),
    )


@contextlib.asynccontextmanager
async def open_system(  # noqa: PLR0913 (the parts a caller may bring)
    config: Config,
    *,
    bus: BusSettings | None = None,
    dbc: str | None = None,
    sim: bool = False,
    recorder: Recorder | McapRecorder | None = None,
    notify: SdNotify | None = None,
    wrap_send: Callable[[FrameSender], FrameSender] | None = None,
    open_bus: Callable[[BusSettings], can.BusABC] = buses.open_bus,
    open_vehicle_bus: Callable[[BusSettings], can.BusABC] = buses.open_bus,
    shutdown: asyncio.Event | None = None,
    clock: Callable[[], int] = time.monotonic_ns,
) -> AsyncIterator[System]:
    """Start the gateway (and the vehicle with ``sim``); yield once its link listens.

    ``bus`` overrides the config's bus, ``dbc`` the mapping's DBC; ``open_bus`` opens the
    gateway's bus (again when it reopens it: tests hand in a faulty one), ``open_vehicle_bus``
    the simulated vehicle's; ``clock`` is the monotonic clock of both (tests: the loop's). A
    gateway that fails to start raises its error here. On exit the gateway stops in order
    (``shutdown``), then the vehicle; an error of the gateway's run is the caller's to take from
    ``task``.
    """
    settings = bus or config_bus(config)
    b = config.bus
    managed = ManagedBus(
        lambda: open_bus(settings),
        retries=b.send_retries,
        retry_delay_s=b.send_retry_ms / 1000,
        down=lambda: buses.interface_down(settings),
    )
    vehicle_bus: can.BusABC | None = None
    sim_task: asyncio.Task[None] | None = None
    sim_stop = asyncio.Event()
    task: asyncio.Task[None] | None = None
    stop = shutdown or asyncio.Event()
    try:
        send: FrameSender = managed
        if recorder is not None:
            send = recorder.sender(send)
        if wrap_send is not None:
            send = wrap_send(send)
        platform = build_platform(config, send, dbc)
        ecu: SimEcu | None = None
        if sim:
            shared = settings.interface == "virtual" or open_vehicle_bus is not buses.open_bus
            if not shared or not isinstance(platform, DbcPlatform):
                msg = "the in-process simulated vehicle needs the virtual bus and a mapping"
                where = str(config.path) if config.path else None
                raise ConfigError(msg, path=where, key="sim.enabled")
            ecu = _simulated(platform, config)
            vehicle_bus = open_vehicle_bus(settings)
            sim_task = asyncio.create_task(
                serve(vehicle_bus, ecu, sim_stop, clock=clock), name="sim"
            )
        gateway = _gateway(config, managed, platform, notify, recorder, clock)
        task = asyncio.create_task(gateway.run(stop), name="gateway")
        listening = asyncio.create_task(gateway.listening.wait())
        await asyncio.wait({task, listening}, return_when=asyncio.FIRST_COMPLETED)
        if not listening.done():
            listening.cancel()
            task.result()  # the gateway failed to start: its error
        yield System(gateway, managed, settings, stop, task, ecu)
    finally:
        stop.set()
        if task is not None:
            with contextlib.suppress(Exception, asyncio.CancelledError):  # the caller's to take
                await asyncio.wait_for(task, 60)
        sim_stop.set()
        try:
            if sim_task is not None:
                await sim_task
        finally:
            if vehicle_bus is not None:
                vehicle_bus.shutdown()
            managed.shutdown()
