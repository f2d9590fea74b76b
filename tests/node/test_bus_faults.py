"""Bus and vehicle faults, end to end: each ends in the safe outcome.

Send refusals are retried and counted; persistent ones, an interface that goes away, bus-off,
a lasting error-passive state, a storm of error frames and a second sender of our command ids
are critical: the safe stop. After the bus is back (reopened, or restarted after bus-off) the
vehicle is disengaged and control returns only after an explicit engage.
"""

from __future__ import annotations

import can
import pytest

from tests.node.faultbus import BusFaults, opener
from tests.node.harness import Rig, running
from tests.node.loopbus import LoopBus
from vigateway.node.bushealth import (
    CRTL_ACTIVE,
    CRTL_TX_PASSIVE,
    ERR_BUSOFF,
    ERR_CRTL,
    ERR_RESTARTED,
)
from vigateway.safety.supervisor import Phase, StopReason

ERR_PROTOCOL = 0x008


def _node(rig: Rig) -> can.BusABC:
    """Another node on the gateway's bus."""
    return rig.node()


def _error_frame(class_bits: int, state: int = 0) -> can.Message:
    return can.Message(
        arbitration_id=class_bits,
        is_extended_id=False,
        is_error_frame=True,
        data=bytes([0, state, 0, 0, 0, 0, 0, 0]),
    )


async def _stopped_for(rig: Rig, reason: StopReason) -> None:
    g = rig.gateway
    await rig.until(lambda: g.supervisor.phase in (Phase.STOPPING, Phase.HOLDING))
    assert reason in g.supervisor.critical or g.supervisor.reason is reason


