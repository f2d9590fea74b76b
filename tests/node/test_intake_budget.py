"""Floods of valid commands: a budget for all senders together, repeats free, the TX cycle first.

Covers the hostile-input list's item 2. Deterministic: the gateway runs on a clock the test
sets, and the link's datagrams go in through ``LinkServer.received`` as the socket's reader
hands them over; nothing waits on wall time.
"""

from __future__ import annotations

import asyncio
import json
import uuid
from typing import Any

import can
import pytest

from tests.node.harness import BASE
from vigateway.bus import ManagedBus
from vigateway.config import parse_config
from vigateway.link.server import Received
from vigateway.messages import Mode, ModeChangeRequest, VehicleStateCommand
from vigateway.node.gateway import Gateway
from vigateway.platforms.factory import build_platform
from vigateway.safety.intake import RejectCode, Rejected

MS = 1_000_000
STATE = b'{"type": "vehicle_state_command", "gear": 1}'
DISENGAGE = b'{"type": "mode_change_request", "mode": 2}'


class _Clock:
    def __init__(self, step_ns: int = 0) -> None:
        self.now_ns = 10_000 * MS
        self.step_ns = step_ns

    def __call__(self) -> int:
        self.now_ns += self.step_ns
        return self.now_ns


class _Replies:
    def __init__(self) -> None:
        self.codes: list[str] = []

    def sendto(self, data: bytes, addr: object = None, /) -> None:
        self.codes.append(str(json.loads(data).get("code")))

    def close(self) -> None:
        pass


def _control(now_ns: int) -> bytes:
    return json.dumps(
        {
            "type": "ackermann_control_command",
            "stamp_ns": now_ns,
            "lateral": {"steering_tire_angle": 0.0},
            "longitudinal": {"speed": 1.0, "acceleration": 0.5},
        }
    ).encode()


def _gateway(clock: _Clock, node: str = "") -> tuple[Gateway, ManagedBus]:
    config = parse_config(BASE.replace("[node]\n", f"[node]\n{node}"))
    channel = f"budget-{uuid.uuid4().hex}"
    bus = ManagedBus(lambda: can.Bus(interface="virtual", channel=channel))
    return Gateway(config, bus, build_platform(config, bus), clock=clock), bus


def _drain(gateway: Gateway) -> int:
    """What the safety task would do: act on every queued message; how many there were."""
    n = 0
    while not gateway.queue.empty():
        item = gateway.queue.get_nowait()
        assert item is not None
        gateway.handle(item)
        n += 1
    return n


@pytest.mark.asyncio
async def test_a_flood_of_requests_from_many_senders_never_starves_the_control_commands() -> None:
    clock = _Clock()
    gateway, bus = _gateway(clock)
    replies, stack = _Replies(), _Replies()
    try:
        gateway.link.received(_control(clock.now_ns), ("127.0.0.1", 1), stack)  # known first
        assert _drain(gateway) == 1
        acted = 0
        for cycle in range(10):  # ten cycles with no time passing: the worst case
            for sender in range(63):  # each well under its own max_rate_hz; the table is full
                gateway.link.received(STATE, ("127.0.0.2", 2000 + sender), replies)
            acted += _drain(gateway)
            gateway.link.received(_control(clock.now_ns), ("127.0.0.1", 1), stack)
            assert _drain(gateway) == 1, cycle
        # Every control command of the stack was admitted: none refused, the car commanded.
        assert stack.codes == []
        assert gateway.intake.control is not None
        assert gateway.counts["intake_busy_control"] == 0
        # The requests of all senders together had one budget: a fiftieth of a second's worth.
        assert acted == 20
        assert gateway.counts["intake_busy_request"] == 630 - 20
        assert replies.codes == ["busy"] * (630 - 20)
    finally:
        bus.shutdown()


