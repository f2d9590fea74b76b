"""The generic DBC platform's send paths, one control kind at a time."""

from __future__ import annotations

import math
from pathlib import Path

import can
import pytest

from vigateway.errors import BusError, ConfigError
from vigateway.messages import (
    Gear,
    HighLevelControlCommand,
    Mode,
    RawControlCommand,
    VehicleControlCommand,
    VehicleStateCommand,
)
from vigateway.platforms.builtin import RaptorPlatform, ReferencePlatform
from vigateway.platforms.dbc import DbcPlatform
from vigateway.platforms.interface import PlatformStatus
from vigateway.platforms.mapping import load_mapping
from vigateway.safety import DbwState
from vigateway.sim.ecu import SimEcu

from .rig import RAPTOR_DBC, ROOT, Rig

REFERENCE = ROOT / "vigateway" / "platforms" / "mappings" / "reference.toml"


def sent_values(rig: Rig, message: str) -> dict[str, float]:
    frames = [f for name, f in rig.decoded if name == message]
    assert frames, f"no {message} reached the vehicle"
    return frames[-1].values


def engaged_rig(name: str = "reference") -> Rig:
    rig = Rig(name)
    rig.platform.handle_mode_change_request(Mode.AUTONOMOUS)
    rig.cycle(VehicleControlCommand(), n=4)
    assert rig.platform.dbw_state is DbwState.ENABLED
    return rig


def test_vehicle_control_command_fields() -> None:
    rig = engaged_rig()
    try:
        rig.cycle(
            VehicleControlCommand(
                long_accel_mps2=-1.5, velocity_mps=3.0, front_wheel_angle_rad=-0.2
            )
        )
        values = sent_values(rig, "VGW_ControlCmd")
        assert values["accel_mps2"] == pytest.approx(-1.5)
        assert values["speed_mps"] == pytest.approx(3.0)
        assert values["steer_rad"] == pytest.approx(-0.2)
    finally:
        rig.close()


def test_high_level_curvature_becomes_a_tire_angle() -> None:
    rig = engaged_rig()
    try:
        rig.cycle(HighLevelControlCommand(velocity_mps=4.0, curvature=0.05))
        values = sent_values(rig, "VGW_ControlCmd")
        wheelbase = rig.platform.mapping.platform.wheelbase_m
        assert values["steer_rad"] == pytest.approx(math.atan(wheelbase * 0.05), abs=1e-4)
        assert values["speed_mps"] == pytest.approx(4.0)
    finally:
        rig.close()


def test_raw_commands_use_the_raw_message() -> None:
    rig = engaged_rig()
    try:
        rig.platform.handle_mode_change_request(Mode.MANUAL)
        rig.platform.handle_mode_change_request(Mode.AUTONOMOUS)
        rig.cycle(RawControlCommand(throttle=20, brake=0, front_steer=-30), n=4)
        values = sent_values(rig, "VGW_RawCmd")
        assert values == {"throttle": 20.0, "brake": 0.0, "steer": -30.0}
        assert rig.ecu.model.commands.throttle_pct == 20.0
    finally:
        rig.close()


@pytest.mark.skipif(not RAPTOR_DBC.exists(), reason=f"{RAPTOR_DBC} is absent (realdata)")
def test_raptor_has_no_raw_message_and_holds_the_reported_gear() -> None:
    rig = engaged_rig("raptor")
    try:
        assert rig.platform.send_control_command(RawControlCommand(throttle=5)) is (
            PlatformStatus.UNSUPPORTED
        )
        assert rig.platform.counters["unsupported_raw"] == 1
        rig.cycle(VehicleControlCommand(), VehicleStateCommand(gear=Gear.NEUTRAL), n=40)
        assert rig.ecu.model.gear == Gear.NEUTRAL
        # NO_COMMAND: the kit has a "no request" code for the gear, so nothing is asked.
        rig.decoded.clear()
        rig.cycle(VehicleControlCommand(), VehicleStateCommand(), n=2)
        assert sent_values(rig, "AKit_PrndRequest")["gear"] == Gear.NO_COMMAND
        # The turn signal has no such code: NO_COMMAND sends what the vehicle reports.
        assert sent_values(rig, "AKit_OtherActuators")["blinker"] == rig.ecu.model.blinker
    finally:
        rig.close()


def test_bus_errors_are_a_status() -> None:
    def refuse(frame: can.Message) -> None:
        raise BusError("down")

    platform = ReferencePlatform.create(refuse)
    assert platform.send_control_command(VehicleControlCommand()) is PlatformStatus.BUS_ERROR
    assert platform.send_state_command(VehicleStateCommand()) is PlatformStatus.BUS_ERROR
    assert platform.counters["tx_bus_error"] == 2


