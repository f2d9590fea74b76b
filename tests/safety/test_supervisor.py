"""The supervisor: phases, the safe stop, critical conditions and the resume rule."""

from __future__ import annotations

import pytest

from vigateway.safety import StopConfig
from vigateway.safety.supervisor import (
    COMFORTABLE_STOP,
    DEFAULT_CAUSES,
    EMERGENCY_STOP,
    Motion,
    Phase,
    StopProfile,
    StopReason,
    Supervisor,
    SupervisorConfig,
)

MS = 1_000_000
T0 = 1_000 * MS
MOVING = Motion(velocity_mps=10.0, accel_mps2=0.5, steer_rad=0.05)
STILL = Motion()


def tick(sup: Supervisor, t_ms: float, motion: Motion = MOVING, **kw: object) -> Phase:
    args = {"stale_reports": False, "reports_seen": True, "bus_ok": True} | kw
    return sup.tick(T0 + round(t_ms * MS), motion, **args)  # type: ignore[arg-type]


def fresh(sup: Supervisor, start_ms: float, n: int, every_ms: float = 20) -> float:
    t = start_ms
    for _ in range(n):
        sup.command(T0 + round(t * MS))
        t += every_ms
    return t - every_ms


@pytest.fixture
def sup() -> Supervisor:
    return Supervisor(SupervisorConfig(command_timeout_ms=200, resume_cycles=3), T0)


def test_waiting_until_the_first_command(sup: Supervisor) -> None:
    assert tick(sup, 10_000) is Phase.WAITING  # no command, no timeout: nothing to stop
    sup.command(T0 + 10_000 * MS)
    assert sup.phase is Phase.ACTIVE


def test_stale_commands_stop_then_hold(sup: Supervisor) -> None:
    sup.command(T0)
    assert tick(sup, 200) is Phase.ACTIVE  # exactly the timeout: still fresh
    assert tick(sup, 201) is Phase.STOPPING
    assert sup.reason is StopReason.STALE_COMMANDS
    plan = sup.stop_plan
    assert plan is not None
    first = sup.stop_command(T0 + 201 * MS)
    assert (first.velocity_mps, first.accel_mps2, first.front_wheel_angle_rad) == (10.0, 0.5, 0.05)
    end_ms = 201 + plan.duration_s * 1000 + 1
    assert tick(sup, end_ms) is Phase.HOLDING


def test_resume_needs_fresh_commands_and_an_engage(sup: Supervisor) -> None:
    sup.command(T0)
    tick(sup, 300)
    last = fresh(sup, 400, 5)
    assert tick(sup, last, STILL) is Phase.STOPPING  # fresh, but no engage
    sup.engage()
    assert tick(sup, last) is Phase.ACTIVE
    assert sup.stop_plan is None
    assert sup.reason is None


def test_resume_counts_commands_in_a_row(sup: Supervisor) -> None:
    sup.command(T0)
    tick(sup, 300)
    sup.engage()
    fresh(sup, 400, 2)
    last = fresh(sup, 1000, 2)  # a gap longer than the timeout starts the count again
    assert tick(sup, last) is Phase.STOPPING
    last = fresh(sup, last + 20, 1)
    assert tick(sup, last) is Phase.ACTIVE


def test_commands_must_still_be_fresh_to_resume(sup: Supervisor) -> None:
    sup.command(T0)
    tick(sup, 300)
    sup.engage()
    last = fresh(sup, 400, 5)
    assert tick(sup, last + 500) is not Phase.ACTIVE


def test_engage_before_the_stop_does_not_count(sup: Supervisor) -> None:
    sup.command(T0)
    sup.engage()  # while active: not a request to resume anything
    tick(sup, 300)
    last = fresh(sup, 400, 5)
    assert tick(sup, last) is Phase.STOPPING


def test_resume_without_engage_when_configured() -> None:
    sup = Supervisor(SupervisorConfig(resume_cycles=2, resume_requires_engage=False), T0)
    sup.command(T0)
    tick(sup, 300)
    last = fresh(sup, 400, 2)
    assert tick(sup, last) is Phase.ACTIVE