@pytest.mark.asyncio
async def test_a_flood_of_control_commands_never_starves_the_requests() -> None:
    clock = _Clock()
    gateway, bus = _gateway(clock)
    replies, stack = _Replies(), _Replies()
    try:
        gateway.link.received(STATE, ("127.0.0.1", 1), stack)  # known first
        assert _drain(gateway) == 1
        for sender in range(63):
            gateway.link.received(_control(clock.now_ns), ("127.0.0.2", 2000 + sender), replies)
        _drain(gateway)
        gateway.link.received(STATE, ("127.0.0.1", 1), stack)
        assert _drain(gateway) == 1
        assert stack.codes == []
        assert gateway.counts["intake_busy_control"] == 63 - 20
    finally:
        bus.shutdown()


@pytest.mark.asyncio
async def test_the_budget_refills_with_time() -> None:
    clock = _Clock()
    gateway, bus = _gateway(clock, "max_intake_hz = 100\n")
    try:
        state = VehicleStateCommand(gear=1)
        results: list[Any] = [gateway.core.screen(state, clock.now_ns) for _ in range(12)]
        assert results[:10] == [False] * 10  # the burst: 10 at least
        assert all(isinstance(r, Rejected) and r.code is RejectCode.BUSY for r in results[10:])
        clock.now_ns += 10 * MS  # one more at 100 a second
        assert gateway.core.screen(state, clock.now_ns) is False
        assert isinstance(gateway.core.screen(state, clock.now_ns), Rejected)
    finally:
        bus.shutdown()


@pytest.mark.asyncio
async def test_a_mode_request_that_changes_nothing_costs_nothing() -> None:
    clock = _Clock()
    gateway, bus = _gateway(clock)
    replies = _Replies()
    try:
        gateway.link.received(DISENGAGE, ("127.0.0.1", 1), replies)
        assert _drain(gateway) == 1  # the first: acted on (the vehicle is not engaged)
        for port in range(500):
            gateway.link.received(DISENGAGE, ("127.0.0.1", 1 + port % 50), replies)
        # The same request again, the vehicle already where it asks: never queued, not charged
        # to the budget, no reply, nothing published.
        assert gateway.queue.empty()
        assert gateway.counts["mode_change_repeated"] == 500
        assert gateway.counts["intake_busy_request"] == 0
        assert replies.codes == []
        # The same through admit(), as the ROS 2 link passes its samples.
        assert gateway.admit(ModeChangeRequest(Mode.MANUAL), clock.now_ns) is None
        assert gateway.counts["mode_change_repeated"] == 501
        # An engage changes something: it goes to the intake.
        assert gateway.admit(ModeChangeRequest(Mode.AUTONOMOUS), clock.now_ns) is None
        assert gateway.counts["mode_change_repeated"] == 501
        # An engage again while the handshake is under way (not engaged yet): acted on again.
        assert gateway.admit(ModeChangeRequest(Mode.AUTONOMOUS), clock.now_ns) is None
        assert gateway.counts["mode_change_repeated"] == 501
    finally:
        bus.shutdown()


@pytest.mark.asyncio
async def test_a_long_queue_lets_the_loop_run_between_its_messages() -> None:
    """The TX cycle first: the safety task gives the loop its turn within a queue of work."""
    clock = _Clock(step_ns=100_000)  # every reading of the clock: 0.1 ms of work done
    gateway, bus = _gateway(clock)
    replies = _Replies()
    try:
        for i in range(50):
            message = VehicleStateCommand(gear=1 + i % 2)
            gateway.queue.put_nowait(Received(message, ("127.0.0.1", 1), True, clock(), replies))
        left_when_the_loop_ran: list[int] = []
        task = asyncio.create_task(gateway._safety())
        asyncio.get_running_loop().call_soon(
            lambda: left_when_the_loop_ran.append(gateway.queue.qsize())
        )
        while not gateway.queue.empty():
            await asyncio.sleep(0)
        gateway.queue.put_nowait(None)
        await task
        assert left_when_the_loop_ran[0] > 0
    finally:
        bus.shutdown()


@pytest.mark.parametrize("rate", [10, 100_000])
def test_the_budget_is_bounded_at_its_extremes(rate: int) -> None:
    config = parse_config(BASE.replace("[node]\n", f"[node]\nmax_intake_hz = {rate}\n"))
    assert config.node.max_intake_hz == rate
