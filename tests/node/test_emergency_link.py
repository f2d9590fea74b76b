"""The emergency stop over the UDP link, end to end on the bus: raised, held, refused, cleared.

A stack sends ``emergency_request`` while driving: the frames decoded from the bus turn to the
stop with hazards; the request ends and the stack drives and engages again, and the frames stay
a stop; an ``emergency_clear`` while the request stands gets an ``error`` reply
(``emergency_held``); once it has ended, the clear is taken and control returns by the resume
rule. The heartbeat: a gateway watching one stops the car when it falls silent.
"""

from __future__ import annotations

import asyncio

import cantools
import pytest

from vigateway.messages import Blinker, EmergencyClear, EmergencyHeartbeat, EmergencyRequest
from vigateway.safety.supervisor import Phase, StopReason

from .harness import drive, recorded, running

pytestmark = [pytest.mark.asyncio, pytest.mark.looptime(start=1000)]


async def test_an_emergency_over_the_link_holds_until_the_clear() -> None:
    async with running() as rig:
        g = rig.gateway
        db = cantools.database.load_file(g.platform.mapping.dbc_path)  # type: ignore[attr-defined]
        await rig.client.subscribe()
        await rig.engage_and_drive(seconds=2.0)
        with recorded(rig) as heard:
            async with rig.streaming(drive):
                rig.client.send(EmergencyRequest(emergency=True))
                await rig.until(lambda: rig.ecu.model.blinker == Blinker.HAZARD, timeout=2)
                rig.client.send(EmergencyClear())
                refused = await rig.client.wait_for("error")
                assert refused["code"] == "emergency_held", refused
                rig.client.send(EmergencyRequest(emergency=False))
                rig.engage()
                await rig.until(lambda: g.supervisor.phase is Phase.HOLDING, timeout=10)
                held_at = len(heard.frames)
                await asyncio.sleep(2.0)  # two seconds of fresh commands and an engage: held
                assert g.supervisor.phase is Phase.HOLDING
                assert StopReason.EMERGENCY in g.supervisor.critical
                cleared_at = len(heard.frames)
                rig.client.send(EmergencyClear())
                await rig.until(lambda: StopReason.EMERGENCY not in g.supervisor.critical)
                rig.engage()
                await rig.until(lambda: g.supervisor.phase is Phase.ACTIVE, timeout=5)
        assert g.counts["emergency_cleared"] == 1
        assert g.counts["emergency_clear_refused"] == 1
        commands = [
            db.decode_message(f.arbitration_id, f.data, decode_choices=False)
            for _, f in heard.frames[held_at:cleared_at]
            if f.arbitration_id == 0x100
        ]
        assert len(commands) > 50
        assert all(c["AccelCmd"] < 0 for c in commands)  # held: the brake, never a push


async def test_a_silent_heartbeat_over_the_link_stops_the_car() -> None:
    async with running(emergency={"heartbeat_timeout_ms": 300}) as rig:
        g = rig.gateway
        rig.engage()

        def beating() -> object:
            rig.client.send(EmergencyHeartbeat())
            return drive()

        await rig.stream(2.0, beating)
        assert g.supervisor.phase is Phase.ACTIVE
        await rig.stream(1.0)  # commands on, the watcher silent
        assert g.supervisor.reason is StopReason.HEARTBEAT_LOST
        await rig.until(lambda: rig.ecu.model.blinker == Blinker.HAZARD, timeout=2)
        assert g.link.counts["accepted"] > 100
