"""End to end: a stand-in Autoware node in another process drives the simulated car over DDS.

The node engages through the control-mode service, sends DRIVE and Control at 30 Hz and reads
VelocityReport; the car moves, every frame on the bus passes the safety monitor; the node falls
silent and the watchdog's stop with hazards follows, which HazardLightsReport shows.
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("cyclonedds", reason="the ros2 extra is not installed")

from vigateway.messages import Blinker
from vigateway.safety.supervisor import Phase, StopReason

from .rig import config, domain_id, events, gateway, node

pytestmark = pytest.mark.asyncio


@pytest.mark.parametrize("generation", ["universe", "auto"])
async def test_a_ros2_node_engages_drives_and_the_silence_stops_the_car(
    tmp_path: Path, generation: str
) -> None:
    domain = domain_id()
    async with gateway(config(domain, generation=generation)) as (system, _monitor):
        proc = await node(
            tmp_path,
            "--domain",
            str(domain),
            "--generation",
            generation,
            "--drive",
            "3",
            "--timeout",
            "60",
        )
        got = await events(proc, 90)
        g = system.gateway
        kinds = [e["event"] for e in got]
        assert kinds == ["engaged", "drove", "hazards"], got
        assert got[0]["success"] is True
        assert got[1]["top_mps"] > 2.0  # the car moved, as VelocityReport told the node
        assert g.supervisor.reason is StopReason.STALE_COMMANDS
        assert g.supervisor.phase in (Phase.STOPPING, Phase.HOLDING)
        assert system.ecu is not None
        assert system.ecu.model.blinker == Blinker.HAZARD
        assert g.counts["ros2_mode_requests"] >= 1
        assert g.counts["ros2_samples"] > 50


async def test_an_emergency_request_stops_the_car_and_clamps_are_reported(tmp_path: Path) -> None:
    domain = domain_id()
    async with gateway(config(domain)) as (system, _monitor):
        # 5 m/s2 asked: clamped to the limit, and the node is told so on the report topic.
        proc = await node(
            tmp_path,
            "--domain",
            str(domain),
            "--drive",
            "3",
            "--accel",
            "5",
            "--end",
            "emergency",
            "--timeout",
            "60",
        )
        got = await events(proc, 90)
        g = system.gateway
        assert [e["event"] for e in got] == ["engaged", "drove", "hazards"], got
        assert "clamp_past_threshold" in got[1]["reports"]
        assert g.supervisor.reason is StopReason.EMERGENCY
        assert StopReason.EMERGENCY in g.supervisor.critical
        assert g.counts["emergency_requests"] == 1


async def test_the_held_emergency_stop_is_cleared_through_the_service(tmp_path: Path) -> None:
    """/diagnostics says the stop is held after the request ended; the Trigger service clears it."""
    domain = domain_id()
    async with gateway(config(domain)) as (system, _monitor):
        proc = await node(
            tmp_path, "--domain", str(domain), "--drive", "2", "--end", "emergency", "--clear",
            "--timeout", "60",
        )  # fmt: skip
        got = await events(proc, 90)
        g = system.gateway
        assert [e["event"] for e in got] == ["engaged", "drove", "hazards", "cleared"], got
        cleared = got[-1]
        assert cleared["held"]["vigateway: emergency stop"] == 2  # ERROR while held
        assert cleared["held"]["vigateway: watchdog"] == 2
        assert cleared["replies"][-1] == [True, ""]
        for success, why in cleared["replies"][:-1]:  # refused while the request still stood
            assert not success
            assert why == "the emergency request still stands"
        assert g.counts["emergency_cleared"] == 1
        assert g.counts["emergency_request_ended"] == 1
        assert g.counts["ros2_emergency_clears"] == len(cleared["replies"])
        assert StopReason.EMERGENCY not in g.supervisor.critical
        # The stack sent nothing since: the stop goes on by the resume rule, not the latch.
        assert g.supervisor.phase in (Phase.STOPPING, Phase.HOLDING)
