"""The state tables of the supervisor and of the DBW handshake, enumerated pair by pair.

For every state and every event: a pair the table holds moves to the table's state, and one it
does not hold is refused (the callers' code never fires it; this says so for the table).
"""

from __future__ import annotations

from collections.abc import Callable

import pytest

from vigateway.safety.dbw import TRANSITIONS as DBW
from vigateway.safety.dbw import DbwEvent, DbwState, DbwStateMachine
from vigateway.safety.supervisor import TRANSITIONS as PHASES
from vigateway.safety.supervisor import (
    Event,
    Motion,
    Phase,
    StopReason,
    Supervisor,
    SupervisorConfig,
)
from vigateway.safety.transitions import IllegalTransitionError, next_state

MS = 1_000_000
T0 = 1_000 * MS


def _tick(sup: Supervisor, t_ms: int) -> Phase:
    return sup.tick(T0 + t_ms * MS, Motion(), stale_reports=False, reports_seen=True, bus_ok=True)


def _supervisor_in(phase: Phase) -> Supervisor:
    """A supervisor brought to ``phase`` through its public methods."""
    sup = Supervisor(SupervisorConfig(command_timeout_ms=200, resume_cycles=1), T0)
    if phase is Phase.WAITING:
        return sup
    sup.command(T0)
    if phase is Phase.ACTIVE:
        return sup
    sup.stop(StopReason.VIOLATION, T0, Motion(velocity_mps=5.0))
    if phase is Phase.STOPPING:
        return sup
    _tick(sup, 60_000)  # the profile ran out: standstill
    return sup


def _dbw_in(state: DbwState) -> DbwStateMachine:
    dbw = DbwStateMachine(0)
    if state is not DbwState.DISABLED:
        dbw.user_request(True)
    if state in (DbwState.ENABLE_SENT, DbwState.ENABLED):
        for _ in range(2):
            dbw.control_cmd_sent()
            dbw.state_cmd_sent()
    if state is DbwState.ENABLED:
        dbw.dbw_feedback(True)
    return dbw


@pytest.mark.parametrize("phase", list(Phase))
def test_each_phase_is_reached_as_the_helper_says(phase: Phase) -> None:
    assert _supervisor_in(phase).phase is phase


@pytest.mark.parametrize("state", list(DbwState))
def test_each_dbw_state_is_reached_as_the_helper_says(state: DbwState) -> None:
    assert _dbw_in(state).state is state


@pytest.mark.parametrize("event", list(Event))
@pytest.mark.parametrize("phase", list(Phase))
def test_supervisor_pairs(phase: Phase, event: Event) -> None:
    sup = _supervisor_in(phase)
    expected = PHASES[phase].get(event)
    if expected is None:
        with pytest.raises(IllegalTransitionError, match=f"{event} cannot happen"):
            sup._fire(event)
        assert sup.phase is phase  # a refused pair changes nothing
    else:
        sup._fire(event)
        assert sup.phase is expected


@pytest.mark.parametrize("event", list(DbwEvent))
@pytest.mark.parametrize("state", list(DbwState))
def test_dbw_pairs(state: DbwState, event: DbwEvent) -> None:
    dbw = _dbw_in(state)
    expected = DBW[state].get(event)
    if expected is None:
        with pytest.raises(IllegalTransitionError):
            dbw._fire(event)
        assert dbw.state is state
    else:
        dbw._fire(event)
        assert dbw.state is expected
        if expected is DbwState.DISABLED:
            assert not dbw.enabled()  # entering DISABLED forgets the request


TABLES: list[tuple[dict[object, dict[object, object]], list[object], list[object]]] = [
    (PHASES, list(Phase), list(Event)),  # type: ignore[list-item]
    (DBW, list(DbwState), list(DbwEvent)),  # type: ignore[list-item]
]


@pytest.mark.parametrize(("table", "states", "events"), TABLES, ids=["supervisor", "dbw"])
def test_tables_are_total_in_states_and_reach_every_state(
    table: dict[object, dict[object, object]], states: list[object], events: list[object]
) -> None:
    assert set(table) == set(states)
    initial = states[0]  # WAITING, DISABLED: where each starts
    reached = {after for row in table.values() for after in row.values()}
    assert reached | {initial} == set(states)
    assert all(set(row) <= set(events) for row in table.values())


def test_the_supervisor_table_as_literals() -> None:
    # The rules as the docstring states them, written out: a change to the table shows here.
    legal = {(p, e) for p, row in PHASES.items() for e in row}
    assert len(legal) == 11
    assert PHASES[Phase.WAITING][Event.COMMAND] is Phase.ACTIVE
    assert all(PHASES[p][Event.STOP] is Phase.STOPPING for p in (Phase.WAITING, Phase.ACTIVE))
    assert PHASES[Phase.HOLDING][Event.STOP] is Phase.HOLDING  # a hold stays a hold
    assert PHASES[Phase.STOPPING][Event.STANDSTILL] is Phase.HOLDING
    assert {p for p, row in PHASES.items() if Event.RESUME in row} == {
        Phase.STOPPING,
        Phase.HOLDING,
    }
    assert {p for p, row in PHASES.items() if Event.STANDSTILL in row} == {Phase.STOPPING}


def test_the_dbw_table_as_literals() -> None:
    assert all(row[DbwEvent.DISENGAGE] is DbwState.DISABLED for row in DBW.values())
    assert {s for s, row in DBW.items() if DbwEvent.ON_BUS in row} == {DbwState.ENABLE_REQUESTED}
    assert DBW[DbwState.ENABLE_SENT][DbwEvent.REPORTED_ON] is DbwState.ENABLED
    assert DBW[DbwState.ENABLE_SENT][DbwEvent.REPORTED_OFF] is DbwState.DISABLED
    assert DBW[DbwState.ENABLED][DbwEvent.REPORTED_OFF] is DbwState.DISABLED
    assert DBW[DbwState.DISABLED][DbwEvent.REPORTED_ON] is DbwState.DISABLED  # no request


def test_state_is_read_only() -> None:
    sup = _supervisor_in(Phase.ACTIVE)
    dbw = _dbw_in(DbwState.ENABLED)
    setters: list[Callable[[], None]] = [
        lambda: setattr(sup, "phase", Phase.WAITING),
        lambda: setattr(sup, "reason", None),
        lambda: setattr(sup, "stop_plan", None),
        lambda: setattr(dbw, "state", DbwState.DISABLED),
    ]
    for set_it in setters:
        with pytest.raises(AttributeError):
            set_it()


def test_next_state_names_the_pair() -> None:
    with pytest.raises(IllegalTransitionError, match="b cannot happen in state a"):
        next_state({"a": {"x": "a"}}, "a", "b")
