"""Hypothesis: the supervisor's invariants over any sequence of commands, engages and ticks."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from vigateway.safety.supervisor import (
    FINAL,
    Motion,
    Phase,
    StopReason,
    Supervisor,
    SupervisorConfig,
)

MS = 1_000_000
T0 = 10**12

CONDITIONS = ("bus_down", "foreign_sender", "vehicle_fault", "emergency")
steps = st.lists(
    st.one_of(
        st.tuples(st.just("command"), st.integers(1, 400)),
        st.tuples(st.just("engage"), st.just(0)),
        st.tuples(st.just("stop"), st.sampled_from(sorted(StopReason))),
        st.tuples(
            st.just("tick"),
            st.fixed_dictionaries({c: st.booleans() for c in CONDITIONS}),
        ),
    ),
    max_size=60,
)


@settings(max_examples=300, deadline=None)
@given(steps=steps, speed=st.floats(0, 30))
def test_a_condition_present_never_lets_the_car_be_driven(steps: list, speed: float) -> None:
    """Every tick with a critical condition or an emergency request stops the car or holds it;
    a final stop never resumes; the stop plan exists exactly while stopping or holding."""
    sup = Supervisor(SupervisorConfig(command_timeout_ms=200, resume_cycles=2), T0)
    now = T0
    motion = Motion(speed, 0.0, 0.0)
    final = False
    for kind, arg in steps:
        now += 20 * MS
        if kind == "command":
            now += arg * MS
            sup.command(now)
        elif kind == "engage":
            sup.engage()
        elif kind == "stop":
            sup.stop(arg, now, motion)
            final = final or arg in FINAL
        else:
            flags = arg
            phase = sup.tick(
                now,
                motion,
                stale_reports=False,
                reports_seen=True,
                bus_ok=not flags["bus_down"],
                foreign_sender=flags["foreign_sender"],
                vehicle_fault=flags["vehicle_fault"],
                held=frozenset({StopReason.EMERGENCY}) if flags["emergency"] else frozenset(),
            )
            if any(flags.values()):
                assert phase in (Phase.STOPPING, Phase.HOLDING)
                assert sup.reason is not None
            if flags["emergency"]:
                assert StopReason.EMERGENCY in sup.critical
        if final:
            assert sup.phase in (Phase.STOPPING, Phase.HOLDING)
            assert sup.reason in FINAL
        assert (sup.stop_plan is not None) == (sup.phase in (Phase.STOPPING, Phase.HOLDING))
