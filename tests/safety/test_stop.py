"""The smooth stop: jerk and decel limits hold, it reaches standstill, then holds the brake."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vigateway.messages import Blinker
from vigateway.safety import SmoothStop, StopConfig, StopPhase, plan_smooth_stop

MS = 1_000_000
T0 = 5_000 * MS
CFG = StopConfig(decel_mps2=2.0, jerk_mps3=1.5, hold_accel_mps2=1.0)


def plan(v: float, a: float = 0.0, steer: float = 0.1, cfg: StopConfig = CFG) -> SmoothStop:
    return plan_smooth_stop(
        cfg, velocity_mps=v, accel_mps2=a, front_wheel_angle_rad=steer, start_ns=T0
    )


def sample(stop: SmoothStop, step_ms: int = 10) -> list[tuple[float, float, StopPhase]]:
    """(velocity, accel, phase) every step from the start until one second into the hold."""
    end = T0 + round((stop.duration_s + 1.0) * 1000) * MS
    return [
        (c.velocity_mps, c.accel_mps2, c.phase)
        for c in (stop.at(t) for t in range(T0, end, step_ms * MS))
    ]


def test_from_speed_ramps_holds_and_eases_out() -> None:
    stop = plan(20.0)
    # Ramp in 2/1.5 s, hold, ramp out 2/1.5 s: s0 = d*t2 + d^2/j  ->  t2 = (20 - 8/3) / 2.
    assert stop.duration_s == pytest.approx(4 / 1.5 + (20 - 4 / 1.5) / 2)
    start = stop.at(T0)
    assert (start.velocity_mps, start.accel_mps2, start.phase) == (
        20.0,
        0.0,
        StopPhase.DECELERATING,
    )
    assert start.blinker is Blinker.HAZARD
    mid = stop.at(T0 + 4000 * MS)
    assert mid.accel_mps2 == pytest.approx(-2.0)
    assert mid.jerk_mps3 == 0.0
    end = stop.at(T0 + math.floor(stop.duration_s * 1e9) - 1000)
    assert end.phase is StopPhase.DECELERATING
    assert end.velocity_mps == pytest.approx(0.0, abs=1e-6)
    assert end.accel_mps2 == pytest.approx(0.0, abs=1e-5)
    hold = stop.at(T0 + 60_000 * MS)
    assert (hold.phase, hold.velocity_mps, hold.accel_mps2) == (StopPhase.HOLDING, 0.0, -1.0)
    assert hold.front_wheel_angle_rad == 0.1


def test_slow_start_uses_a_lower_peak() -> None:
    stop = plan(1.0)
    peak = math.sqrt(1.5 * 1.0)
    assert len(stop.segments) == 2
    assert min(a for _, a, _ in sample(stop)) == pytest.approx(-peak, abs=0.02)


def test_hard_braking_eases_off_and_stops() -> None:
    stop = plan(0.5, a=-3.0)
    values = sample(stop)
    assert values[0][1] == -3.0
    assert values[-1][2] is StopPhase.HOLDING
    accels = [a for _, a, p in values if p is StopPhase.DECELERATING]
    assert all(b >= a for a, b in itertools.pairwise(accels))


def test_braking_harder_than_decel_at_speed_eases_to_decel() -> None:
    stop = plan(30.0, a=-3.0)
    assert stop.at(T0 + round(1000 / 1.5 * 1.0) * MS).accel_mps2 == pytest.approx(-2.0, abs=1e-3)
    assert sample(stop)[-1][2] is StopPhase.HOLDING


def test_reverse_is_mirrored() -> None:
    fwd, rev = plan(8.0, a=0.5), plan(-8.0, a=-0.5)
    for t in range(T0, T0 + 8000 * MS, 250 * MS):
        f, r = fwd.at(t), rev.at(t)
        assert r.velocity_mps == pytest.approx(-f.velocity_mps)
        assert r.accel_mps2 == pytest.approx(-f.accel_mps2)
    assert rev.at(T0 + 60_000 * MS).accel_mps2 == 1.0  # the brake holds against reverse motion


def test_times_before_the_start_count_as_the_start() -> None:
    stop = plan(5.0)
    assert stop.at(0) == stop.at(T0)


@pytest.mark.parametrize(
    ("v", "a", "steer", "hold_accel", "held_steer"),
    [
        (0.0, 0.0, 0.2, -1.0, 0.2),
        (0.0, -2.0, 0.0, 1.0, 0.0),  # about to move backwards: hold against that
        (math.nan, 0.0, 0.0, -1.0, 0.0),
        (math.inf, math.nan, math.nan, -1.0, 0.0),
    ],
)
def test_standstill_or_unknown_speed_holds_at_once(
    v: float, a: float, steer: float, hold_accel: float, held_steer: float
) -> None:
    stop = plan(v, a=a, steer=steer)
    cmd = stop.at(T0)
    assert cmd.phase is StopPhase.HOLDING
    assert cmd.accel_mps2 == hold_accel
    assert cmd.front_wheel_angle_rad == held_steer
    assert stop.duration_s == 0.0


@pytest.mark.parametrize("field", ["decel_mps2", "jerk_mps3", "hold_accel_mps2"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan])
def test_config_rejects_bad_values(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        StopConfig(**{field: value})  # type: ignore[arg-type]


@given(
    v=st.floats(-60, 60, allow_nan=False),
    a=st.floats(-8, 8, allow_nan=False),
    decel=st.floats(0.5, 6),
    jerk=st.floats(0.5, 10),
)
def test_profile_invariants(v: float, a: float, decel: float, jerk: float) -> None:
    """For any start: speed only shrinks towards zero (never changes sign), the deceleration
    never exceeds max(decel, the starting braking), the jerk stays within its limit, and the
    stop ends in the hold."""
    cfg = StopConfig(decel_mps2=decel, jerk_mps3=jerk)
    stop = plan(v, a=a, cfg=cfg)
    direction = 1.0 if v >= 0 else -1.0
    limit = max(decel, -direction * a) + 1e-9
    prev_a = None
    for velocity, accel, phase in sample(stop, step_ms=50):
        assert math.isfinite(velocity)
        assert math.isfinite(accel)
        if phase is StopPhase.DECELERATING:
            assert direction * velocity >= 0
            assert direction * velocity <= abs(v) + a * a / (2 * jerk) + 1e-9
            assert -direction * accel <= limit
            if prev_a is not None:
                assert abs(accel - prev_a) <= jerk * 0.05 + 1e-9
            prev_a = accel
        else:
            assert velocity == 0.0
    assert stop.at(T0 + round((stop.duration_s + 0.01) * 1000) * MS + MS).phase is StopPhase.HOLDING
