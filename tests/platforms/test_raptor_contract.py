"""The Raptor kit's frames against the rules of Autoware.Auto's ne_raptor_interface, as literals.

Each rule is restated here from the C++ driver (``ne_raptor_interface.cpp``), not from
vigateway's mapping: for a sweep of commands through the safety state machine and the Raptor
platform, the frames on the bus (decoded with New Eagle's DBC) carry what the C++ would send.
Where vigateway differs on purpose, the test says so.
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterator

import can
import cantools
import pytest

from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    ControlKind,
    Gear,
    Headlight,
    HighLevelControlCommand,
    LongitudinalCommand,
    Mode,
    VehicleControlCommand,
    VehicleStateCommand,
    Wiper,
)
from vigateway.safety import SafetyStateMachine
from vigateway.safety.intake import Accepted, Intake, IntakeConfig

from .rig import RAPTOR_DBC, Rig

pytestmark = pytest.mark.skipif(
    not RAPTOR_DBC.exists(), reason=f"{RAPTOR_DBC} is absent (the shared real-data folder)"
)

ACCEL_LIMIT = 3.0  # the safety core's accel_limits, which the C++ takes as its own
JERK_LIMIT = 1.0  # acceleration_positive_jerk_limit, deceleration_negative_jerk_limit
MAX_STEER_ANGLE = 470.0  # deg; the C++ sends it as the steering-wheel rate limit too


def new_eagle_rate(angle_velocity: float) -> float:
    """AKit_SteeringWhlAngleVelocityLim as New Eagle's driver packs it, on the wire [deg/s].

    raptor_dbw_can.cpp: max(1, min(254, round(|v| / 2))) as the physical value, then the DBC's
    10 deg/s steps (truncated): 470 deg/s from ne_raptor_interface is 230 on the wire.
    """
    halved = max(1.0, min(254.0, round(abs(angle_velocity) / 2)))
    return float(int(halved / 10) * 10)


def cpp_speed(v: float, gear: int) -> float:
    """AKit_SpeedReq: 0 when the speed's sign disagrees with the gear, else |v|."""
    if (gear == Gear.DRIVE and v < 0) or (gear == Gear.REVERSE and v > 0):
        return 0.0
    return abs(v)


def cpp_accel_limit(a: float) -> float:
    """AKit_SpeedModeAccelLim: the commanded acceleration inside (0, limit), else the limit."""
    return a if 0 < a < ACCEL_LIMIT else ACCEL_LIMIT


def cpp_decel_limit(a: float) -> float:
    """AKit_SpeedModeDecelLim: |a| for a inside (-limit, 0), else the limit."""
    return abs(a) if -ACCEL_LIMIT < a < 0 else ACCEL_LIMIT


class Kit:
    """The Raptor platform behind the safety state machine, a simulated kit, a bus listener."""

    def __init__(self, control_kind: ControlKind = "ackermann") -> None:
        channel = f"raptor-{uuid.uuid4().hex}"
        self.rig = Rig("raptor", channel=channel, control_kind=control_kind)
        self.listener = can.Bus(interface="virtual", channel=channel)
        self.db = cantools.database.load_file(str(RAPTOR_DBC), strict=False)
        self.sm = SafetyStateMachine()
        self.latest: dict[int, bytes] = {}

    def close(self) -> None:
        self.listener.shutdown()
        self.rig.close()

    def step(self, control: object, state: VehicleStateCommand | None = None, n: int = 1) -> None:
        """Make ``control`` safe as the gateway does, then send it for ``n`` cycles."""
        p = self.rig.platform
        for _ in range(n):
            if p.odometry is not None:
                self.sm.update(p.odometry.value, p.state_report.value if p.state_report else None)
            safe = self.sm.compute_safe_commands(control, state)  # type: ignore[type-var]
            self.rig.cycle(safe.control, safe.state)

    def last(self, message: str) -> dict[str, float]:
        """The signals of the newest ``message`` frame the gateway sent."""
        while (msg := self.listener.recv(timeout=0)) is not None:
            self.latest[msg.arbitration_id] = bytes(msg.data)
        frame_id = self.db.get_message_by_name(message).frame_id
        assert frame_id in self.latest, f"no {message} frame"
        decoded = self.db.decode_message(frame_id, self.latest[frame_id], decode_choices=False)
        assert isinstance(decoded, dict)
        return decoded

    def engage(self, gear: Gear) -> None:
        self.rig.platform.handle_mode_change_request(Mode.AUTONOMOUS)
        self.step(ack(0.0, 0.0), VehicleStateCommand(gear=gear), n=60)
        assert self.rig.platform.engaged
        assert self.rig.ecu.model.gear == gear


