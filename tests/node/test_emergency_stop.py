"""The emergency stop that holds, as the node core acts on it: raised, held, cleared.

On the core with the simulated vehicle (:class:`tests.node.test_core.CoreRig`): the request
and the heartbeat's silence each stop the car with hazards and hold it, across a silent stack
and a resumed one, until the clear; the clear is refused while the request stands or the
heartbeat is silent, and after it control returns by the resume rule (fresh commands, an
engage). The same messages over the UDP link: ``tests/node/test_gateway_e2e.py``.
"""

from __future__ import annotations

from vigateway.messages import (
    EmergencyClear,
    EmergencyHeartbeat,
    EmergencyRequest,
    Gear,
    Mode,
    ModeChangeRequest,
    VehicleStateCommand,
)
from vigateway.safety.intake import RejectCode
from vigateway.safety.supervisor import Phase, StopReason

from .harness import captured_logs
from .test_core import CYCLE_MS, CoreRig, _drive

HEARTBEAT = "[emergency]\nheartbeat_timeout_ms = 500\n"


def _held(rig: CoreRig) -> None:
    assert rig.core.supervisor.phase in (Phase.STOPPING, Phase.HOLDING)


def test_a_request_holds_the_car_across_a_silent_and_a_resumed_stack_until_the_clear() -> None:
    rig = CoreRig()
    try:
        rig.drive_to(3.0)
        assert rig.admit(EmergencyRequest(emergency=True)) is None
        assert rig.core.supervisor.reason is StopReason.EMERGENCY
        assert rig.admit(EmergencyRequest(emergency=False)) is None  # asks no more ...
        rig.run(int(6000 / CYCLE_MS))  # ... the stack falls silent: the car stops
        assert rig.core.supervisor.phase is Phase.HOLDING
        assert abs(rig.ecu.model.velocity_mps) < 0.1
        assert rig.hazards_seen
        # The stack comes back and engages: nothing lifts the stop but the clear.
        assert rig.admit(ModeChangeRequest(Mode.AUTONOMOUS)) is None
        rig.run(100, _drive)
        assert rig.core.supervisor.phase is Phase.HOLDING
        assert StopReason.EMERGENCY in rig.core.supervisor.critical
        assert abs(rig.ecu.model.velocity_mps) < 0.1
        assert rig.admit(EmergencyClear()) is None
        assert rig.gateway.counts["emergency_cleared"] == 1
        # Cleared: the resume rule (fresh commands and an engage after the stop began) applies.
        rig.run(10, _drive)
        assert rig.core.supervisor.phase is Phase.ACTIVE
        assert rig.gateway.counts["emergency_requests"] == 1
        assert rig.gateway.counts["emergency_request_ended"] == 1
    finally:
        rig.close()


def test_a_clear_is_refused_while_the_request_stands() -> None:
    rig = CoreRig()
    try:
        rig.drive_to(2.0)
        assert rig.admit(EmergencyRequest(emergency=True)) is None
        refused = rig.admit(EmergencyClear())
        assert refused is not None
        assert refused.code is RejectCode.EMERGENCY_HELD
        assert "still stands" in refused.reason
        assert rig.gateway.counts["emergency_clear_refused"] == 1
        rig.run(10, _drive)
        _held(rig)
    finally:
        rig.close()


def test_a_silent_heartbeat_stops_and_holds_the_car_until_the_clear() -> None:
    rig = CoreRig(extra=HEARTBEAT)
    try:
        rig.run(5)
        assert rig.admit(EmergencyHeartbeat()) is None
        assert rig.admit(ModeChangeRequest(Mode.AUTONOMOUS)) is None
        assert rig.admit(VehicleStateCommand(rig.now, gear=Gear.DRIVE)) is None

        def beating(now_ns: int) -> object:
            assert rig.admit(EmergencyHeartbeat()) is None
            return _drive(now_ns)

        for _ in range(200):
            rig.cycle(beating)
        assert rig.core.supervisor.phase is Phase.ACTIVE
        assert rig.ecu.model.velocity_mps > 1.0
        rig.run(int(600 / CYCLE_MS), _drive)  # the watcher falls silent; the stack drives on
        assert rig.core.supervisor.reason is StopReason.HEARTBEAT_LOST
        rig.run(int(10_000 / CYCLE_MS), beating)  # it beats again: still held
        assert rig.core.supervisor.phase is Phase.HOLDING
        assert abs(rig.ecu.model.velocity_mps) < 0.1
        assert rig.hazards_seen
        assert rig.admit(EmergencyClear()) is None
        assert rig.admit(ModeChangeRequest(Mode.AUTONOMOUS)) is None
        rig.run(10, beating)
        assert rig.core.supervisor.phase is Phase.ACTIVE
    finally:
        rig.close()


def test_a_clear_is_refused_while_the_heartbeat_is_silent() -> None:
    rig = CoreRig(extra=HEARTBEAT)
    try:
        rig.run(int(1000 / CYCLE_MS))  # no watcher ever showed up
        _held(rig)
        assert rig.core.supervisor.reason is StopReason.HEARTBEAT_LOST
        refused = rig.admit(EmergencyClear())
        assert refused is not None
        assert refused.code is RejectCode.EMERGENCY_HELD
        assert "silent" in refused.reason
        assert rig.admit(EmergencyHeartbeat()) is None
        assert rig.admit(EmergencyClear()) is None
    finally:
        rig.close()


def test_a_gateway_whose_watcher_never_showed_up_never_drives() -> None:
    rig = CoreRig(extra=HEARTBEAT)
    try:
        rig.run(5)
        assert rig.admit(ModeChangeRequest(Mode.AUTONOMOUS)) is None
        rig.run(200, _drive)
        _held(rig)
        assert rig.ecu.model.velocity_mps == 0.0
    finally:
        rig.close()


def test_a_flood_of_requests_and_clears_is_counted_not_logged_line_by_line() -> None:
    """An emergency toggled a thousand times, a clear asked a thousand times while it stands:
    one warning each, every one counted (the journal is never a line per message)."""
    rig = CoreRig()
    try:
        rig.drive_to(2.0)
        with captured_logs() as logs:
            for _ in range(1000):
                assert rig.admit(EmergencyRequest(emergency=True)) is None
                assert rig.admit(EmergencyRequest(emergency=False)) is None
            assert rig.admit(EmergencyRequest(emergency=True)) is None
            refused = [rig.admit(EmergencyClear()) for _ in range(1000)]
        assert all(r is not None and r.code is RejectCode.EMERGENCY_HELD for r in refused)
        events = [e["event"] for e in logs]
        assert events.count("emergency_request") == 1
        assert events.count("emergency_clear_refused") == 1
        assert rig.gateway.counts["emergency_requests"] == 1001
        assert rig.gateway.counts["emergency_request_ended"] == 1000
        assert rig.gateway.counts["emergency_clear_refused"] == 1000
        _held(rig)
    finally:
        rig.close()
