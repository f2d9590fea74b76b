"""A held emergency stop outlives a restart: only the clear ends it.

The gateway runs in process with the simulated vehicle and ``[emergency] state_file``; the stack
raises the emergency and ends its request; the gateway is stopped and a new one started on the
same file: it holds the stop again (the stack's engage and commands change nothing) until the
clear, which removes the file. Under systemd the file is in the unit's ``StateDirectory``.
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path

import pytest

from vigateway.messages import EmergencyClear, EmergencyRequest
from vigateway.node.latch_file import restore, save, state_path
from vigateway.safety.emergency import EmergencyConfig, EmergencyLatch
from vigateway.safety.supervisor import Phase, StopReason

from .harness import drive, running


@pytest.mark.asyncio
@pytest.mark.looptime(start=1000)
async def test_a_restart_keeps_the_emergency_stop_until_the_clear(tmp_path: Path) -> None:
    state = tmp_path / "emergency.json"
    async with running(emergency={"state_file": str(state)}) as rig:
        await rig.engage_and_drive(seconds=1.0)
        rig.client.send(EmergencyRequest(emergency=True))
        rig.client.send(EmergencyRequest(emergency=False))
        await rig.until(state.exists)
    assert state.exists()  # the first gateway has ended; its stop is on disk
    async with running(emergency={"state_file": str(state)}) as rig:
        g = rig.gateway
        rig.engage()
        await rig.stream(2.0, drive)  # a stack that drives and engages: still held
        assert StopReason.EMERGENCY in g.supervisor.critical
        assert g.supervisor.phase is not Phase.ACTIVE
        assert rig.ecu.model.velocity_mps == 0.0
        rig.client.send(EmergencyClear())
        await rig.until(lambda: not state.exists())
        rig.engage()
        await rig.stream(1.0, drive)
        assert g.supervisor.phase is Phase.ACTIVE


def test_where_the_file_is() -> None:
    assert state_path("/x/e.json", {"STATE_DIRECTORY": "/var/lib/v"}) == Path("/x/e.json")
    assert state_path(None, {"STATE_DIRECTORY": "/var/lib/v/can0:/other"}) == Path(
        "/var/lib/v/can0/emergency.json"
    )
    assert state_path(None, {}) is None
    assert state_path("", {}) is None


def test_nothing_kept_holds_nothing(tmp_path: Path) -> None:
    latch = EmergencyLatch(EmergencyConfig(), 0)
    assert restore(latch, None) == frozenset()
    assert restore(latch, tmp_path / "absent.json") == frozenset()
    assert latch.latched(0) == frozenset()
    save(None, frozenset({StopReason.EMERGENCY}))  # nowhere to keep it: nothing happens


@pytest.mark.parametrize(
    "text", ["", "not json", '{"held": "emergency_request"}', '{"held": ["no_such"]}', "x" * 5000]
)
def test_a_damaged_file_holds_the_stop(tmp_path: Path, text: str) -> None:
    """The safe reading of a damaged record of an emergency: it was one."""
    state = tmp_path / "emergency.json"
    state.write_text(text)
    latch = EmergencyLatch(EmergencyConfig(), 0)
    assert restore(latch, state) == {"unreadable"}
    assert latch.latched(0) == {StopReason.EMERGENCY}


def test_saved_then_restored_then_cleared(tmp_path: Path) -> None:
    state = tmp_path / "emergency.json"
    save(state, frozenset({StopReason.HEARTBEAT_LOST, StopReason.EMERGENCY}))
    latch = EmergencyLatch(EmergencyConfig(), 0)
    assert restore(latch, state) == {"emergency_heartbeat_lost", "emergency_request"}
    assert latch.clear(0) is None
    save(state, latch.latched(0))
    assert not state.exists()
    save(state, frozenset())  # removed already: nothing to remove


def test_a_state_file_that_cannot_be_written_is_one_line(tmp_path: Path) -> None:
    from .harness import captured_logs  # noqa: PLC0415

    with captured_logs() as logs:
        save(tmp_path / "no" / "such" / "dir.json", frozenset({StopReason.EMERGENCY}))
    assert [e["event"] for e in logs] == ["emergency_not_kept"]


@pytest.mark.parametrize("kind", ["fifo", "directory"])
def test_a_state_file_that_is_not_a_file_holds_the_stop_without_blocking(
    tmp_path: Path, kind: str
) -> None:
    state = tmp_path / "emergency.json"
    if kind == "fifo":
        os.mkfifo(state)  # no writer: a blocking read would never return
    else:
        state.mkdir()
    latch = EmergencyLatch(EmergencyConfig(), 0)
    assert restore(latch, state) == {"unreadable"}
    assert latch.latched(0) == {StopReason.EMERGENCY}


def test_a_fifo_where_the_temporary_file_goes_never_blocks_the_save(tmp_path: Path) -> None:
    state = tmp_path / "emergency.json"
    os.mkfifo(tmp_path / ".emergency.json.new")  # no reader: writing into it would block
    args = (state, frozenset({StopReason.EMERGENCY}))
    done = threading.Thread(target=save, args=args, daemon=True)
    done.start()
    done.join(10)
    assert not done.is_alive()
    assert json.loads(state.read_text()) == {"held": ["emergency_request"]}
    assert not (tmp_path / ".emergency.json.new").exists()
