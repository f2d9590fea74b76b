"""Hypothesis strategies for the safety core's inputs, and the limits every output keeps."""

from __future__ import annotations

import math
from dataclasses import dataclass

from hypothesis import strategies as st

from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    HighLevelControlCommand,
    LongitudinalCommand,
    RawControlCommand,
    VehicleControlCommand,
    VehicleOdometry,
    VehicleStateCommand,
    VehicleStateReport,
)
from vigateway.safety import (
    Limits,
    StateMachineConfig,
)

CFG = StateMachineConfig()
MS = 1_000_000

# Any float, with the awkward ones made likely.
floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, -0.0, 0.0, 1e308, -1e308, 5e-324]),
)
ints = st.one_of(st.integers(), st.integers(-3, 20))
# Stamps over the whole range: a wire or a caller may hand in any int.
stamps = st.one_of(
    st.integers(0, 10**12),
    st.integers(),
    st.sampled_from([0, -1, 2**63 - 1, 2**64, 10**400, -(10**400)]),
)

vcc = st.builds(VehicleControlCommand, stamps, floats, floats, floats, floats)
ackermann = st.builds(
    AckermannControlCommand,
    stamps,
    st.builds(AckermannLateralCommand, stamps, floats, floats),
    st.builds(LongitudinalCommand, stamps, floats, floats, floats),
)
raw = st.builds(RawControlCommand, stamps, ints, ints, ints, ints)
high_level = st.builds(HighLevelControlCommand, stamps, floats, floats)
controls = st.one_of(vcc, ackermann, raw, high_level)
states = st.builds(
    VehicleStateCommand, stamps, ints, ints, ints, ints, ints, st.booleans(), st.booleans()
)
reports = st.builds(
    VehicleStateReport, stamps, ints, ints, ints, ints, ints, ints, st.booleans(), st.booleans()
)
odometry = st.builds(VehicleOdometry, stamps, floats, floats, floats)


@dataclass
class Command:
    control: object
    state: VehicleStateCommand | None


@dataclass
class Report:
    odometry: VehicleOdometry | None
    state: VehicleStateReport | None


steps = st.lists(
    st.one_of(
        st.builds(Command, controls, st.none() | states),
        st.builds(Report, st.none() | odometry, st.none() | reports),
    ),
    max_size=40,
)


def within(lim: Limits, value: float) -> bool:
    return math.isfinite(value) and lim.min <= value <= lim.max


def check_control(out: object) -> None:
    match out:
        case VehicleControlCommand():
            assert within(CFG.accel_limits, out.long_accel_mps2)
            assert within(CFG.speed_limits, out.velocity_mps)
            assert within(CFG.front_wheel_limits, out.front_wheel_angle_rad)
            assert within(CFG.rear_wheel_limits, out.rear_wheel_angle_rad)
        case AckermannControlCommand():
            assert within(CFG.front_wheel_limits, out.lateral.steering_tire_angle)
            assert within(CFG.steer_rate_limits, out.lateral.steering_tire_rotation_rate)
            assert within(CFG.speed_limits, out.longitudinal.speed)
            assert within(CFG.accel_limits, out.longitudinal.acceleration)
            assert within(CFG.jerk_limits, out.longitudinal.jerk)
        case RawControlCommand():
            for name, lim in (
                ("throttle", CFG.raw_throttle_limits),
                ("brake", CFG.raw_brake_limits),
                ("front_steer", CFG.raw_steer_limits),
                ("rear_steer", CFG.raw_steer_limits),
            ):
                value = getattr(out, name)
                assert type(value) is int
                assert within(lim, value)
        case HighLevelControlCommand():
            assert within(CFG.speed_limits, out.velocity_mps)
            assert within(CFG.curvature_limits, out.curvature)
        case _:
            raise AssertionError(out)
