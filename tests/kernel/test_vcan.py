"""The gateway and the simulated vehicle as separate processes on the kernel's ``vcan``.

A drive, then the stack falls silent: the stale-command stop with hazards. ``candump -L``
records the whole run from outside; the frames, decoded with cantools, satisfy the safety
monitor's rules, and the gateway's own ``--record`` log holds the same frames. Then the peers
that are not vigateway: ``cansend`` of one of the gateway's command ids (a second sender: the
critical stop) and ``cangen`` flooding other ids (no stop).
"""

from __future__ import annotations

import asyncio
import signal
from collections import defaultdict
from pathlib import Path

import can
import pytest

from tests.node.monitor import SafetyMonitor
from vigateway.config import load_config
from vigateway.messages import Blinker
from vigateway.safety.supervisor import STANDSTILL_MPS

from .rig import (
    DBC,
    SLOW,
    VCAN0,
    gateway,
    moving,
    peer,
    processes,
    read_log,
    seconds,
    sh,
    status,
    streaming,
    vcan,
    vehicle,
)

pytestmark = [pytest.mark.kernel, pytest.mark.asyncio]

CONTROL_ID = 0x100  # VGW_ControlCmd, the gateway's own
FLOOD_ID = 0x3FF  # no message of the reference DBC


def _by_id(frames: list[can.Message]) -> dict[int, list[bytes]]:
    out: dict[int, list[bytes]] = defaultdict(list)
    for f in frames:
        out[f.arbitration_id].append(bytes(f.data))
    return out


def _contains_run(whole: list[bytes], part: list[bytes]) -> bool:
    """Whether ``part`` occurs in ``whole`` as one unbroken run."""
    n = len(part)
    return any(whole[i : i + n] == part for i in range(len(whole) - n + 1))


async def test_drive_then_the_stale_command_stop_with_hazards(tmp_path: Path) -> None:
    record = tmp_path / "gateway.log"
    with vcan() as bus:
        async with processes() as procs:
            dump = await peer("candump", "candump", "-L", bus, workdir=tmp_path, procs=procs)
            sim = await vehicle(procs, bus, tmp_path)
            gw, client = await gateway(procs, bus, tmp_path, "--record", str(record))
            async with streaming(client):
                await moving(client, above_mps=2.0)
            # The stack fell silent: the watchdog's smooth stop, hazards on, then holding.
            held = await status(client, lambda s: s["phase"] == "holding", seconds(20))
            assert held["reason"] == "stale_commands", held
            # The vehicle obeyed on SocketCAN too: no plausibility finding (its wheels compared).
            assert not [k for k in held["counters"] if k.startswith("implausible_")], held
            await client.wait_for(
                "vehicle_state_report", lambda r: r["blinker"] == Blinker.HAZARD, seconds(5)
            )
            # Standstill as the gateway judges it (it may hand back at 0.1 m/s, then the
            # vehicle is no longer braked by wire).
            await client.wait_for(
                "vehicle_odometry",
                lambda o: abs(o["velocity_mps"]) <= STANDSTILL_MPS,
                seconds(10),
            )
            assert await gw.stop() == 0, gw.tail()
            assert await sim.stop() == 0, sim.tail()
            await dump.stop(signal.SIGINT)
        dumped = tmp_path / "candump.log"
        dumped.write_text("\n".join(dump.lines) + "\n")

    frames = read_log(dumped)
    monitor = SafetyMonitor(None, load_config(VCAN0), DBC)
    for frame in frames:
        monitor.on_message_received(frame)
    monitor.assert_clean()
    assert monitor.frames["VGW_ControlCmd"] > 50
    assert monitor.frames["VEH_Odometry"] > 50
    # The gateway's record: every id's frames are an unbroken run of what candump saw.
    seen, recorded = _by_id(frames), _by_id(read_log(record))
    assert set(recorded) == set(seen)
    for frame_id, data in recorded.items():
        assert len(data) > 10
        assert _contains_run(seen[frame_id], data), f"0x{frame_id:X}"


async def test_cansend_of_a_command_id_is_a_second_sender(tmp_path: Path) -> None:
    with vcan() as bus:
        async with processes() as procs:
            await vehicle(procs, bus, tmp_path)
            _gw, client = await gateway(procs, bus, tmp_path)
            async with streaming(client):
                await moving(client)
                sh("cansend", bus, f"{CONTROL_ID:03X}#0000000000000000")
                stop = await status(client, lambda s: "foreign_sender" in s["critical"], seconds(5))
                assert stop["phase"] in ("stopping", "holding"), stop
                assert not stop["engaged"] or stop["phase"] == "stopping", stop


async def test_a_cangen_flood_of_other_ids_stops_nothing(tmp_path: Path) -> None:
    flood_s = 5.0
    # 1,000 frames/s on a real machine, 50 under emulation (as heavy for the emulated gateway
    # as about 850 frames/s natively): what the VM carries beside the gateway, the vehicle and
    # the stack (at 250 frames/s, commands and reports came late by the config's own deadlines).
    gap_ms = max(1, round(SLOW))
    with vcan() as bus:
        async with processes() as procs:
            await vehicle(procs, bus, tmp_path)
            _gw, client = await gateway(procs, bus, tmp_path)
            # The peers start first: starting a process stalls the test's own (the stack's)
            # loop for a moment, which under emulation can be as long as a command timeout.
            dump = await peer(
                "candump",
                "candump",
                "-L",
                f"{bus},{FLOOD_ID:03X}:7FF",
                workdir=tmp_path,
                procs=procs,
            )
            flood = await peer(
                "cangen",
                "cangen",
                bus,
                "-I",
                f"{FLOOD_ID:03X}",
                "-L",
                "8",
                "-D",
                "i",
                "-g",
                f"{gap_ms}",
                workdir=tmp_path,
                procs=procs,
            )
            async with streaming(client) as gap:
                await moving(client)
                client.drain()
                await asyncio.sleep(flood_s)  # driving in the flood
                statuses = [m for m in client.drain() if m["type"] == "status"]
            await flood.stop(signal.SIGINT)
            await dump.stop(signal.SIGINT)
    assert statuses
    stops = [(s["phase"], s["reason"], s["critical"]) for s in statuses if s["phase"] != "active"]
    assert stops == [], f"{stops[:3]}; the stack's longest gap between commands {gap[0]:.3f} s"
    flooded = [line for line in dump.lines if f" {FLOOD_ID:03X}#" in line]
    stamps = [float(line.split(")")[0][1:]) for line in flooded]
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    print(f"cangen flood: {len(stamps)} frames at {rate:.0f} frames/s")
    assert len(stamps) > 0.8 * flood_s * 1000 / gap_ms
