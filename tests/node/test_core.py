"""The node core's rules as plain calls: every event with the time the test gives it.

The gateway's parts are built as the gateway builds them (it is constructed, never run), the
simulated vehicle's ECU answers on the same times, and every frame sent passes the safety
monitor. No loop, no timer, no thread: each of these is deterministic by construction, and
the end-to-end tests keep the wiring (the link's sockets, the tasks, the timers).
"""

from __future__ import annotations

import uuid
from collections.abc import Callable

import can
import pytest

from tests.node.harness import BASE
from tests.node.monitor import monitor_for
from vigateway.bus import ManagedBus
from vigateway.config import parse_config
from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    Blinker,
    Gear,
    LongitudinalCommand,
    Mode,
    ModeChangeRequest,
    VehicleStateCommand,
)
from vigateway.node.gateway import Gateway
from vigateway.platforms.dbc import DbcPlatform
from vigateway.platforms.factory import build_platform
from vigateway.safety.intake import RejectCode, Rejected
from vigateway.safety.supervisor import Phase, StopReason
from vigateway.sim.ecu import SimEcu

MS = 1_000_000
CYCLE_MS = 20


class CoreRig:
    """The core, the vehicle and the monitor, stepped one TX cycle at a time."""

    def __init__(self, node: str = "", extra: str = "", base: str = BASE) -> None:
        self.config = parse_config(base.replace("[node]\n", f"[node]\n{node}") + extra)
        self.now = 10_000 * MS
        self.sent: list[can.Message] = []
        platform = build_platform(self.config, self.sent.append)
        assert isinstance(platform, DbcPlatform)
        self.monitor = monitor_for(None, self.config, platform.mapping.dbc_path)
        channel = f"core-{uuid.uuid4().hex}"
        self.bus = ManagedBus(lambda: can.Bus(interface="virtual", channel=channel))
        self.gateway = Gateway(self.config, self.bus, platform, clock=lambda: self.now)
        self.core = self.gateway.core
        self.fresh: list[int] = []
        self.core.on_fresh = self.fresh.append  # the shell's timers are not these tests' matter
        self.ecu = SimEcu(platform.mapping)
        self.hazards_seen = False

    def close(self) -> None:
        self.bus.shutdown()
        self.monitor.assert_clean()

    def admit(self, message: object) -> Rejected | None:
        return self.core.admit(message, self.now)  # type: ignore[arg-type]

    def cycle(self, command: Callable[[int], object] | None = None) -> None:
        """One cycle: a command from the stack (if any), the TX decision, the vehicle's turn."""
        self.now += CYCLE_MS * MS
        if command is not None:
            assert self.admit(command(self.now)) is None
        self.core.tx(self.now)
        for frame in self.sent:
            self.monitor.on_message_received(frame)
            self.ecu.receive(frame, self.now)
        self.sent.clear()
        self.ecu.step(self.now)
        for frame in self.ecu.due_reports(self.now):
            self.monitor.on_message_received(frame)
            self.core.frame(frame, self.now)
        self.hazards_seen |= self.ecu.model.blinker == Blinker.HAZARD

    def run(self, cycles: int, command: Callable[[int], object] | None = None) -> None:
        for _ in range(cycles):
            self.cycle(command)

    def drive_to(self, speed: float) -> None:
        """Engaged, in Drive, the stack asking for more speed until the car goes ``speed``."""
        self.run(5)  # the vehicle's first reports: its gear is known
        assert self.admit(ModeChangeRequest(Mode.AUTONOMOUS)) is None
        assert self.admit(VehicleStateCommand(self.now, gear=Gear.DRIVE)) is None
        for _ in range(1000):
            if self.ecu.model.velocity_mps >= speed:
                return
            self.cycle(_drive)
        pytest.fail(f"never reached {speed} m/s")


def _drive(now_ns: int) -> AckermannControlCommand:
    return AckermannControlCommand(
        now_ns, AckermannLateralCommand(now_ns, 0.0), LongitudinalCommand(now_ns, 6.0, 1.5)
    )


@pytest.fixture
def rig() -> CoreRig:
    made = CoreRig()
    yield made  # type: ignore[misc]
    made.close()


def test_before_an_engage_only_disengaged_frames_go_out(rig: CoreRig) -> None:
    rig.run(20)
    assert not rig.core.platform.engaged
    assert rig.core.tx_started
    assert rig.ecu.model.velocity_mps == 0.0
    assert rig.core.supervisor.phase is Phase.WAITING


