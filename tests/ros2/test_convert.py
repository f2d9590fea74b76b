"""The translation tables, every value in both directions, and the refusals."""

from __future__ import annotations

import math
from collections import Counter

import pytest

pytest.importorskip("cyclonedds", reason="the ros2 extra is not installed")

from vigateway.config import parse_config
from vigateway.messages import (
    Blinker,
    Gear,
    Mode,
    ReportedMode,
    VehicleOdometry,
    VehicleStateReport,
)
from vigateway.ros2 import convert
from vigateway.ros2.link import Ros2Link
from vigateway.ros2.msgs import types_of

U = types_of("universe")
# Autoware's GearCommand / GearReport constants (autoware_vehicle_msgs 1.12.0), by name.
AUTOWARE_GEARS = {
    "NONE": 0, "NEUTRAL": 1, "DRIVE": 2, **{f"DRIVE_{n}": n + 1 for n in range(2, 19)},
    "REVERSE": 20, "REVERSE_2": 21, "PARK": 22, "LOW": 23, "LOW_2": 24,
}  # fmt: skip


def _main(name: str) -> str:
    return name.split("_", maxsplit=1)[0] if name[-1].isdigit() else name


@pytest.mark.parametrize(("name", "code"), sorted(AUTOWARE_GEARS.items(), key=lambda x: x[1]))
def test_every_autoware_gear_command_is_its_main_gear(name: str, code: int) -> None:
    expected = Gear.NO_COMMAND if name == "NONE" else Gear[_main(name)]
    state = convert.gear_command(U.GearCommand(U.Time(1, 2), code))
    assert state.gear is expected
    assert state.stamp_ns == 1_000_000_002
    assert state.blinker == Blinker.NO_COMMAND  # the gear only


@pytest.mark.parametrize("gear", list(Gear))
def test_every_vigateway_gear_reports_as_autowares_code(gear: Gear) -> None:
    code = convert.GEAR_REPORT[gear]
    name = next(k for k, v in AUTOWARE_GEARS.items() if v == code)
    assert (Gear.NO_COMMAND if name == "NONE" else Gear[name]) is gear
    # And back: the report's code, commanded, is the same gear.
    assert convert.GEAR_COMMAND[code] is gear


@pytest.mark.parametrize("code", [25, 99, 255])
def test_a_gear_code_autoware_does_not_define_is_refused(code: int) -> None:
    with pytest.raises(convert.RefusedError) as info:
        convert.gear_command(U.GearCommand(U.Time(1, 0), code))
    assert info.value.code == "unknown_gear"


@pytest.mark.parametrize(
    ("turn", "hazard", "blinker"),
    [
        (0, 0, Blinker.NO_COMMAND),
        (1, 0, Blinker.OFF),
        (2, 0, Blinker.LEFT),
        (3, 0, Blinker.RIGHT),
        (0, 1, Blinker.OFF),  # hazards off, no turn command: the lights go off
        (2, 1, Blinker.LEFT),
        (3, 1, Blinker.RIGHT),
        (1, 1, Blinker.OFF),
        *[(turn, 2, Blinker.HAZARD) for turn in range(4)],  # hazards win
    ],
)
def test_turn_indicators_and_hazards_are_one_blinker(
    turn: int, hazard: int, blinker: Blinker
) -> None:
    assert convert.blinker(turn, hazard) is blinker


@pytest.mark.parametrize(
    ("turn", "hazard", "code"), [(4, 0, "unknown_turn_indicators"), (0, 3, "unknown_hazard_lights")]
)
def test_unknown_light_codes_are_refused(turn: int, hazard: int, code: str) -> None:
    with pytest.raises(convert.RefusedError) as info:
        convert.blinker(turn, hazard)
    assert info.value.code == code


