"""Hostile input, failures and shutdown, end to end: the car is never left disengaged at speed.

Each test names the defect it covers (the hostile-input list: items 1-4, 8, 13 and the
last-resort stop); the frames on the bus pass the safety monitor in every one.
"""

from __future__ import annotations

import asyncio
import dataclasses
from collections.abc import Callable

import can
import msgspec
import pytest

from vigateway.bus import BusSettings
from vigateway.config import Config, parse_config
from vigateway.errors import BusError, LinkError
from vigateway.node.assembly import open_system
from vigateway.node.gateway import Gateway
from vigateway.node.in_process import local_system
from vigateway.safety.supervisor import Phase, StopReason

from .harness import BASE, Rig, captured_logs, drive, loop_ns, running
from .loopbus import LoopBus

pytestmark = [pytest.mark.asyncio, pytest.mark.looptime(start=1000)]


def _ackermann(stamp: object, speed: float = 5.0) -> bytes:
    return (
        b'{"type": "ackermann_control_command", "stamp_ns": '
        + str(stamp).encode()
        + b', "longitudinal": {"speed": '
        + str(speed).encode()
        + b', "acceleration": 1.5}}'
    )


async def _drive_to(rig: Rig, speed_mps: float) -> None:
    rig.engage()
    end = asyncio.get_running_loop().time() + 30
    while rig.ecu.model.velocity_mps < speed_mps:
        assert asyncio.get_running_loop().time() < end, "the car did not reach the speed"
        rig.client.send(drive(speed=speed_mps + 2, accel=2.0))
        await asyncio.sleep(0.02)


async def _speed_at_disengage(rig: Rig, until: Callable[[], bool], timeout: float = 40) -> float:
    """Watch the vehicle until ``until()``; the speed it had when its DBW dropped out."""
    model = rig.ecu.model
    end = asyncio.get_running_loop().time() + timeout
    speed: float | None = None
    while not until():
        assert asyncio.get_running_loop().time() < end, "the gateway did not end"
        if speed is None and not model.dbw_engaged:
            speed = model.velocity_mps
        await asyncio.sleep(0.005)
    if speed is None:
        await asyncio.sleep(0.2)  # the last frames on their way
        assert not model.dbw_engaged
        speed = model.velocity_mps
    return speed


# --- 1. one datagram with a stamp beyond any integer type ------------------------------------


@pytest.mark.parametrize("stamp", [10**400, 2**1100, 2**64, -1])
async def test_a_huge_stamp_is_refused_and_the_gateway_drives_on(stamp: int) -> None:
    async with running() as rig, rig.streaming():
        rig.engage()
        await asyncio.sleep(0.5)
        rig.client.drain()
        rig.client.send_bytes(_ackermann(stamp))
        error = await rig.client.wait_for("error")
        assert error["code"] == "invalid"
        await asyncio.sleep(0.5)
        assert not rig.task.done()
        assert rig.gateway.supervisor.phase is Phase.ACTIVE


# --- 2. one far-future stamp must not lock the real stack out --------------------------------


@pytest.mark.parametrize("ahead_ns", [10**18, 2**63 - 1, 200_000_000])
async def test_a_stamp_from_the_future_is_refused_and_locks_nobody_out(ahead_ns: int) -> None:
    async with running() as rig, rig.streaming():
        rig.engage()
        await asyncio.sleep(0.5)
        rig.client.drain()
        stamp = min(loop_ns() + ahead_ns, 2**63 - 1)
        rig.client.send_bytes(_ackermann(stamp))
        error = await rig.client.wait_for("error")
        assert error["code"] == "future_stamp"
        before = rig.gateway.link.counts["accepted"]
        await asyncio.sleep(0.5)
        counts = rig.gateway.status()["counters"]
        assert isinstance(counts, dict)
        assert counts.get("out_of_order", 0) == 0
        assert rig.gateway.link.counts["accepted"] > before + 10
        assert rig.gateway.supervisor.phase is Phase.ACTIVE


# --- 3. SIGTERM at speed: disengaged at measured standstill ----------------------------------


async def test_shutdown_at_speed_disengages_only_at_standstill() -> None:
    async with running() as rig:
        await _drive_to(rig, 6.5)
        rig.shutdown.set()
        speed = await _speed_at_disengage(rig, rig.task.done)
        assert abs(speed) <= 0.1
        assert rig.gateway.supervisor.reason is StopReason.SHUTDOWN


# --- 4. an engage during the orderly stop does not undo it -----------------------------------