def ack(speed: float, accel: float, rate: float = 0.0) -> AckermannControlCommand:
    return AckermannControlCommand(
        lateral=AckermannLateralCommand(steering_tire_angle=0.0, steering_tire_rotation_rate=rate),
        longitudinal=LongitudinalCommand(speed=speed, acceleration=accel),
    )


@pytest.fixture
def kit() -> Iterator[Kit]:
    k = Kit()
    yield k
    k.close()


@pytest.mark.parametrize("gear", [Gear.DRIVE, Gear.REVERSE])
@pytest.mark.parametrize("speed", [-2.0, -0.5, 0.0, 0.5, 2.0])
def test_the_speed_request_follows_the_gear(kit: Kit, gear: Gear, speed: float) -> None:
    kit.engage(gear)
    kit.step(ack(speed, 0.5))
    sent = kit.last("AKit_AccelPdlRequest")
    assert sent["AKit_SpeedReq"] == pytest.approx(cpp_speed(speed, gear), abs=0.005)
    assert sent["AKit_AccelPdlEnblReq"] == 1


@pytest.mark.parametrize("accel", [-4.0, -3.0, -1.5, -0.2, 0.0, 0.2, 1.5, 3.0, 4.0])
def test_accel_and_decel_limits_follow_the_commanded_acceleration(kit: Kit, accel: float) -> None:
    kit.engage(Gear.DRIVE)
    kit.step(ack(2.0, accel))
    clamped = min(max(accel, -3.0), 3.0)  # the safety core's clamp comes first
    up = kit.last("AKit_AccelPdlRequest")
    down = kit.last("AKit_BrakeRequest")
    assert up["AKit_SpeedModeAccelLim"] == pytest.approx(cpp_accel_limit(clamped), abs=0.05)
    assert down["AKit_SpeedModeDecelLim"] == pytest.approx(cpp_decel_limit(clamped), abs=0.05)
    assert up["AKit_SpeedModePosJerkLim"] == pytest.approx(JERK_LIMIT)
    assert down["AKit_SpeedModeNegJerkLim"] == pytest.approx(JERK_LIMIT)


@pytest.mark.parametrize(
    "command",
    [ack(2.0, 0.5, rate=0.0), VehicleControlCommand(long_accel_mps2=0.5, velocity_mps=2.0)],
    ids=["ackermann-rate-0", "basic-no-rate"],
)
def test_the_steering_rate_limit_is_never_zero(kit: Kit, command: object) -> None:
    # An unset rate gets what the kits were driven with: 470 deg/s through New Eagle's driver.
    kit.engage(Gear.DRIVE)
    kit.step(command)
    sent = kit.last("AKit_SteeringRequest")
    assert sent["AKit_SteeringWhlAngleVelocityLim"] == new_eagle_rate(MAX_STEER_ANGLE) == 230


@pytest.mark.parametrize("tire_rate", [0.6, 0.1, 0.001])
def test_a_requested_steering_rate_is_kept(kit: Kit, tire_rate: float) -> None:
    # vigateway differs on purpose: the C++ always sends its one rate; a stack that asks for a
    # faster wheel (within the safety core's 0.6 rad/s of tire angle) or a slower one gets it,
    # never under one 10 deg/s step (a 0 would be no limit at all).
    kit.engage(Gear.DRIVE)
    kit.step(ack(2.0, 0.5, rate=tire_rate))
    sent = kit.last("AKit_SteeringRequest")
    ratio = kit.rig.platform.mapping.platform.steering_ratio
    expected = max(10, round(tire_rate * ratio * 180 / math.pi / 10) * 10)
    assert sent["AKit_SteeringWhlAngleVelocityLim"] == pytest.approx(expected, abs=10)
    assert sent["AKit_SteeringWhlAngleVelocityLim"] >= 10