def test_stale_reports_are_critical_after_the_first_or_after_startup(sup: Supervisor) -> None:
    sup.command(T0)
    assert tick(sup, 100, stale_reports=True, reports_seen=False) is Phase.ACTIVE  # starting up
    fresh(sup, 100, 40, every_ms=100)  # keep commands fresh
    assert tick(sup, 4000, stale_reports=True, reports_seen=False) is Phase.ACTIVE
    assert tick(sup, 5100, stale_reports=True, reports_seen=False) is Phase.STOPPING
    assert sup.critical == {StopReason.STALE_VEHICLE}
    assert sup.reason is StopReason.STALE_VEHICLE


def test_critical_blocks_resume_until_it_clears(sup: Supervisor) -> None:
    sup.command(T0)
    assert tick(sup, 10, bus_ok=False) is Phase.STOPPING
    assert sup.reason is StopReason.BUS_ERROR
    sup.engage()
    last = fresh(sup, 20, 5)
    assert tick(sup, last, bus_ok=False) is not Phase.ACTIVE
    assert tick(sup, last) is Phase.ACTIVE
    assert sup.critical == frozenset()


def test_a_foreign_sender_is_critical_until_it_is_gone(sup: Supervisor) -> None:
    sup.command(T0)
    assert tick(sup, 10, foreign_sender=True) is Phase.STOPPING
    assert sup.reason is StopReason.FOREIGN_SENDER
    assert sup.critical == {StopReason.FOREIGN_SENDER}
    sup.engage()
    last = fresh(sup, 20, 5)
    assert tick(sup, last, foreign_sender=True) is not Phase.ACTIVE
    assert tick(sup, last) is Phase.ACTIVE


def test_require_engage_overrides_the_setting() -> None:
    sup = Supervisor(SupervisorConfig(resume_cycles=2, resume_requires_engage=False), T0)
    sup.command(T0)
    assert tick(sup, 10, bus_ok=False) is Phase.STOPPING
    sup.engage()  # an engage before the recovery does not count
    sup.require_engage()  # the bus came back: the vehicle was disengaged
    last = fresh(sup, 20, 3)
    assert tick(sup, last) is not Phase.ACTIVE
    sup.engage()
    assert tick(sup, last) is Phase.ACTIVE
    # Once resumed, the next stop follows the setting again.
    assert tick(sup, last + 300) is Phase.STOPPING
    last = fresh(sup, last + 400, 3)
    assert tick(sup, last) is Phase.ACTIVE


def test_reports_seen_once_stay_seen(sup: Supervisor) -> None:
    sup.command(T0)
    tick(sup, 10, reports_seen=True)
    assert tick(sup, 20, stale_reports=True, reports_seen=False) is Phase.STOPPING


def test_a_shutdown_stop_never_resumes(sup: Supervisor) -> None:
    sup.command(T0)
    sup.stop(StopReason.SHUTDOWN, T0 + 10 * MS, MOVING)
    sup.stop(StopReason.STALE_COMMANDS, T0 + 20 * MS, MOVING)  # the reason stays shutdown
    assert sup.reason is StopReason.SHUTDOWN
    sup.engage()
    last = fresh(sup, 30, 10)
    assert tick(sup, last) is not Phase.ACTIVE


def test_a_second_stop_of_the_same_profile_keeps_the_first_plan_and_reason(
    sup: Supervisor,
) -> None:
    sup.command(T0)
    sup.stop(StopReason.VIOLATION, T0, MOVING)
    plan = sup.stop_plan
    sup.stop(StopReason.BUS_ERROR, T0 + 50 * MS, STILL)
    assert sup.stop_plan is plan
    assert sup.reason is StopReason.VIOLATION  # the first cause of the stop is the one named
    assert sup.transitions == 2  # waiting -> active -> stopping


def test_the_anchors_profiles_are_the_defaults() -> None:
    # Autoware's MRM operators: comfortable -1.0 m/s^2 at 0.3 m/s^3, emergency -2.5 at 1.5.
    assert StopConfig(decel_mps2=1.0, jerk_mps3=0.3, hold_accel_mps2=1.0) == COMFORTABLE_STOP
    assert StopConfig(decel_mps2=2.5, jerk_mps3=1.5, hold_accel_mps2=1.0) == EMERGENCY_STOP
    gentle = {r for r, p in DEFAULT_CAUSES.items() if p is StopProfile.COMFORTABLE}
    assert gentle == {"disengage_request", "actuator_unresponsive", "speed_mismatch"}
    assert set(DEFAULT_CAUSES) == set(StopReason)