async def _resumes_only_after_engage(rig: Rig) -> None:
    """Disengaged after the recovery; fresh commands alone do not resume; an engage does."""
    g = rig.gateway
    await rig.until(lambda: not g.platform.engaged)
    await rig.until(lambda: not rig.ecu.model.dbw_engaged)
    await rig.stream(0.5)  # fresh commands, no engage
    assert g.supervisor.phase is not Phase.ACTIVE
    assert not rig.ecu.model.dbw_engaged
    rig.engage()
    async with rig.streaming():
        await rig.until(lambda: g.supervisor.phase is Phase.ACTIVE)
        await rig.until(lambda: rig.ecu.model.dbw_engaged)


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_a_full_tx_queue_is_retried_within_the_cycle() -> None:
    faults = BusFaults()
    async with running(open_bus=opener(faults, LoopBus)) as rig:
        await rig.engage_and_drive()
        async with rig.streaming():
            faults.refuse_sends = 2  # two refusals: the third attempt goes out
            await rig.until(lambda: faults.refuse_sends == 0)
            await rig.stream(0.3)
        g = rig.gateway
        assert g.bus.counts["tx_retry"] == 2
        assert g.bus.counts["tx_failed"] == 0
        assert g.supervisor.phase is Phase.ACTIVE
        assert g.supervisor.reason is None


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_persistent_send_failures_are_critical() -> None:
    faults = BusFaults()
    async with running(open_bus=opener(faults, LoopBus)) as rig:
        await rig.engage_and_drive()
        g = rig.gateway
        async with rig.streaming():
            faults.refuse_all = True
            await _stopped_for(rig, StopReason.BUS_ERROR)
            assert g.status()["bus"] == "send_failing"
            await rig.until(lambda: g.bus.counts["tx_failed"] >= 3)
            # No enable request reaches the vehicle: its own timeout drops it out of by-wire.
            await rig.until(lambda: not rig.ecu.model.dbw_engaged)
            faults.refuse_all = False
            await rig.stream(0.5)
            # The bus sends again, but the stop began: it takes an engage to resume.
            assert g.supervisor.phase is not Phase.ACTIVE
        assert g.bus.counts["tx_retry"] >= 3 * g.config.bus.send_retries
        rig.engage()
        async with rig.streaming():
            await rig.until(lambda: g.supervisor.phase is Phase.ACTIVE)


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_the_interface_going_away_stops_then_reopens_disengaged() -> None:
    faults = BusFaults()
    async with running(
        open_bus=opener(faults, LoopBus), bus={"reopen_backoff_ms": 20, "reopen_backoff_max_ms": 80}
    ) as rig:
        await rig.engage_and_drive()
        g = rig.gateway
        async with rig.streaming():
            faults.down = True
            await _stopped_for(rig, StopReason.BUS_ERROR)
            assert g.status()["bus"] == "gone"
            await rig.until(lambda: g.counts["bus_reopen_failed"] >= 2)  # backing off
            assert g.bus.counts["bus_gone"] == 1
            opened = faults.opened
            faults.down = False
            await rig.until(lambda: g.counts["bus_reopened"] == 1)
        assert faults.opened == opened + 1
        assert g.status()["bus"] == "ok"
        await _resumes_only_after_engage(rig)


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_bus_off_is_critical_and_the_restart_needs_an_engage() -> None:
    async with running() as rig:
        await rig.engage_and_drive()
        g = rig.gateway
        node = _node(rig)
        try:
            async with rig.streaming():
                node.send(_error_frame(ERR_BUSOFF))
                await _stopped_for(rig, StopReason.BUS_ERROR)
                assert g.status()["bus"] == "bus_off"
                node.send(_error_frame(ERR_RESTARTED))
                await rig.until(lambda: g.counts["bus_off_recovered"] == 1)
                assert g.status()["bus"] == "ok"
            counters = g.status()["counters"]
            assert isinstance(counters, dict)
            assert counters["error_bus_off"] == 1
            assert counters["error_restarted"] == 1
            await _resumes_only_after_engage(rig)
        finally:
            node.shutdown()


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_error_passive_beyond_its_limit_is_critical() -> None:
    async with running(bus={"error_passive_limit_ms": 100}) as rig:
        await rig.engage_and_drive()
        g = rig.gateway
        node = _node(rig)
        try:
            async with rig.streaming():
                node.send(_error_frame(ERR_CRTL, CRTL_TX_PASSIVE))
                await rig.until(lambda: g.status()["bus"] == "error_passive")
                await _stopped_for(rig, StopReason.BUS_ERROR)  # after 100 ms, still passive
                node.send(_error_frame(ERR_CRTL, CRTL_ACTIVE))
                await rig.until(lambda: g.status()["bus"] == "ok")
            assert g.bus_health.counts["error_controller"] == 2
        finally:
            node.shutdown()


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_an_error_frame_storm_is_critical() -> None:
    async with running(bus={"error_frames_per_s": 50}) as rig:
        await rig.engage_and_drive()
        g = rig.gateway
        node = _node(rig)
        try:
            async with rig.streaming():
                for _ in range(60):
                    node.send(_error_frame(ERR_PROTOCOL))
                await _stopped_for(rig, StopReason.BUS_ERROR)
            assert g.bus_health.counts["error_protocol"] == 60
        finally:
            node.shutdown()


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_a_second_sender_of_our_command_ids_is_critical() -> None:
    async with running(watchdog={"foreign_sender_hold_ms": 200}) as rig:
        await rig.engage_and_drive()
        g = rig.gateway
        node = _node(rig)
        control_id = g.platform.mapping.tx[0].frame_id  # type: ignore[attr-defined]
        try:
            async with rig.streaming():
                rig.monitor.forgiven.add(bytes(8))  # the second sender's frame, not ours
                node.send(
                    can.Message(arbitration_id=control_id, is_extended_id=False, data=bytes(8))
                )
                await _stopped_for(rig, StopReason.FOREIGN_SENDER)
                assert g.platform.counters["foreign_tx_id"] == 1
                rig.engage()
                # Critical for foreign_sender_hold_ms after the last foreign frame, then the
                # resume rule: fresh commands and the engage.
                await rig.until(lambda: g.supervisor.phase is Phase.ACTIVE)
        finally:
            node.shutdown()


@pytest.mark.parametrize("fault", ["silent", "frozen", "bad_checksum", "skip_counter"])
@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_a_silent_frozen_or_corrupt_vehicle_is_critical(fault: str) -> None:
    async with running() as rig:
        await rig.engage_and_drive()
        g = rig.gateway
        async with rig.streaming():
            getattr(rig.ecu.faults, fault).add("VEH_Odometry")
            await _stopped_for(rig, StopReason.STALE_VEHICLE)
            status = await rig.client.wait_for(
                "status", lambda m: "stale_vehicle_reports" in m["critical"]
            )
            assert status["stale_reports"] == ["VEH_Odometry"]
            getattr(rig.ecu.faults, fault).clear()
            await rig.until(lambda: not g.supervisor.critical)
            rig.engage()
            await rig.until(lambda: g.supervisor.phase is Phase.ACTIVE)
