"""High-frequency content in commands and reports (the original's unimplemented behaviour 5)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import pytest

from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    LongitudinalCommand,
    VehicleControlCommand,
    VehicleOdometry,
)
from vigateway.safety import (
    HighFrequencyDetector,
    SafetyStateMachine,
    StateMachineConfig,
    StateMachineReport,
)

R = StateMachineReport
T0 = 1_000_000_000
MS = 1_000_000


def alternating(amplitude: float, bias: float = 0.0, n: int = 20) -> Iterator[tuple[int, float]]:
    """Samples at 100 Hz alternating bias +/- amplitude."""
    for i in range(n):
        yield T0 + i * 10 * MS, bias + (amplitude if i % 2 == 0 else -amplitude)


def ramp(end: float, duration_s: float = 2.0) -> Iterator[tuple[int, float]]:
    """Samples at 100 Hz from 0 to ``end`` over ``duration_s``, then holding ``end`` for 1 s."""
    n = round(duration_s * 100)
    for i in range(n + 100):
        yield T0 + i * 10 * MS, end * min(i, n) / n


def vcc_accel(stamp: int, x: float) -> VehicleControlCommand:
    return VehicleControlCommand(stamp_ns=stamp, long_accel_mps2=x)


def vcc_steer(stamp: int, x: float) -> VehicleControlCommand:
    return VehicleControlCommand(stamp_ns=stamp, front_wheel_angle_rad=x)


def ack_accel(stamp: int, x: float) -> AckermannControlCommand:
    return AckermannControlCommand(
        stamp_ns=stamp, longitudinal=LongitudinalCommand(speed=5.0, acceleration=x)
    )


def ack_steer(stamp: int, x: float) -> AckermannControlCommand:
    return AckermannControlCommand(
        stamp_ns=stamp, lateral=AckermannLateralCommand(steering_tire_angle=x)
    )


Maker = Callable[[int, float], VehicleControlCommand | AckermannControlCommand]
COMMANDS: list[tuple[Maker, R, float, float]] = [
    # (command maker, expected report, alternating amplitude, ramp end)
    (vcc_accel, R.HIGH_FREQUENCY_ACCELERATION_COMMAND, 2.0, 2.0),
    (ack_accel, R.HIGH_FREQUENCY_ACCELERATION_COMMAND, 2.0, 2.0),
    (vcc_steer, R.HIGH_FREQUENCY_STEER_COMMAND, 0.2, 0.3),
    (ack_steer, R.HIGH_FREQUENCY_STEER_COMMAND, 0.2, 0.3),
]


@pytest.mark.parametrize(("make", "report", "amplitude", "_end"), COMMANDS)
def test_alternating_command_flagged_within_20_samples(
    make: Maker, report: R, amplitude: float, _end: float
) -> None:
    sm = SafetyStateMachine()
    flagged_at = None
    for i, (stamp, x) in enumerate(alternating(amplitude)):
        sm.compute_safe_commands(make(stamp, x))
        if report in sm.reports():
            flagged_at = i + 1
            break
    assert flagged_at is not None
    assert flagged_at <= 20


@pytest.mark.parametrize(("make", "report", "_amplitude", "end"), COMMANDS)
def test_smooth_ramp_command_never_flagged(
    make: Maker, report: R, _amplitude: float, end: float
) -> None:
    sm = SafetyStateMachine()
    for stamp, x in ramp(end):
        sm.compute_safe_commands(make(stamp, x))
        assert report not in sm.reports()


REPORTS: list[tuple[str, R, float, float, float]] = [
    # (odometry field, expected report, alternating amplitude, bias, ramp end)
    ("velocity_mps", R.HIGH_FREQUENCY_VELOCITY_REPORT, 2.0, 10.0, 2.0),
    ("front_wheel_angle_rad", R.HIGH_FREQUENCY_STEER_REPORT, 0.2, 0.0, 0.3),
]


@pytest.mark.parametrize(("field", "report", "amplitude", "bias", "_end"), REPORTS)
def test_alternating_report_flagged_within_20_samples(
    field: str, report: R, amplitude: float, bias: float, _end: float
) -> None:
    sm = SafetyStateMachine()
    seen = []
    for stamp, x in alternating(amplitude, bias):
        sm.update(VehicleOdometry(stamp_ns=stamp, **{field: x}), None)  # type: ignore[arg-type]
        seen.append(report in sm.reports())
    assert any(seen)


@pytest.mark.parametrize(("field", "report", "_amplitude", "_bias", "end"), REPORTS)
def test_smooth_ramp_report_never_flagged(
    field: str, report: R, _amplitude: float, _bias: float, end: float
) -> None:
    sm = SafetyStateMachine()
    for stamp, x in ramp(end):
        sm.update(VehicleOdometry(stamp_ns=stamp, **{field: x}), None)  # type: ignore[arg-type]
        assert report not in sm.reports()


def test_realistic_drive_is_never_flagged() -> None:
    """A 0 -> 30 m/s acceleration at 3 m/s^2 with 0.1 m/s sensor noise and gentle steering."""
    sm = SafetyStateMachine()
    for i in range(1000):
        t = i / 100
        noise = 0.1 if i % 2 else -0.1
        sm.update(
            VehicleOdometry(
                stamp_ns=T0 + i * 10 * MS,
                velocity_mps=3.0 * t + noise,
                front_wheel_angle_rad=0.1 * math.sin(2 * math.pi * 0.2 * t),
            ),
            None,
        )
        assert sm.reports() == ()


def test_flag_clears_when_the_oscillation_stops() -> None:
    sm = SafetyStateMachine()
    for stamp, x in alternating(2.0, n=40):
        sm.compute_safe_commands(vcc_accel(stamp, x))
    assert R.HIGH_FREQUENCY_ACCELERATION_COMMAND in sm.reports()
    last = T0 + 400 * MS
    for i in range(1, 60):
        sm.compute_safe_commands(vcc_accel(last + i * 10 * MS, 0.0))
    assert sm.reports() == ()


def test_finding_carries_the_rms() -> None:
    sm = SafetyStateMachine()
    for stamp, x in alternating(2.0):
        sm.compute_safe_commands(vcc_accel(stamp, x))
    (finding,) = [f for f in sm.findings() if f.report is R.HIGH_FREQUENCY_ACCELERATION_COMMAND]
    assert finding.field == "acceleration"
    assert isinstance(finding.applied, float)
    assert finding.applied > StateMachineConfig().hf_accel_command_rms_mps2


def test_unstamped_commands_are_never_flagged() -> None:
    sm = SafetyStateMachine()
    for _, x in alternating(2.0, n=50):
        sm.compute_safe_commands(vcc_accel(0, x))
        assert sm.reports() == ()


# --- the detector itself -------------------------------------------------------------------


def test_detector_ignores_bad_samples() -> None:
    det = HighFrequencyDetector(cutoff_hz=5.0, window_ms=250, rms_threshold=1.0)
    assert det.update(math.nan, T0) is False
    flagged = False
    for stamp, x in alternating(2.0):
        flagged = det.update(x, stamp)
    assert flagged
    assert det.flagged
    # Not finite, or not later: no change either way.
    assert det.update(math.inf, T0 + 10_000 * MS) is True
    assert det.update(0.0, T0) is True
    det.reset()
    assert det.flagged is False
    assert det.mean_square() == 0.0


def test_detector_gap_counts_one_window_at_most() -> None:
    det = HighFrequencyDetector(cutoff_hz=5.0, window_ms=250, rms_threshold=1.0)
    det.update(0.0, T0)
    # A step after a long silence: the low-pass has caught up, nothing to flag.
    assert det.update(3.0, T0 + 60_000 * MS) is False


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"cutoff_hz": 0.0, "window_ms": 250, "rms_threshold": 1.0}, "cutoff_hz"),
        ({"cutoff_hz": 5.0, "window_ms": -1, "rms_threshold": 1.0}, "window_ms"),
        ({"cutoff_hz": 5.0, "window_ms": 250, "rms_threshold": math.nan}, "rms_threshold"),
    ],
)
def test_detector_rejects_bad_parameters(kwargs: dict[str, float], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        HighFrequencyDetector(**kwargs)