def test_each_cause_stops_with_its_profile(sup: Supervisor) -> None:
    sup.command(T0)
    sup.stop(StopReason.DISENGAGE_REQUEST, T0, MOVING)
    assert sup.profile == COMFORTABLE_STOP
    gentle = sup.stop_plan
    assert gentle is not None
    # A harder cause plans the stop again, from the motion now, and is the reason from then on.
    sup.stop(StopReason.STEERING_UNRESPONSIVE, T0 + 100 * MS, MOVING)
    assert sup.profile == EMERGENCY_STOP
    assert sup.reason is StopReason.STEERING_UNRESPONSIVE
    hard = sup.stop_plan
    assert hard is not None
    assert hard.start_ns == T0 + 100 * MS
    assert hard.duration_s < gentle.duration_s
    # A gentler cause after it changes nothing.
    sup.stop(StopReason.ACTUATOR_UNRESPONSIVE, T0 + 200 * MS, MOVING)
    assert sup.stop_plan is hard
    assert sup.reason is StopReason.STEERING_UNRESPONSIVE
    assert sup.profile == EMERGENCY_STOP


def test_a_final_reason_takes_the_place_of_a_harder_one() -> None:
    causes = DEFAULT_CAUSES | {StopReason.SHUTDOWN: StopProfile.COMFORTABLE}
    sup = Supervisor(SupervisorConfig(causes=causes), T0)
    sup.command(T0)
    sup.stop(StopReason.STALE_COMMANDS, T0, MOVING)
    plan = sup.stop_plan
    sup.stop(StopReason.SHUTDOWN, T0 + 10 * MS, MOVING)
    assert sup.reason is StopReason.SHUTDOWN  # never resumes
    assert sup.stop_plan is plan  # and stops as hard as before
    assert sup.profile == EMERGENCY_STOP


def test_a_harder_cause_at_standstill_keeps_the_hold() -> None:
    sup = Supervisor(SupervisorConfig(), T0)
    sup.command(T0)
    sup.stop(StopReason.DISENGAGE_REQUEST, T0, STILL)
    assert tick(sup, 10, STILL) is Phase.HOLDING
    plan = sup.stop_plan
    sup.stop(StopReason.EMERGENCY, T0 + 20 * MS, STILL)
    assert sup.stop_plan is plan
    assert sup.reason is StopReason.EMERGENCY
    assert sup.profile == EMERGENCY_STOP


def test_a_cause_with_no_profile_stops_as_an_emergency() -> None:
    sup = Supervisor(SupervisorConfig(causes={}), T0)
    assert sup.profile is None
    sup.stop(StopReason.DISENGAGE_REQUEST, T0, MOVING)
    assert sup.profile == EMERGENCY_STOP


def test_the_stop_follows_its_config() -> None:
    hold = StopConfig(decel_mps2=1.0, jerk_mps3=1.0, hold_accel_mps2=0.5)
    cfg = SupervisorConfig(profiles={StopProfile.COMFORTABLE: hold, StopProfile.EMERGENCY: hold})
    sup = Supervisor(cfg, T0)
    sup.command(T0)
    sup.stop(StopReason.VIOLATION, T0, Motion(velocity_mps=5.0))
    assert sup.stop_command(T0 + 60_000 * MS).accel_mps2 == -0.5


