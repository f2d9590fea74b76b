"""DbwStateMachine: the original's five scenarios, then the edges."""

from __future__ import annotations

import pytest

from vigateway.safety import DbwState, DbwStateMachine

S = DbwState


def engaged_to_sent(dbw: DbwStateMachine) -> None:
    dbw.user_request(True)
    dbw.control_cmd_sent()
    dbw.state_cmd_sent()
    dbw.control_cmd_sent()


def test_scenario_1_full_enable_handshake() -> None:
    dbw = DbwStateMachine(3)
    assert (dbw.state, dbw.enabled()) == (S.DISABLED, False)
    dbw.user_request(True)
    assert (dbw.state, dbw.enabled()) == (S.ENABLE_REQUESTED, False)
    dbw.control_cmd_sent()
    assert (dbw.state, dbw.enabled()) == (S.ENABLE_REQUESTED, False)
    dbw.state_cmd_sent()
    # Both firsts sent: the next commands carry the enable bit.
    assert (dbw.state, dbw.enabled()) == (S.ENABLE_REQUESTED, True)
    dbw.control_cmd_sent()
    assert (dbw.state, dbw.enabled()) == (S.ENABLE_SENT, True)
    dbw.dbw_feedback(True)
    assert (dbw.state, dbw.enabled()) == (S.ENABLED, True)


def test_scenario_2_disabled_feedback_is_debounced_while_enable_sent() -> None:
    dbw = DbwStateMachine(3)
    engaged_to_sent(dbw)
    for _ in range(3):
        dbw.dbw_feedback(False)
        assert dbw.state is S.ENABLE_SENT
    dbw.dbw_feedback(True)
    assert dbw.state is S.ENABLED


def test_scenario_3_debounce_exceeded_disables() -> None:
    dbw = DbwStateMachine(3)
    engaged_to_sent(dbw)
    for _ in range(4):
        dbw.dbw_feedback(False)
    assert (dbw.state, dbw.enabled()) == (S.DISABLED, False)


def test_scenario_4_disabled_feedback_while_enabled_disables_at_once() -> None:
    dbw = DbwStateMachine(3)
    engaged_to_sent(dbw)
    dbw.dbw_feedback(True)
    dbw.dbw_feedback(False)
    assert (dbw.state, dbw.enabled()) == (S.DISABLED, False)


@pytest.mark.parametrize("steps", [0, 1, 2, 4, 5])
def test_scenario_5_user_disable_from_any_state(steps: int) -> None:
    dbw = DbwStateMachine(3)
    actions = [
        lambda: dbw.user_request(True),
        dbw.control_cmd_sent,
        dbw.state_cmd_sent,
        dbw.control_cmd_sent,
        lambda: dbw.dbw_feedback(True),
    ]
    for action in actions[:steps]:
        action()
    dbw.user_request(False)
    assert (dbw.state, dbw.enabled()) == (S.DISABLED, False)
    # And the handshake starts over from the beginning.
    dbw.user_request(True)
    dbw.control_cmd_sent()
    assert dbw.enabled() is False


def test_debounce_count_restarts_after_each_handshake() -> None:
    dbw = DbwStateMachine(1)
    engaged_to_sent(dbw)
    dbw.dbw_feedback(False)
    dbw.dbw_feedback(True)
    dbw.user_request(False)
    engaged_to_sent(dbw)
    dbw.dbw_feedback(False)
    assert dbw.state is S.ENABLE_SENT


def test_feedback_and_sends_outside_the_handshake_change_nothing() -> None:
    dbw = DbwStateMachine(0)
    dbw.dbw_feedback(True)
    dbw.dbw_feedback(False)
    dbw.control_cmd_sent()
    dbw.state_cmd_sent()
    assert dbw.state is S.DISABLED
    dbw.user_request(True)
    dbw.dbw_feedback(True)  # an old "enabled" report before our enable went out
    assert dbw.state is S.ENABLE_REQUESTED
    dbw.dbw_feedback(False)
    assert dbw.state is S.ENABLE_REQUESTED
    engaged_to_sent(dbw)
    dbw.user_request(True)  # a repeated engage does not restart a handshake in progress
    assert dbw.state is S.ENABLE_SENT
    dbw.dbw_feedback(True)
    dbw.control_cmd_sent()
    dbw.dbw_feedback(True)
    assert dbw.state is S.ENABLED


def test_zero_debounce_disables_on_first_disabled_report() -> None:
    dbw = DbwStateMachine(0)
    engaged_to_sent(dbw)
    dbw.dbw_feedback(False)
    assert dbw.state is S.DISABLED


@pytest.mark.parametrize(
    ("value", "error"), [(-1, ValueError), (1.5, ValueError), (True, ValueError)]
)
def test_rejects_bad_debounce(value: object, error: type[Exception]) -> None:
    with pytest.raises(error, match="disabled_debounce"):
        DbwStateMachine(value)  # type: ignore[arg-type]
