"""Two behaviours of Autoware.Auto's vehicle-interface reference implementation, on the bus.

Zero-order hold: the latest safe command goes out every cycle until it is stale. State
reporting at regular rates: odometry with every vehicle report, the status once a second.
"""

from __future__ import annotations

import asyncio
import itertools

import cantools
import pytest

from .harness import drive, recorded, running

pytestmark = [pytest.mark.asyncio, pytest.mark.looptime(start=1000)]


async def test_the_latest_safe_command_is_sent_every_cycle_until_it_is_stale() -> None:
    async with running() as rig:
        await rig.engage_and_drive(1.0)  # steady: the envelope's ramps are done
        db = cantools.database.load_file(str(rig.gateway.platform.mapping.dbc_path))  # type: ignore[attr-defined]
        control = db.get_message_by_name("VGW_ControlCmd")
        with recorded(rig) as rec:
            rig.client.send(drive())  # the command it streamed: nothing to ramp
            await asyncio.sleep(0.15)  # less than the 200 ms command timeout
        sent = [
            control.decode(bytes(m.data))
            for _, m in rec.frames
            if m.arbitration_id == control.frame_id
        ]
        assert len(sent) >= 6  # one command, a frame every 20 ms
        assert {(v["AccelCmd"], v["SteerAngleCmd"], v["SpeedCmd"]) for v in sent} == {
            (1.5, 0.0, 5.0)
        }
        counters = [v["Counter"] for v in sent]
        assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters))


async def test_reports_go_out_at_regular_rates() -> None:
    async with running() as rig:
        await rig.engage_and_drive(0.5)
        rig.client.drain()
        async with rig.streaming():
            await asyncio.sleep(3.0)
        kinds = [m["type"] for m in rig.client.drain()]
        assert kinds.count("vehicle_odometry") >= 3 * 50 * 0.9  # the vehicle's 50 Hz
        assert 2 <= kinds.count("status") <= 5  # once a second (and on changes)