@pytest.mark.parametrize("blinker", [b for b in Blinker if b is not Blinker.NO_COMMAND])
def test_every_reported_blinker_is_a_turn_and_a_hazard_report(blinker: Blinker) -> None:
    report = VehicleStateReport(blinker=blinker, gear=Gear.DRIVE, mode=ReportedMode.AUTONOMOUS)
    samples = {type(s).__name__: s for s in convert.state_reports(U, report, 5)}
    turn, hazard = samples["TurnIndicatorsReport"].report, samples["HazardLightsReport"].report
    assert hazard == (2 if blinker is Blinker.HAZARD else 1)
    assert turn == {Blinker.OFF: 1, Blinker.LEFT: 2, Blinker.RIGHT: 3, Blinker.HAZARD: 1}[blinker]
    # The report's codes, commanded back, are the same lights.
    assert convert.blinker(turn, hazard) is blinker
    assert samples["GearReport"].report == 2
    assert samples["ControlModeReport"].mode == 1


@pytest.mark.parametrize(
    ("mode", "code"),
    [
        (ReportedMode.AUTONOMOUS, 1),
        (ReportedMode.MANUAL, 4),
        (ReportedMode.DISENGAGED, 5),
        (ReportedMode.NOT_READY, 6),
    ],
)
def test_every_reported_mode_is_autowares(mode: ReportedMode, code: int) -> None:
    [sample] = [
        s
        for s in convert.state_reports(U, VehicleStateReport(mode=mode), 0)
        if type(s).__name__ == "ControlModeReport"
    ]
    assert sample.mode == code


def test_values_with_no_autoware_code_are_left_out() -> None:
    report = VehicleStateReport(gear=77, blinker=0, mode=9)
    assert convert.state_reports(U, report, 0) == []


@pytest.mark.parametrize(
    ("code", "mode"), [(0, Mode.NO_COMMAND), (1, Mode.AUTONOMOUS), (4, Mode.MANUAL)]
)
def test_the_control_mode_requests(code: int, mode: Mode) -> None:
    assert convert.mode_request(code) is mode


@pytest.mark.parametrize("code", [2, 3, 5, 255])
def test_control_modes_not_offered_are_refused(code: int) -> None:
    with pytest.raises(convert.RefusedError) as info:
        convert.mode_request(code)
    assert info.value.code == "unsupported_mode"


def test_engage() -> None:
    assert convert.engage(U.Engage(U.Time(), True)) is Mode.AUTONOMOUS
    assert convert.engage(U.Engage(U.Time(), False)) is Mode.MANUAL


def _control(**longitudinal: object) -> object:
    t = U.Time(10, 5)
    lon = {
        "velocity": 4.0,
        "acceleration": 1.5,
        "jerk": 0.5,
        "is_defined_acceleration": True,
        "is_defined_jerk": True,
    } | longitudinal
    return U.Control(t, t, U.Lateral(t, t, 0.1, 0.2, True), U.Longitudinal(t, t, **lon))


def test_a_universe_control_is_an_ackermann_command() -> None:
    cmd = convert.control(_control())
    assert cmd.stamp_ns == 10_000_000_005
    assert cmd.lateral.steering_tire_angle == pytest.approx(0.1)
    assert cmd.lateral.steering_tire_rotation_rate == pytest.approx(0.2)
    assert (cmd.longitudinal.speed, cmd.longitudinal.acceleration, cmd.longitudinal.jerk) == (
        4.0,
        1.5,
        0.5,
    )


def test_values_not_defined_are_zero() -> None:
    cmd = convert.control(_control(is_defined_acceleration=False, is_defined_jerk=False))
    assert (cmd.longitudinal.acceleration, cmd.longitudinal.jerk) == (0.0, 0.0)


def test_an_auto_control_is_an_ackermann_command() -> None:
    a = types_of("auto")
    t = a.Time(3, 0)
    msg = a.Control(t, a.Lateral(t, -0.3, 0.0), a.Longitudinal(t, 2.5, -1.0, 0.0))
    cmd = convert.control(msg)
    assert cmd.longitudinal.speed == 2.5
    assert cmd.longitudinal.acceleration == -1.0
    assert cmd.lateral.steering_tire_angle == pytest.approx(-0.3)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_fields_are_refused_by_name(bad: float) -> None:
    with pytest.raises(convert.RefusedError, match=r"longitudinal\.velocity") as info:
        convert.control(_control(velocity=bad))
    assert info.value.code == "not_finite"


