"""Hostile ROS 2 participants change nothing unsafe, and what they sent is counted.

Each scenario of :mod:`tests.ros2.hostile` runs in its own process against a gateway that is
not engaged (its car at a standstill): NaN and infinity, bytes that are not CDR, a type with
Control's name and another layout, a flood, codes Autoware does not define, an emergency pulse.
Afterwards the car has not moved by them, the gateway still sends its frames, every frame passed
the safety monitor, and the gateway counted what it refused. (Refusals while driving are the
intake's, the same for every link: ``tests/node/test_hostile.py``.)
"""

from __future__ import annotations

import asyncio
import os
import sys
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("cyclonedds", reason="the ros2 extra is not installed")

from vigateway.messages import Mode, ModeChangeRequest
from vigateway.safety.supervisor import Phase, StopReason

from .rig import ROOT, config, cyclone_xml, domain_id, events, gateway

pytestmark = pytest.mark.asyncio


async def hostile(tmp: Path, domain: int, scenario: str) -> int:
    env = os.environ | {"CYCLONEDDS_URI": cyclone_xml(tmp).as_uri()}
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "tests.ros2.hostile",
        "--domain",
        str(domain),
        scenario,
        cwd=ROOT,
        env=env,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
    )
    [result] = await events(proc, 60)
    return int(result["sent"])


@pytest.mark.parametrize(
    ("scenario", "counted"),
    [
        ("nan", ("ros2_refused_not_finite",)),
        # Cyclone DDS refuses most of the bytes at the writer; what gets through decodes to an
        # unset (all-zero) Control, or not at all.
        ("garbage", ("ros2_refused_unstamped", "ros2_malformed")),
        ("unknown_codes", ("ros2_refused_unknown_gear",)),
    ],
)
async def test_refused_samples_are_counted_and_act_on_nothing(
    tmp_path: Path, scenario: str, counted: tuple[str, ...]
) -> None:
    domain = domain_id()
    async with gateway(config(domain)) as (system, _monitor):
        g = system.gateway
        sent = await hostile(tmp_path, domain, scenario)
        assert sent > 0
        assert sum(g.counts[c] for c in counted) >= 1, dict(g.counts)
        # No command of theirs was admitted, so nothing drove: the phase never became active
        # (a busy machine may add a stop of its own: the vehicle's reports late under the flood).
        assert g.intake.control is None
        assert g.supervisor.phase is not Phase.ACTIVE
        assert not g.platform.engaged
        assert system.ecu is not None
        assert system.ecu.model.velocity_mps == 0.0
        assert g.counts["tx_not_engaged"] > 0  # the TX cycle ran on (disengaged frames)
    if scenario == "unknown_codes":
        for code in ("unknown_gear", "unknown_turn_indicators", "unknown_hazard_lights"):
            assert g.counts[f"ros2_refused_{code}"] == 1, code


async def test_a_type_with_controls_name_and_another_layout_reaches_nothing(
    tmp_path: Path,
) -> None:
    domain = domain_id()
    async with gateway(config(domain)) as (system, _monitor):
        g = system.gateway
        assert await hostile(tmp_path, domain, "wrong_layout") == 10
        # DDS does not match a writer whose type is not assignable to the reader's (XTypes
        # type information): not one sample reached the gateway.
        assert g.counts["ros2_samples"] == 0, dict(g.counts)
        assert g.supervisor.phase is Phase.WAITING
        assert system.ecu is not None
        assert system.ecu.model.velocity_mps == 0.0


async def test_a_flood_is_superseded_and_bounded(tmp_path: Path) -> None:
    domain = domain_id()
    async with gateway(config(domain, max_rate_hz=200)) as (system, _monitor):
        g = system.gateway
        tx_before = g.counts["tx_not_engaged"]
        sent = await hostile(tmp_path, domain, "flood")
        assert sent > 2000
        taken = g.counts["ros2_samples"]
        passes = taken - g.counts["ros2_superseded"]
        # At most max_rate_hz passes a second (the flood lasts 2 s; 3 s of slack), however many
        # samples came; the older ones were superseded by the newest.
        assert passes <= 200 * 5, dict(g.counts)
        assert g.counts["tx_not_engaged"] > tx_before  # the TX cycle kept its turn
        assert not g.platform.engaged
        assert system.ecu is not None
        assert system.ecu.model.velocity_mps == 0.0


async def test_a_flood_of_one_mode_request_costs_one_pass(tmp_path: Path) -> None:
    """A request repeated that changes nothing is done before the intake: no pass, no status."""
    domain = domain_id()
    async with gateway(config(domain, max_rate_hz=200)) as (system, _monitor):
        g = system.gateway
        accept = g.intake.accept
        modes: list[object] = []

        def counted(message: object, *args: Any, **kwargs: Any) -> Any:
            if isinstance(message, ModeChangeRequest):
                modes.append(message.mode)
            return accept(message, *args, **kwargs)  # type: ignore[arg-type]

        g.intake.accept = counted  # type: ignore[method-assign]
        sent = await hostile(tmp_path, domain, "engage_flood")
        assert sent > 2000
        passes = g.counts["ros2_samples"] - g.counts["ros2_superseded"]
        assert passes >= 2, dict(g.counts)
        # The first disengage went to the intake; every one after it changed nothing: no pass
        # of the intake, no status published for it.
        assert modes == [Mode.MANUAL], dict(g.counts)
        assert g.counts["mode_change_repeated"] == passes - 1, dict(g.counts)
        assert not g.platform.engaged


async def test_an_emergency_pulse_is_never_superseded(tmp_path: Path) -> None:
    """``true`` then ``false`` in one take: the request still stops the car, and holds it."""
    domain = domain_id()
    async with gateway(config(domain, max_rate_hz=5)) as (system, _monitor):
        g = system.gateway
        assert await hostile(tmp_path, domain, "emergency_pulse") == 3
        assert g.counts["emergency_requests"] == 1, dict(g.counts)
        assert g.counts["emergency_request_ended"] == 1, dict(g.counts)  # its end was taken too
        # The stop holds until a clear, whatever else a busy machine adds (late reports).
        assert StopReason.EMERGENCY in g.supervisor.critical
        assert g.supervisor.phase in (Phase.STOPPING, Phase.HOLDING)