@pytest.fixture
def curvature_kit() -> Iterator[tuple[Kit, Intake]]:
    """The kit behind a high-level gateway's intake, engaged in Drive."""
    k = Kit(control_kind="high_level")
    wheelbase = k.rig.platform.wheelbase_m
    intake = Intake(IntakeConfig(control_kind="high_level", wheelbase_m=wheelbase), k.sm)
    k.engage(Gear.DRIVE)
    yield k, intake
    k.close()


def send_high_level(kit: Kit, intake: Intake, velocity: float, curvature: float) -> None:
    """One high-level command through the intake and one cycle, as the gateway does."""
    p = kit.rig.platform
    assert p.odometry is not None
    kit.sm.update(p.odometry.value, p.state_report.value if p.state_report else None)
    verdict = intake.accept(HighLevelControlCommand(0, velocity, curvature), kit.rig.now_ns)
    assert isinstance(verdict, Accepted)
    assert verdict.control is not None
    kit.rig.cycle(verdict.control)


def test_high_level_commands_steer_by_curvature(curvature_kit: tuple[Kit, Intake]) -> None:
    # ne_raptor_interface sends a HighLevelControlCommand's curvature as steering request type 2
    # (the kit's vehicle-level closed loop), with the same rate limit.
    kit, intake = curvature_kit
    for _ in range(30):
        send_high_level(kit, intake, 2.0, 0.05)
    sent = kit.last("AKit_SteeringRequest")
    assert sent["AKit_SteeringReqType"] == 2
    assert sent["AKit_SteeringVehCurvatureReq"] == pytest.approx(0.05, abs=0.0001)
    assert "AKit_SteeringWhlAngleReq" not in sent  # the type-2 layout
    assert sent["AKit_SteeringWhlAngleVelocityLim"] == 230
    assert sent["AKit_SteerCtrlEnblReq"] == 1
    # The simulated kit steers the tire angle of that curvature.
    wheelbase = kit.rig.platform.wheelbase_m
    steer = kit.rig.ecu.model.commands.steer_rad
    assert steer == pytest.approx(math.atan(wheelbase * 0.05), abs=1e-3)


def test_a_high_level_curvature_past_the_safety_limit_is_clamped_on_the_wire(
    curvature_kit: tuple[Kit, Intake],
) -> None:
    kit, intake = curvature_kit
    send_high_level(kit, intake, 1.0, 5.0)
    sent = kit.last("AKit_SteeringRequest")
    limit = kit.sm.config.curvature_limits.max
    assert sent["AKit_SteeringVehCurvatureReq"] <= limit + 0.0001


def test_the_driver_stalk_and_cruise_buttons_are_blocked_only_while_engaged(kit: Kit) -> None:
    kit.step(ack(0.0, 0.0))
    before = kit.last("AKit_OtherActuators")
    kit.engage(Gear.DRIVE)
    kit.step(ack(0.0, 0.0))
    engaged = kit.last("AKit_OtherActuators")
    names = ("AKit_BlockBasicCruiseCtrlBtns", "AKit_BlockAdapCruiseCtrlBtns")
    for name in (*names, "AKit_BlockTurnSigStalkInpts"):
        assert before[name] == 0
        assert engaged[name] == 1


def test_disengaged_control_frames_carry_neutral_limits(kit: Kit) -> None:
    kit.step(ack(2.0, 1.0))  # never engaged
    up = kit.last("AKit_AccelPdlRequest")
    down = kit.last("AKit_BrakeRequest")
    steer = kit.last("AKit_SteeringRequest")
    assert up["AKit_AccelPdlEnblReq"] == 0
    assert up["AKit_SpeedReq"] == 0
    assert up["AKit_SpeedModeAccelLim"] == 0
    assert up["AKit_SpeedModePosJerkLim"] == 0
    assert down["AKit_SpeedModeDecelLim"] == 0
    assert steer["AKit_SteeringWhlAngleVelocityLim"] == 0
    # vigateway differs on purpose: the request types are multiplexers that fix each frame's
    # layout, and stay (New Eagle's driver zeroes them too).
    assert up["AKit_AccelReqType"] == 2