def test_both_profiles_must_be_given() -> None:
    with pytest.raises(
        ValueError, match=r"profiles must give each of \['comfortable', 'emergency'\]"
    ):
        SupervisorConfig(profiles={StopProfile.EMERGENCY: EMERGENCY_STOP})


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"command_timeout_ms": 0}, "command_timeout_ms"),
        ({"startup_timeout_ms": -1}, "startup_timeout_ms"),
        ({"resume_cycles": 0}, "resume_cycles"),
    ],
)
def test_config_rejects(kwargs: dict[str, float], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        SupervisorConfig(**kwargs)  # type: ignore[arg-type]


# --- handing the vehicle back ------------------------------------------------------------------


def test_the_vehicle_is_handed_back_at_measured_standstill_not_at_the_plans_end(
    sup: Supervisor,
) -> None:
    sup.command(T0)
    assert sup.may_disengage(T0, 0.1)  # not stopping: standstill is enough
    assert not sup.may_disengage(T0, 0.11)
    assert not sup.stop_overdue(T0 + 10**15)  # no stop under way
    sup.stop(StopReason.SHUTDOWN, T0, MOVING)
    plan = sup.stop_plan
    assert plan is not None
    end_ms = plan.duration_s * 1000
    assert tick(sup, end_ms + 1) is Phase.HOLDING  # the plan reached zero ...
    assert not sup.may_disengage(T0 + round((end_ms + 1) * MS), 0.84)  # ... the car did not
    assert sup.may_disengage(T0 + round((end_ms + 1) * MS), -0.1)
    assert not sup.may_disengage(T0 + round((end_ms + 1) * MS), float("nan"))  # unknown: moving


def test_a_stop_that_never_reaches_standstill_ends_at_its_bound() -> None:
    sup = Supervisor(SupervisorConfig(disengage_after_ms=3000), T0)
    sup.command(T0)
    sup.stop(StopReason.GATEWAY_ERROR, T0, MOVING)
    plan = sup.stop_plan
    assert plan is not None
    bound_ms = plan.duration_s * 1000 + 3000
    assert not sup.stop_overdue(T0 + round(bound_ms * MS))
    assert sup.stop_overdue(T0 + round(bound_ms * MS) + 1)
    assert sup.may_disengage(T0 + round(bound_ms * MS) + 1, 5.0)


def test_an_absurd_speed_bounds_the_stop_by_a_day() -> None:
    sup = Supervisor(SupervisorConfig(disengage_after_ms=1), T0)
    sup.stop(StopReason.SHUTDOWN, T0, Motion(velocity_mps=1e300))
    day_ns = 24 * 3600 * 10**9
    assert not sup.stop_overdue(T0 + day_ns)
    assert sup.stop_overdue(T0 + day_ns + MS + 1)


@pytest.mark.parametrize("reason", [StopReason.SHUTDOWN, StopReason.GATEWAY_ERROR])
def test_final_stops_never_resume_and_keep_their_reason(
    sup: Supervisor, reason: StopReason
) -> None:
    sup.command(T0)
    sup.stop(reason, T0, MOVING)
    sup.stop(StopReason.STALE_COMMANDS, T0, MOVING)
    assert sup.reason is reason
    sup.engage()
    t = fresh(sup, 10, 10)
    assert tick(sup, t) in (Phase.STOPPING, Phase.HOLDING)
    assert sup.reason is reason


def test_stale_reports_before_the_first_report_wait_for_the_startup_timeout() -> None:
    sup = Supervisor(SupervisorConfig(startup_timeout_ms=5000), T0)
    sup.command(T0 + 4990 * MS)
    assert tick(sup, 5000, stale_reports=True, reports_seen=False) is Phase.ACTIVE
    assert tick(sup, 5000.001, stale_reports=True, reports_seen=False) is Phase.STOPPING
    assert sup.reason is StopReason.STALE_VEHICLE


def test_a_vehicle_fault_is_critical(sup: Supervisor) -> None:
    sup.command(T0)
    assert tick(sup, 10, vehicle_fault=True) is Phase.STOPPING
    assert sup.reason is StopReason.VEHICLE_FAULT
    assert StopReason.VEHICLE_FAULT in sup.critical


EMERGENCY = frozenset({StopReason.EMERGENCY})


def test_an_emergency_request_stops_and_holds_while_it_lasts(sup: Supervisor) -> None:
    sup.command(T0)
    assert tick(sup, 10, held=EMERGENCY) is Phase.STOPPING
    assert sup.reason is StopReason.EMERGENCY
    assert StopReason.EMERGENCY in sup.critical
    sup.engage()
    last = fresh(sup, 20, 10)
    # Fresh commands and an engage do not lift it while the stack still asks.
    assert tick(sup, last, STILL, held=EMERGENCY) in (Phase.STOPPING, Phase.HOLDING)
    assert sup.reason is StopReason.EMERGENCY
    last = fresh(sup, last + 20, 3)
    assert tick(sup, last, STILL) is Phase.ACTIVE  # asked no more: the resume rule
