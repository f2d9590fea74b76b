"""The plausibility monitor: its findings, the times they take, and never a false one.

The anchors' numbers as literals: tier4 pacmod_interface's diag publisher calls a commanded vs
measured acceleration beyond 1.0 m/s^2 for 1 s, only above 1.39 m/s, an error.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vigateway.safety.plausibility import (
    Implausible,
    Observed,
    PlausibilityConfig,
    PlausibilityMonitor,
)

MS = 1_000_000
CYCLE = 20 * MS
A = Implausible


def test_the_defaults_are_the_anchors() -> None:
    c = PlausibilityConfig()
    assert (c.accel_error_mps2, c.accel_ms, c.min_speed_mps) == (1.0, 1000, 1.39)
    assert (c.speed_mismatch_mps, c.speed_mismatch_ms) == (1.0, 500)


def test_two_speeds_that_disagree_are_a_speed_mismatch_engaged_or_not() -> None:
    for engaged in (True, False):
        found = _run(
            PlausibilityMonitor(PlausibilityConfig()), 30, engaged=engaged, speed=5.0, wheels=6.01
        )
        assert _first(found, A.SPEED_MISMATCH) == 25  # 500 ms at 20 ms a cycle
        assert found[-1] == {A.SPEED_MISMATCH}


def test_speeds_within_the_margin_or_without_a_second_source_are_no_mismatch() -> None:
    monitor = PlausibilityMonitor(PlausibilityConfig())
    assert not any(_run(monitor, 100, speed=5.0, wheels=6.0))  # 1.0 apart exactly: open margin
    assert not any(_run(monitor, 100, speed=5.0, wheels=None))  # no wheel speeds (or radius)
    assert not any(_run(monitor, 100, speed=None, wheels=6.0, accel=None))  # no speed yet
    # A speed without sign (as some kits report it) against wheels turning backwards: alike.
    assert not any(_run(monitor, 100, speed=5.0, wheels=-5.2, engaged=False))
    assert not any(_run(monitor, 100, speed=-5.0, wheels=5.2, engaged=False))


def test_a_mismatch_that_breaks_starts_again() -> None:
    monitor = PlausibilityMonitor(PlausibilityConfig())
    assert not any(_run(monitor, 20, speed=5.0, wheels=7.0))
    assert not any(_run(monitor, 1, start=20 * CYCLE, speed=5.0, wheels=5.0))
    found = _run(monitor, 30, start=21 * CYCLE, speed=5.0, wheels=7.0)
    assert _first(found, A.SPEED_MISMATCH) == 25


@pytest.mark.parametrize("name", PlausibilityConfig.__slots__)
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_every_threshold_is_finite_and_above_zero(name: str, bad: float) -> None:
    with pytest.raises(ValueError, match=name):
        PlausibilityConfig(**{name: bad})


def _seen(
    *,
    asked: float = 0.0,
    speed: float | None = 5.0,
    at: int = 0,
    accel: float | None = 0.0,
    steer_asked: float = 0.0,
    steer: float | None = None,
    target: float | None = None,
    wheels: float | None = None,
) -> Observed:
    report = at if speed is not None else None
    return Observed(asked, target, steer_asked, speed, report, accel, steer, wheels)


def _run(
    monitor: PlausibilityMonitor,
    cycles: int,
    *,
    start: int = 0,
    engaged: bool = True,
    **values: float | None,
) -> list[frozenset[Implausible]]:
    out = []
    for i in range(cycles):
        now = start + i * CYCLE
        out.append(monitor.step(now, _seen(at=now, **values), engaged=engaged))  # type: ignore[arg-type]
    return out


def _first(found: list[frozenset[Implausible]], what: Implausible) -> int | None:
    return next((i for i, f in enumerate(found) if what in f), None)


def test_an_acceleration_not_achieved_is_found_after_its_second() -> None:
    found = _run(PlausibilityMonitor(PlausibilityConfig()), 60, asked=1.5, accel=0.4)
    assert _first(found, A.ACTUATOR_UNRESPONSIVE) == 50  # 1000 ms at 20 ms a cycle
    assert A.BRAKE_UNRESPONSIVE not in found[-1]


def test_within_the_margin_nothing_is_found() -> None:
    found = _run(PlausibilityMonitor(PlausibilityConfig()), 200, asked=1.5, accel=0.5)
    assert not any(found)  # 1.0 short exactly: not beyond the margin


def test_below_the_anchor_speed_only_the_start_is_watched() -> None:
    found = _run(PlausibilityMonitor(PlausibilityConfig()), 200, asked=1.5, accel=0.0, speed=1.0)
    assert not any(found)  # moving (above standstill), below 1.39 m/s


def test_asked_to_move_off_and_not_moving_is_found_after_two_seconds() -> None:
    found = _run(PlausibilityMonitor(PlausibilityConfig()), 120, asked=1.0, accel=0.0, speed=0.0)
    assert _first(found, A.ACTUATOR_UNRESPONSIVE) == 100
    held = _run(PlausibilityMonitor(PlausibilityConfig()), 200, asked=-1.0, accel=0.0, speed=0.0)
    assert not any(held)  # the brake held at standstill is no start


def test_at_its_target_speed_a_vehicle_holds_it_as_asked() -> None:
    """A target speed with its acceleration: at the target, an acceleration not achieved is no
    finding; short of it by more than the margin, it is."""
    at_target = _run(PlausibilityMonitor(PlausibilityConfig()), 200, asked=1.5, target=5.4)
    assert not any(at_target)
    short = _run(PlausibilityMonitor(PlausibilityConfig()), 60, asked=1.5, target=5.6)
    assert _first(short, A.ACTUATOR_UNRESPONSIVE) == 50
    slowing_done = _run(PlausibilityMonitor(PlausibilityConfig()), 200, asked=-2.0, target=4.6)
    assert not any(slowing_done)
    slowing = _run(PlausibilityMonitor(PlausibilityConfig()), 60, asked=-2.0, target=4.4)
    assert _first(slowing, A.BRAKE_UNRESPONSIVE) == 50
    parked = _run(PlausibilityMonitor(PlausibilityConfig()), 200, asked=1.0, speed=0.0, target=0.4)
    assert not any(parked)  # a target at standstill asks nobody to move off
    off = _run(PlausibilityMonitor(PlausibilityConfig()), 101, asked=1.0, speed=0.0, target=0.6)
    assert _first(off, A.ACTUATOR_UNRESPONSIVE) == 100
    backwards = _run(
        PlausibilityMonitor(PlausibilityConfig()), 60, asked=-1.5, speed=-3.0, target=-3.6
    )
    assert _first(backwards, A.ACTUATOR_UNRESPONSIVE) == 50
    held = _run(PlausibilityMonitor(PlausibilityConfig()), 200, asked=-1.5, speed=-3.0, target=-3.4)
    assert not any(held)


def test_a_deceleration_not_achieved_is_brake_unresponsive() -> None:
    found = _run(PlausibilityMonitor(PlausibilityConfig()), 60, asked=-2.5, accel=-0.5)
    assert _first(found, A.BRAKE_UNRESPONSIVE) == 50
    assert A.ACTUATOR_UNRESPONSIVE not in found[-1]


def test_in_reverse_the_directions_turn_round() -> None:
    # Backwards at 3 m/s, asked to speed up backwards (-1.5) and not doing so.
    found = _run(PlausibilityMonitor(PlausibilityConfig()), 60, asked=-1.5, accel=0.0, speed=-3.0)
    assert A.ACTUATOR_UNRESPONSIVE in found[-1]
    # Backwards, asked to slow down (+2) and not slowing.
    found = _run(PlausibilityMonitor(PlausibilityConfig()), 60, asked=2.0, accel=0.0, speed=-3.0)
    assert A.BRAKE_UNRESPONSIVE in found[-1]


def test_a_steering_that_stays_away_is_found_and_one_that_follows_is_not() -> None:
    away = _run(PlausibilityMonitor(PlausibilityConfig()), 60, steer_asked=0.3, steer=0.15)
    assert _first(away, A.STEERING_UNRESPONSIVE) == 50
    near = _run(PlausibilityMonitor(PlausibilityConfig()), 200, steer_asked=0.3, steer=0.2)
    assert not any(near)
    unknown = _run(PlausibilityMonitor(PlausibilityConfig()), 200, steer_asked=0.3, steer=None)
    assert not any(unknown)  # a vehicle that reports no angle is not judged on it


def test_a_condition_that_breaks_starts_again() -> None:
    monitor = PlausibilityMonitor(PlausibilityConfig())
    _run(monitor, 40, asked=1.5, accel=0.0)
    _run(monitor, 1, start=40 * CYCLE, asked=1.5, accel=1.5)  # it followed once
    found = _run(monitor, 45, start=41 * CYCLE, asked=1.5, accel=0.0)
    assert not any(found)  # 45 cycles since: under the second again


def test_nothing_is_watched_while_not_engaged() -> None:
    monitor = PlausibilityMonitor(PlausibilityConfig())
    assert not any(_run(monitor, 200, engaged=False, asked=1.5, accel=0.0, speed=0.0))
    assert not any(_run(monitor, 200, asked=1.5, accel=None, speed=None))  # no report yet
    # Engaged again: the time starts from then, not from the first condition.
    found = _run(monitor, 60, start=400 * CYCLE, asked=1.5, accel=0.0)
    assert _first(found, A.ACTUATOR_UNRESPONSIVE) == 50


def test_without_a_measured_acceleration_only_the_start_and_steering_are_watched() -> None:
    assert not any(_run(PlausibilityMonitor(PlausibilityConfig()), 200, asked=1.5, accel=None))


def test_a_speed_that_jumps_beyond_physics_is_an_implausible_report() -> None:
    monitor = PlausibilityMonitor(PlausibilityConfig())
    assert monitor.step(0, _seen(speed=5.0, at=0), engaged=False) == frozenset()
    assert monitor.step(50 * MS, _seen(speed=9.0, at=50 * MS), engaged=False) == frozenset()
    # 100 ms after the reference: (9 - 5) / 0.1 = 40 m/s^2, beyond 15.
    jumped = monitor.step(100 * MS, _seen(speed=9.0, at=100 * MS), engaged=False)
    assert jumped == {A.IMPLAUSIBLE_REPORT}
    # It lasts until the next window says otherwise.
    assert A.IMPLAUSIBLE_REPORT in monitor.step(
        150 * MS, _seen(speed=9.0, at=150 * MS), engaged=False
    )
    assert monitor.step(200 * MS, _seen(speed=9.0, at=200 * MS), engaged=False) == frozenset()


def test_a_hard_but_physical_stop_is_no_jump() -> None:
    monitor = PlausibilityMonitor(PlausibilityConfig())
    for i in range(20):  # 10 m/s^2 of braking, from 10 m/s
        now = i * 20 * MS
        speed = max(0.0, 10.0 - 10.0 * i * 0.02)
        assert (
            monitor.step(now, _seen(speed=speed, at=now, accel=None), engaged=False) == frozenset()
        )
    assert monitor.step(5 * MS, _seen(speed=None), engaged=False) == frozenset()  # no report


@settings(max_examples=200, deadline=None)
@given(
    segments=st.lists(
        st.tuples(st.floats(-3.0, 3.0), st.floats(-0.5, 0.5), st.integers(1, 100)),
        min_size=1,
        max_size=20,
    ),
    tau_s=st.floats(0.01, 0.3),
)
def test_a_vehicle_that_follows_within_its_lag_never_trips_it(
    segments: list[tuple[float, float, int]], tau_s: float
) -> None:
    """The invariant: acceleration and steering that follow what is asked through a first-order
    lag of up to 0.3 s (the simulated actuator's is 0.15 s) raise no finding, whatever is asked
    and for however long: a step of 6 m/s^2 is within the margin after 0.3 ln 6 = 0.54 s."""
    monitor = PlausibilityMonitor(PlausibilityConfig())
    speed, accel, steer, now = 5.0, 0.0, 0.0, 0
    alpha = 1 - math.exp(-0.02 / tau_s)
    for asked, steer_asked, cycles in segments:
        for _ in range(cycles):
            now += CYCLE
            accel += alpha * (asked - accel)
            steer += alpha * (steer_asked - steer)
            speed = min(max(2.0, speed + accel * 0.02), 30.0)  # stays above the anchor speed
            seen = Observed(asked, None, steer_asked, speed, now, accel, steer)
            assert monitor.step(now, seen, engaged=True) - {A.IMPLAUSIBLE_REPORT} == frozenset()


@settings(max_examples=100, deadline=None)
@given(asked=st.floats(1.1, 4.0), speed=st.floats(1.39, 40.0))
def test_a_vehicle_that_ignores_commands_always_trips_it_within_its_second(
    asked: float, speed: float
) -> None:
    """The invariant: asked to accelerate by more than the margin and achieving nothing, the
    finding comes at the duration exactly (50 cycles of 20 ms), whatever the speed."""
    found = _run(PlausibilityMonitor(PlausibilityConfig()), 51, asked=asked, accel=0.0, speed=speed)
    assert _first(found, A.ACTUATOR_UNRESPONSIVE) == 50


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        # Asked nothing, and slowing or speeding up: neither is an unresponsive actuator.
        ({"asked": 0.0, "accel": -1.5}, frozenset()),
        ({"asked": 0.0, "accel": 1.5}, frozenset()),
        # A small acceleration asked, and a deceleration instead: short by 1.3.
        ({"asked": 0.5, "accel": -0.8}, {A.ACTUATOR_UNRESPONSIVE}),
        # Speeding up past what was asked is no brake that fails.
        ({"asked": 0.5, "accel": 2.0}, frozenset()),
        # The margins are open: exactly at them, nothing.
        ({"asked": 1.5, "accel": 0.0, "target": 5.5}, frozenset()),
        ({"asked": -2.0, "accel": 0.0, "target": 4.5}, frozenset()),
        ({"asked": -2.0, "accel": -1.0}, frozenset()),
        ({"steer_asked": 0.1, "steer": 0.0}, frozenset()),
    ],
)
def test_the_conditions_at_their_edges(values: dict[str, float], expected: frozenset[str]) -> None:
    found = _run(PlausibilityMonitor(PlausibilityConfig()), 60, **values)
    assert found[-1] == expected


def test_the_start_at_its_edges() -> None:
    def start(**values: float) -> frozenset[Implausible]:
        return _run(PlausibilityMonitor(PlausibilityConfig()), 101, speed=0.0, **values)[-1]

    assert start(asked=0.5) == {A.ACTUATOR_UNRESPONSIVE}  # at least start_accel_mps2
    assert start(asked=0.5, target=0.5) == frozenset()  # a target at the margin: not leaving
    moving_slowly = _run(PlausibilityMonitor(PlausibilityConfig()), 101, speed=0.1, asked=1.0)
    assert moving_slowly[-1] == frozenset()  # 0.1 m/s is no standstill


def test_the_jump_at_its_edges() -> None:
    def jumped(delta: float, elapsed_ns: int) -> bool:
        monitor = PlausibilityMonitor(PlausibilityConfig())
        monitor.step(0, _seen(speed=5.0, at=0), engaged=False)
        now = elapsed_ns
        return A.IMPLAUSIBLE_REPORT in monitor.step(
            now, _seen(speed=5.0 + delta, at=now), engaged=False
        )

    assert not jumped(1.875, 125 * MS)  # exactly 15 m/s^2: not beyond
    assert not jumped(1.4999999999, 100 * MS)  # just under it, over a window of exactly 0.1 s
    assert jumped(1.5000001, 100 * MS)


def test_a_speed_with_no_report_time_is_not_judged() -> None:
    monitor = PlausibilityMonitor(PlausibilityConfig())
    seen = Observed(0.0, None, 0.0, None, 5, 0.0, None)  # a speed, but when is unknown
    assert monitor.step(0, seen, engaged=False) == frozenset()
    assert (
        monitor.step(10**9, Observed(0.0, None, 0.0, 99.0, None, 0.0, None), engaged=False)
        == frozenset()
    )


def test_forwards_slowly_is_forwards() -> None:
    """With a lower anchor speed, 0.8 m/s forwards is judged forwards."""
    monitor = PlausibilityMonitor(PlausibilityConfig(min_speed_mps=0.5))
    found = _run(monitor, 60, asked=1.5, accel=0.0, speed=0.8)
    assert found[-1] == {A.ACTUATOR_UNRESPONSIVE}