async def test_an_engage_during_shutdown_is_refused() -> None:
    async with running() as rig:
        await _drive_to(rig, 4.0)
        rig.shutdown.set()
        await asyncio.sleep(0.1)
        rig.client.drain()
        for _ in range(5):
            rig.client.engage()
            rig.client.send(drive())
            await asyncio.sleep(0.05)
        error = await rig.client.wait_for("error")
        assert error["code"] == "shutting_down"
        await _speed_at_disengage(rig, rig.task.done)
        assert not rig.gateway.platform.engaged
        assert not rig.ecu.model.dbw_engaged


# --- the last resort: a task fails at speed --------------------------------------------------


def _fail(gateway: Gateway, task: str) -> None:
    """Make one of the gateway's tasks raise from now on."""

    def boom(*_args: object, **_kwargs: object) -> None:
        raise RuntimeError(f"injected failure in the {task} task")

    match task:
        case "safety":
            gateway.handle = boom  # type: ignore[method-assign]
        case "watchdog":
            gateway.reporter.summary = boom  # type: ignore[method-assign]
        case "can":
            gateway.schedule.wait_for_cycle = boom  # type: ignore[assignment,method-assign]


@pytest.mark.parametrize("task", ["safety", "watchdog", "can"])
async def test_a_failing_task_stops_the_car_before_it_disengages(task: str) -> None:
    async with running(node={"summary_interval_s": 0.1}) as rig:
        await _drive_to(rig, 5.0)
        _fail(rig.gateway, task)
        if task == "safety":
            rig.client.send(drive())
        speed = await _speed_at_disengage(rig, rig.task.done)
        with pytest.raises(ExceptionGroup) as info:
            rig.task.result()
        assert info.group_contains(RuntimeError, match=f"in the {task} task")
        assert abs(speed) <= 0.1


async def test_a_cancelled_gateway_stops_the_car_first() -> None:
    async with running() as rig:
        await _drive_to(rig, 5.0)
        rig.task.cancel()
        speed = await _speed_at_disengage(rig, rig.task.done)
        assert rig.task.cancelled()
        assert abs(speed) <= 0.1


# --- 8. a gateway that cannot start writes nothing on the bus --------------------------------


class _Count(can.Listener):
    def __init__(self) -> None:
        self.frames = 0

    def on_message_received(self, msg: can.Message) -> None:
        self.frames += 1


def _config(port: int = 0) -> Config:
    config = parse_config(BASE)
    return dataclasses.replace(config, link=msgspec.structs.replace(config.link, udp_port=port))


async def test_a_second_gateway_on_a_taken_port_sends_nothing() -> None:
    async with running() as rig:
        assert rig.gateway.link.udp_address is not None
        config = _config(rig.gateway.link.udp_address[1])
        channel = f"{rig.channel}-alone"
        listener_bus = can.Bus(interface="virtual", channel=channel)
        count = _Count()
        notifier = can.Notifier(listener_bus, [count])
        try:
            with pytest.raises(LinkError, match="cannot listen on udp"):
                async with open_system(config, bus=BusSettings(channel=channel)):
                    pass
            await asyncio.sleep(0.2)
            assert count.frames == 0
        finally:
            notifier.stop()
            listener_bus.shutdown()


async def test_a_gateway_refuses_to_start_beside_another_sender_of_its_ids() -> None:
    async with running() as rig:  # the first gateway sends its command ids on the channel
        await rig.stream(0.3)
        config = _config()
        with captured_logs() as logs:
            async with open_system(
                config,
                bus=BusSettings(interface="loop", channel=rig.channel),
                open_bus=lambda settings: LoopBus(settings.channel),
                clock=loop_ns,
            ) as system:
                with pytest.raises(BusError, match="already on the bus"):
                    await system.task
                second = system.gateway
                assert not second.core.tx_started
                assert second.counts["tx_ok"] == 0
        # It says it does not start; it stops nothing (it never drove anything).
        said = [e for e in logs if e["event"] == "foreign_sender"]
        assert said
        assert {e["action"] for e in said} == {"not starting: another node drives it"}
        # The first gateway was not disturbed: it never saw a second sender of its ids.
        assert rig.gateway.supervisor.reason is None
        assert rig.gateway.platform.counters.get("foreign_tx_id", 0) == 0


# --- 13. the command-expiry timer ends with the gateway --------------------------------------


async def test_no_expiry_timer_outlives_the_gateway() -> None:
    config = parse_config(BASE)
    async with local_system(config) as system:
        system.client.engage()
        system.client.send(drive())
        gateway = system.gateway
        for _ in range(100):  # until the command was admitted (after the start-up listen)
            if gateway._expiry is not None:
                break
            await asyncio.sleep(0.01)
        system.shutdown.set()
        await asyncio.wait_for(system.task, 30)
    assert gateway._expiry is not None
    assert gateway._expiry.cancelled()
