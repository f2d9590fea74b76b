"""Contract tests: every registered platform, against the simulated vehicle on a virtual bus.

A new platform is tested by registering it (and naming the DBC it is tested with in
``rig.PLATFORM_DBC``).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    Blinker,
    Gear,
    Headlight,
    LongitudinalCommand,
    Mode,
    VehicleStateCommand,
    Wiper,
)
from vigateway.platforms.interface import PlatformStatus
from vigateway.platforms.registry import available_platforms
from vigateway.safety import DbwState

from .rig import MS, PLATFORM_FILES, Rig

DRIVE = AckermannControlCommand(
    lateral=AckermannLateralCommand(steering_tire_angle=0.1, steering_tire_rotation_rate=0.3),
    longitudinal=LongitudinalCommand(speed=5.0, acceleration=1.0),
)


def _platforms() -> list[object]:
    out: list[object] = []
    for name in available_platforms():
        files = PLATFORM_FILES.get(name)
        if files is None:
            reason = f"{name}: add its mapping and DBC to rig.PLATFORM_FILES to test it"
            out.append(pytest.param(name, marks=pytest.mark.skip(reason=reason)))
        elif files[1] is not None and not files[1].exists():
            reason = f"{files[1]} is absent (the shared real-data folder)"
            out.append(pytest.param(name, marks=pytest.mark.skip(reason=reason)))
        else:
            out.append(name)
    return out


@pytest.fixture(params=_platforms())
def rig(request: pytest.FixtureRequest) -> Iterator[Rig]:
    r = Rig(request.param)
    yield r
    r.close()


def engage(rig: Rig) -> None:
    assert rig.platform.handle_mode_change_request(Mode.AUTONOMOUS) is PlatformStatus.OK
    rig.cycle(DRIVE, VehicleStateCommand(gear=Gear.DRIVE), n=5)
    assert rig.platform.dbw_state is DbwState.ENABLED
    assert rig.ecu.model.dbw_engaged


def test_nothing_is_sent_while_disengaged(rig: Rig) -> None:
    rig.cycle(DRIVE, VehicleStateCommand(gear=Gear.DRIVE, blinker=Blinker.LEFT), n=25)
    assert rig.decoded, "the vehicle saw no frame at all"
    for name, frame in rig.decoded:
        assert frame.enable in (None, False), name
        for field in ("accel_mps2", "speed_mps", "steer_rad", "steer_rate_radps"):
            assert frame.values.get(field, 0.0) == 0.0, (name, field)
    model = rig.ecu.model
    assert not model.dbw_engaged
    assert model.velocity_mps == 0.0
    assert model.gear == Gear.PARK
    assert model.blinker == Blinker.OFF
    assert not rig.platform.engaged


def test_engaged_commands_reach_the_vehicle(rig: Rig) -> None:
    engage(rig)
    rig.cycle(DRIVE, VehicleStateCommand(gear=Gear.DRIVE), n=3)
    commands = rig.ecu.model.commands
    assert commands.steer_rad == pytest.approx(0.1, abs=1e-3)
    assert commands.speed_mps == pytest.approx(5.0, abs=0.01)
    # The vehicle drives and reports back.
    rig.cycle(DRIVE, VehicleStateCommand(), n=400)
    model = rig.ecu.model
    assert model.gear == Gear.DRIVE
    assert model.velocity_mps == pytest.approx(5.0, abs=0.1)
    assert model.steer_rad == pytest.approx(0.1, abs=1e-3)
    odometry = rig.platform.odometry
    assert odometry is not None
    assert odometry.value.velocity_mps == pytest.approx(model.velocity_mps, abs=0.02)
    assert odometry.value.front_wheel_angle_rad == pytest.approx(0.1, abs=1e-3)
    assert odometry.received_ns > rig.now_ns - 100 * MS
    state = rig.platform.state_report
    assert state is not None
    assert state.value.gear == Gear.DRIVE
    assert rig.platform.stale_reports(rig.now_ns) == ()
    counters = dict(rig.platform.counters)
    assert counters.pop("rx_ok") > 0
    assert counters == {}  # nothing rejected, nothing unknown


def test_state_commands_reach_the_vehicle(rig: Rig) -> None:
    engage(rig)
    state = VehicleStateCommand(blinker=Blinker.HAZARD, headlight=Headlight.ON, wiper=Wiper.LOW)
    rig.cycle(DRIVE, state, n=30)
    model = rig.ecu.model
    assert (model.blinker, model.headlight, model.wiper) == (
        Blinker.HAZARD,
        Headlight.ON,
        Wiper.LOW,
    )
    report = rig.platform.state_report
    assert report is not None
    assert report.value.blinker == Blinker.HAZARD
    assert report.value.wiper == Wiper.LOW


def test_disengage_stops_control(rig: Rig) -> None:
    engage(rig)
    rig.cycle(DRIVE, n=100)
    assert rig.platform.handle_mode_change_request(Mode.MANUAL) is PlatformStatus.OK
    rig.decoded.clear()
    rig.cycle(DRIVE, n=5)
    assert not rig.platform.engaged
    assert not rig.ecu.model.dbw_engaged
    assert all(frame.enable in (None, False) for _, frame in rig.decoded)


def test_driver_override_disengages_until_engaged_again(rig: Rig) -> None:
    engage(rig)
    rig.ecu.model.driver_override = True
    rig.cycle(DRIVE, n=5)
    extras = rig.platform.extras
    assert extras is not None
    assert extras.value.driver_override
    assert rig.platform.dbw_state is DbwState.DISABLED
    assert rig.platform.counters["driver_override"] == 1
    rig.ecu.model.driver_override = False
    rig.cycle(DRIVE, n=10)
    assert rig.platform.dbw_state is DbwState.DISABLED  # no silent re-engage
    engage(rig)


def _odometry_report(rig: Rig) -> str:
    for codec in rig.platform.mapping.rx:
        if "odometry.front_wheel_angle_rad" in codec.targets:
            return codec.name
    raise AssertionError("no odometry report")


def test_missing_report_is_detected(rig: Rig) -> None:
    engage(rig)
    name = _odometry_report(rig)
    rig.ecu.faults.silent.add(name)
    rig.cycle(DRIVE, n=15)
    assert name in rig.platform.stale_reports(rig.now_ns)
    assert rig.platform.stale_reports(rig.now_ns) == (name,)


def test_corrupt_report_is_detected(rig: Rig) -> None:
    engage(rig)
    name = _odometry_report(rig)
    codec = next(c for c in rig.platform.mapping.rx if c.name == name)
    faults = rig.ecu.faults
    (faults.bad_checksum if codec.checksum_signal else faults.skip_counter).add(name)
    rig.cycle(DRIVE, n=10)
    counters = rig.platform.counters
    assert counters.get("bad_checksum", 0) + counters.get("bad_counter", 0) >= 3
    assert name in rig.platform.stale_reports(rig.now_ns)


def test_frozen_report_is_detected(rig: Rig) -> None:
    engage(rig)
    name = next(c.name for c in rig.platform.mapping.rx if c.counter_signal)
    rig.ecu.faults.frozen.add(name)
    rig.cycle(DRIVE, n=10)
    assert rig.platform.counters["bad_counter"] >= 3
    assert name in rig.platform.stale_reports(rig.now_ns)


def test_stuck_gear_is_reported_as_it_is(rig: Rig) -> None:
    rig.ecu.model.stuck_gear = True
    engage(rig)
    rig.cycle(DRIVE, VehicleStateCommand(gear=Gear.DRIVE), n=50)
    report = rig.platform.state_report
    assert report is not None
    assert report.value.gear == Gear.PARK


def test_unknown_ids_are_ignored_and_counted(rig: Rig) -> None:
    status = rig.platform.update(
        can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(8)), rig.now_ns
    )
    assert status is PlatformStatus.UNSUPPORTED
    assert rig.platform.counters["unknown_id"] == 1


@pytest.mark.skipif(
    not Path("/sys/class/net/vcan0").exists(),
    reason="vcan0 is absent (this kernel has no SocketCAN: modprobe vcan; "
    "ip link add vcan0 type vcan; ip link set vcan0 up)",
)
def test_reference_over_socketcan_vcan0() -> None:
    rig = Rig("reference", interface="socketcan", channel="vcan0")
    try:
        engage(rig)
        rig.cycle(DRIVE, n=200)
        odometry = rig.platform.odometry
        assert odometry is not None
        assert odometry.value.velocity_mps > 1.0
    finally:
        rig.close()