def test_a_kit_that_is_not_ready_never_engages(kit: Kit) -> None:
    kit.rig.ecu.faults.reported["dbw.ready"] = 0.0
    kit.rig.platform.handle_mode_change_request(Mode.AUTONOMOUS)
    kit.step(ack(0.0, 0.0), VehicleStateCommand(gear=Gear.DRIVE), n=20)
    assert not kit.rig.platform.engaged  # the enable is dropped after the debounce
    assert kit.last("AKit_AccelPdlRequest")["AKit_AccelPdlEnblReq"] == 0


@pytest.mark.parametrize("fault", ["dbw", "brake", "accelerator", "steering", "driver_override"])
def test_a_kit_fault_or_a_driver_override_disengages(kit: Kit, fault: str) -> None:
    kit.engage(Gear.DRIVE)
    target = "dbw.driver_override" if fault == "driver_override" else f"fault.{fault}"
    kit.rig.ecu.faults.reported[target] = 1.0
    kit.step(ack(2.0, 0.5), n=3)
    assert kit.rig.platform.vehicle_faults() == (fault,)
    assert not kit.rig.platform.engaged
    assert kit.last("AKit_AccelPdlRequest")["AKit_AccelPdlEnblReq"] == 0
    kit.rig.ecu.faults.reported.clear()
    kit.step(ack(2.0, 0.5), n=3)
    assert kit.rig.platform.vehicle_faults() == ()
    assert not kit.rig.platform.engaged  # until the stack engages again
    kit.engage(Gear.DRIVE)


def test_a_gear_fault_is_recorded_not_disengaging(kit: Kit) -> None:
    kit.engage(Gear.DRIVE)
    kit.rig.ecu.faults.reported["fault.gear"] = 1.0
    kit.step(ack(2.0, 0.5), n=3)
    assert kit.rig.platform.vehicle_faults() == ()
    assert kit.rig.platform.engaged
    extras = kit.rig.platform.extras
    assert extras is not None
    assert extras.value.faults["gear"]


WHEELS = [f"extra.wheel_speed_{w}_radps" for w in ("fl", "fr", "rl", "rr")]


@pytest.mark.parametrize(
    ("gear", "wheels", "velocity"),
    [
        (Gear.DRIVE, [-2.0] * 4, -0.5),  # rolling back in Drive reads as backwards
        (Gear.REVERSE, [2.0] * 4, 0.5),  # rolling forward in Reverse reads as forwards
        (Gear.DRIVE, [2.0, 2.0, -2.0, 2.0], 0.5),  # wheels disagree: the gear's sign
        (Gear.REVERSE, [0.0] * 4, -0.5),  # wheels still: the gear's sign
    ],
)
def test_the_direction_of_travel_comes_from_the_wheels(
    kit: Kit, gear: Gear, wheels: list[float], velocity: float
) -> None:
    kit.engage(gear)
    reported = kit.rig.ecu.faults.reported
    reported.update(dict(zip(WHEELS, wheels, strict=True)))
    reported["odometry.velocity_mps"] = 0.5
    kit.step(ack(0.0, 0.0), n=3)
    odometry = kit.rig.platform.odometry
    assert odometry is not None
    assert odometry.value.velocity_mps == pytest.approx(velocity, abs=0.01)


def test_the_reported_speed_is_in_metres_per_second(kit: Kit) -> None:
    # vigateway differs on purpose: the C++ multiplies DBW_MiscVehicleSpeed by km/h -> m/s,
    # but the DBC gives the signal in m/s.
    assert kit.db.get_message_by_name("DBW_Misc").get_signal_by_name(
        "DBW_MiscVehicleSpeed"
    ).unit in ("m/s", "mps")
    kit.engage(Gear.DRIVE)
    kit.rig.ecu.faults.reported["odometry.velocity_mps"] = 5.0
    kit.step(ack(0.0, 0.0), n=3)
    odometry = kit.rig.platform.odometry
    assert odometry is not None
    assert odometry.value.velocity_mps == pytest.approx(5.0, abs=0.01)