def test_send_disengaged_drops_engagement_and_sends_every_message() -> None:
    sent: list[can.Message] = []
    platform = ReferencePlatform.create(sent.append)
    platform.handle_mode_change_request(Mode.AUTONOMOUS)
    platform.send_control_command(VehicleControlCommand())
    platform.send_state_command(VehicleStateCommand())
    assert platform.engaged
    sent.clear()
    assert platform.send_disengaged() is PlatformStatus.NOT_ENGAGED
    assert {f.arbitration_id for f in sent} == {0x100, 0x101, 0x102}
    assert not platform.engaged


def test_mode_change_values() -> None:
    platform = ReferencePlatform.create(lambda frame: None)
    assert platform.handle_mode_change_request(Mode.NO_COMMAND) is PlatformStatus.OK
    assert platform.handle_mode_change_request(7) is PlatformStatus.INVALID  # type: ignore[arg-type]
    assert platform.dbw_state is DbwState.DISABLED


def test_a_mapping_that_lacks_a_declared_feature_is_refused(tmp_path: Path) -> None:
    text = REFERENCE.read_text().replace('signals.HornCmd = "horn"\n', "")
    text = text.replace(
        'dbc = "../../dbc/vigateway_dbw.dbc"',
        f'dbc = "{(ROOT / "dbc" / "vigateway_dbw.dbc").as_posix()}"',
    )
    path = tmp_path / "nohorn.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match="the reference platform needs horn"):
        ReferencePlatform(load_mapping(path), lambda frame: None)


def test_a_platform_without_a_mapping_says_so() -> None:
    class Bare(DbcPlatform):
        pass

    with pytest.raises(ConfigError, match="needs a mapping file"):
        Bare.create(lambda frame: None)


def test_raptor_restated() -> None:
    if not RAPTOR_DBC.exists():
        pytest.skip(f"{RAPTOR_DBC} is absent (realdata)")
    platform = RaptorPlatform.create(lambda frame: None, dbc=RAPTOR_DBC)
    ids = {c.name: (c.frame_id, c.is_extended) for c in platform.mapping.tx}
    assert ids == {
        "AKit_GlobalEnbl": (0x2F01, True),
        "AKit_AccelPdlRequest": (0x2F02, True),
        "AKit_SteeringRequest": (0x2F03, True),
        "AKit_BrakeRequest": (0x2F04, True),
        "AKit_PrndRequest": (0x2F05, True),
        "AKit_OtherActuators": (0x2F06, True),
    }
    assert platform.mapping.platform.steering_ratio == 14.8
    steering = next(c for c in platform.mapping.tx if c.name == "AKit_SteeringRequest")
    # 0.1 rad at the tire, 14.8:1, in 0.1 degree steps of the steering wheel.
    data = steering.encode({"steer_rad": 0.1}, enable=True, counter=0)
    assert int.from_bytes(data[0:2], "little", signed=True) == round(
        0.1 * 14.8 * 180 / math.pi * 10
    )


def test_a_frame_that_failed_to_go_out_uses_no_counter_value() -> None:
    sent: list[can.Message] = []
    fail = {"next": False}

    def send(frame: can.Message) -> None:
        if fail["next"]:
            fail["next"] = False
            raise BusError("no buffer space")
        sent.append(frame)

    platform = ReferencePlatform.create(send)
    codec = next(c for c in platform.mapping.tx if c.name == "VGW_ControlCmd")
    platform.send_control_command(VehicleControlCommand())
    fail["next"] = True
    assert platform.send_control_command(VehicleControlCommand()) is PlatformStatus.BUS_ERROR
    platform.send_control_command(VehicleControlCommand())
    counters = [codec.decode(bytes(f.data)).counter for f in sent if f.arbitration_id == 0x100]
    assert counters == [0, 1]  # the receiver sees no gap


@pytest.mark.parametrize("timeout_ms", [200, 1_000])
def test_the_vehicle_drops_out_when_enable_requests_stop_for_its_timeout(timeout_ms: int) -> None:
    rig = engaged_rig()
    rig.ecu.enable_timeout_ns = timeout_ms * 1_000_000
    assert rig.ecu.model.dbw_engaged
    # 500 ms with no command frame: the gateway stalled, the vehicle's own timeout judges it.
    rig.now_ns += 500 * 1_000_000
    rig.ecu.step(rig.now_ns)
    assert rig.ecu.model.dbw_engaged is (timeout_ms > 500)
    for frame in rig.ecu.due_reports(rig.now_ns):
        rig.vehicle_bus.send(frame)
    while (frame := rig.gateway_bus.recv(timeout=0)) is not None:
        rig.platform.update(frame, rig.now_ns)
    # The dropped-out vehicle is reported disengaged: the gateway stops asking (it re-engages
    # only when the stack asks again).
    assert rig.platform.engaged is (timeout_ms > 500)
    rig.close()


def test_a_vehicle_timeout_that_is_not_positive_is_refused() -> None:
    rig = Rig("reference")
    with pytest.raises(ValueError, match="enable_timeout_ns"):
        SimEcu(rig.platform.mapping, enable_timeout_ns=0)
    rig.close()