def test_the_stacks_command_drives_the_car_once_engaged(rig: CoreRig) -> None:
    rig.drive_to(3.0)
    assert rig.core.platform.engaged
    assert rig.core.supervisor.phase is Phase.ACTIVE
    assert rig.gateway.counts["tx_ok"] > 0


def test_silence_stops_the_car_with_hazards_and_it_holds(rig: CoreRig) -> None:
    rig.drive_to(3.0)
    rig.run(int(6000 / CYCLE_MS))  # the stack falls silent for 6 s
    assert rig.core.supervisor.reason is StopReason.STALE_COMMANDS
    assert rig.core.supervisor.phase is Phase.HOLDING
    assert abs(rig.ecu.model.velocity_mps) < 0.1
    assert rig.hazards_seen
    assert rig.core.platform.engaged  # held by wire at standstill, not handed back


def test_a_disengage_at_speed_stops_then_disengages_at_standstill(rig: CoreRig) -> None:
    rig.drive_to(4.0)
    assert rig.admit(ModeChangeRequest(Mode.MANUAL)) is None
    assert rig.core.supervisor.reason is StopReason.DISENGAGE_REQUEST
    speeds = []
    while rig.core.platform.engaged:
        speeds.append(rig.ecu.model.velocity_mps)
        rig.cycle()
        assert len(speeds) < 1000, "never disengaged"
    assert speeds[0] > 3.9  # by wire through the stop ...
    assert abs(rig.ecu.model.velocity_mps) < 0.1  # ... disengaged at standstill
    assert rig.hazards_seen


def test_hand_over_disengages_at_once_where_the_kit_has_a_safety_driver() -> None:
    rig = CoreRig('disengage_at_speed = "hand_over"\n')
    try:
        rig.drive_to(4.0)
        assert rig.admit(ModeChangeRequest(Mode.MANUAL)) is None
        assert not rig.core.platform.engaged
        assert rig.core.supervisor.reason is None
    finally:
        rig.close()


def test_a_repeated_engage_is_free_and_changes_nothing(rig: CoreRig) -> None:
    rig.drive_to(2.0)
    before = dict(rig.gateway.counts)
    for _ in range(100):
        assert rig.admit(ModeChangeRequest(Mode.AUTONOMOUS)) is None
    assert rig.gateway.counts["mode_change_repeated"] == before.get("mode_change_repeated", 0) + 100
    assert rig.gateway.counts["intake_busy_request"] == 0


def test_requests_beyond_the_budget_are_refused_busy_and_control_still_flows(rig: CoreRig) -> None:
    rig.drive_to(2.0)
    refused = [rig.admit(VehicleStateCommand(rig.now, gear=Gear.DRIVE)) for _ in range(100)]
    busy = [r for r in refused if r is not None]
    assert busy
    assert all(r.code is RejectCode.BUSY for r in busy)
    rig.run(5, _drive)  # the control commands of the same instants are taken
    assert rig.core.supervisor.phase is Phase.ACTIVE


def test_the_vehicle_dropping_out_asks_for_a_new_engage(rig: CoreRig) -> None:
    rig.drive_to(2.0)
    rig.ecu.model.driver_override = True
    rig.run(10, _drive)
    assert not rig.core.platform.engaged
    assert rig.gateway.counts["dbw_dropped_out"] == 1


def test_the_hand_back_stops_a_moving_car_first(rig: CoreRig) -> None:
    assert not rig.core.needs_stop(StopReason.SHUTDOWN, rig.now)  # not engaged: nothing to stop
    rig.drive_to(3.0)
    assert not rig.core.may_hand_back(rig.now)
    assert rig.core.needs_stop(StopReason.SHUTDOWN, rig.now)
    assert rig.core.supervisor.phase is Phase.STOPPING
    while not rig.core.may_hand_back(rig.now):
        rig.cycle()
    assert abs(rig.core.sm.odometry.velocity_mps) <= 0.1  # measured standstill ...
    assert abs(rig.ecu.model.velocity_mps) < 0.2  # ... the car itself a report later
    assert not rig.core.needs_stop(StopReason.SHUTDOWN, rig.now)  # standing: nothing to stop


def test_an_emergency_request_stops_the_car_at_once(rig: CoreRig) -> None:
    rig.drive_to(3.0)
    rig.core.emergency(True, rig.now)
    assert rig.core.supervisor.phase is Phase.STOPPING
    assert rig.core.supervisor.reason is StopReason.EMERGENCY
    assert rig.gateway.counts["emergency_requests"] == 1