def _report(kit: Kit, message: str, **values: float) -> None:
    """One report frame with raw values, straight into the gateway's platform."""
    msg = kit.db.get_message_by_name(message)
    full = {s.name: 0 for s in msg.signals} | values
    data = msg.encode(full, scaling=True, strict=False)
    frame = can.Message(arbitration_id=msg.frame_id, is_extended_id=True, data=data)
    kit.rig.now_ns += 20_000_000
    kit.rig.platform.update(frame, kit.rig.now_ns)


def test_reports_read_as_the_kit_means_them() -> None:
    kit = Kit()  # a platform that has heard nothing yet: no counter to follow
    try:
        p = kit.rig.platform
        rpt = "DBW_OtherActuatorsReport"
        _report(kit, rpt, DBW_HornState=1, DBW_LowBeamState=2, DBW_HighBeamState=2)
        assert p.state_report is not None
        assert p.state_report.value.horn is True
        assert p.state_report.value.headlight == 3  # HIGH: the high beam is reported
        _report(kit, rpt, DBW_OtherActRollingCntr=1, DBW_HornState=3, DBW_LowBeamState=3)
        state = p.state_report.value
        assert state.horn is True  # "SNA": unknown, the last state kept (it used to read as on)
        assert p.counters["unknown_state.horn"] == 1
        assert state.headlight == 1  # a faulted low beam is not HIGH: OFF from the high beam
        _report(kit, "DBW_BrakeReport", DBW_BrakeParkingBrkStatus=2)
        assert p.state_report.value.hand_brake is True
        _report(kit, "DBW_BrakeReport", DBW_BrakeRollingCntr=1, DBW_BrakeParkingBrkStatus=1)
        assert p.state_report.value.hand_brake is False
    finally:
        kit.close()


def test_the_build_number_is_sent_as_the_cpp_does(kit: Kit) -> None:
    kit.step(ack(0.0, 0.0))
    assert kit.last("AKit_GlobalEnbl")["AKit_SoftwareBuildNumber"] == 0xFFFF


@pytest.mark.parametrize(
    ("headlight", "low", "high"),
    [(Headlight.ON, 2, 0), (Headlight.HIGH, 0, 1), (Headlight.OFF, 0, 0)],
)
def test_beams_as_the_cpp_asks_for_them(
    kit: Kit, headlight: Headlight, low: int, high: int
) -> None:
    kit.engage(Gear.DRIVE)
    kit.step(ack(0.0, 0.0), VehicleStateCommand(headlight=headlight))
    sent = kit.last("AKit_OtherActuators")
    assert (sent["AKit_LowBeamReq"], sent["AKit_HighBeamReq"]) == (low, high)


@pytest.mark.parametrize(("wiper", "code"), [(Wiper.LOW, 11), (Wiper.HIGH, 12), (Wiper.OFF, 0)])
def test_the_rear_wiper_follows_the_front(kit: Kit, wiper: Wiper, code: int) -> None:
    kit.engage(Gear.DRIVE)
    kit.step(ack(0.0, 0.0), VehicleStateCommand(wiper=wiper, headlight=Headlight.ON))
    sent = kit.last("AKit_OtherActuators")
    assert sent["AKit_FrontWiperReq"] == sent["AKit_RearWiperReq"] == code


def test_no_command_keeps_the_lamps_as_they_are(kit: Kit) -> None:
    kit.engage(Gear.DRIVE)
    kit.step(ack(0.0, 0.0), VehicleStateCommand(headlight=Headlight.ON), n=20)
    assert kit.rig.ecu.model.headlight == Headlight.ON
    kit.step(ack(0.0, 0.0), VehicleStateCommand(), n=5)  # NO_COMMAND
    sent = kit.last("AKit_OtherActuators")
    assert (sent["AKit_LowBeamReq"], sent["AKit_HighBeamReq"]) == (2, 0)  # not handed back