def test_an_unstamped_control_is_refused() -> None:
    z = U.Time()
    with pytest.raises(convert.RefusedError) as info:
        convert.control(U.Control(z, z, U.Lateral(), U.Longitudinal()))
    assert info.value.code == "unstamped"


@pytest.mark.parametrize("ns", [0, 1, 10**9 - 1, 10**9, (2**31 - 1) * 10**9 + 999_999_999])
def test_stamps_both_ways(ns: int) -> None:
    assert convert.stamp_ns(convert.to_time(U, ns)) == ns


def test_stamps_past_the_type_are_clamped() -> None:
    t = convert.to_time(U, 2**63 - 1)
    assert (t.sec, t.nanosec) == (2**31 - 1, (2**63 - 1) % 10**9)
    assert convert.to_time(U, -5) == U.Time(0, 0)


@pytest.mark.parametrize("nanosec", [10**9, 2**32 - 1])
def test_a_stamp_with_a_second_or_more_of_nanoseconds_is_refused(nanosec: int) -> None:
    with pytest.raises(convert.RefusedError) as info:
        convert.gear_command(U.GearCommand(U.Time(1, nanosec), 2))
    assert info.value.code == "bad_stamp"


@pytest.mark.parametrize("auto", [False, True])
def test_odometry_reports(auto: bool) -> None:
    ty = types_of("auto" if auto else "universe")
    odometry = VehicleOdometry(5, 3.5, 0.25, -0.125)
    samples = convert.odometry_reports(ty, odometry, 2_000_000_001, auto=auto)
    names = [type(s).__name__ for s in samples]
    assert names == ["VelocityReport", "SteeringReport"] + (["VehicleOdometry"] if auto else [])
    velocity, steering = samples[:2]
    assert velocity.longitudinal_velocity == 3.5
    assert velocity.header == ty.Header(ty.Time(2, 1), "base_link")
    assert steering.steering_tire_angle == 0.25
    for sample in samples:  # every one serializes
        assert sample.serialize()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e300, -3.5e38])
@pytest.mark.parametrize("field", ["velocity_mps", "front_wheel_angle_rad", "rear_wheel_angle_rad"])
def test_an_odometry_that_is_no_number_or_past_float32_is_not_published(
    bad: float, field: str
) -> None:
    """Not a speed of 0, and not an exception in the gateway's report path."""
    odometry = VehicleOdometry(**{"stamp_ns": 1, field: bad})
    with pytest.raises(convert.RefusedError, match=field) as info:
        convert.odometry_reports(types_of("auto"), odometry, 1, auto=True)
    assert info.value.code == ("not_finite" if not math.isfinite(bad) else "out_of_range")


def test_the_link_counts_an_odometry_it_does_not_publish() -> None:
    counts: Counter[str] = Counter()
    link = Ros2Link(
        parse_config("[ros2]\nenabled = true\n").ros2,
        admit=lambda _m, _t: None,
        set_emergency=lambda _on: None,
        clock=lambda: 0,
        realtime_stamps=False,
        counts=counts,
    )
    link.publish_report({"type": "vehicle_odometry", "stamp_ns": 1, "velocity_mps": math.nan})
    assert counts["ros2_unpublished_not_finite"] == 1


@pytest.mark.parametrize(("code", "sent"), [(300, 0), (-1, 0), (255, 255), (2, 2)])
def test_autos_state_report_never_wraps_a_code(code: int, sent: int) -> None:
    a = types_of("auto")
    report = convert.vehicle_state_report(a, VehicleStateReport(gear=code, fuel=900), 0)
    assert report.gear == sent
    assert report.fuel == 255
    assert report.serialize()
