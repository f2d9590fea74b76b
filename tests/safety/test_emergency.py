"""The emergency stop that holds: raised by a request or a silent heartbeat, ended by a clear."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vigateway.safety.emergency import ClearRefused, EmergencyConfig, EmergencyLatch
from vigateway.safety.supervisor import StopReason

MS = 1_000_000
T0 = 5_000 * MS
EMERGENCY = frozenset({StopReason.EMERGENCY})
LOST = frozenset({StopReason.HEARTBEAT_LOST})


def test_a_request_latches_and_its_end_does_not_clear_it() -> None:
    latch = EmergencyLatch(EmergencyConfig(), T0)
    assert latch.asked is False
    assert latch.latched(T0) == frozenset()
    assert latch.request(True) is True
    assert latch.request(True) is False  # the same request, again: not a new one
    assert latch.asked
    assert latch.latched(T0) == EMERGENCY
    latch.request(False)
    assert not latch.asked
    assert latch.latched(T0 + 3_600_000 * MS) == EMERGENCY  # an hour later: still held


def test_a_clear_is_refused_while_the_request_stands() -> None:
    latch = EmergencyLatch(EmergencyConfig(), T0)
    latch.request(True)
    assert latch.clear(T0) is ClearRefused.STILL_ASKED
    assert latch.latched(T0) == EMERGENCY
    latch.request(False)
    assert latch.clear(T0) is None
    assert latch.latched(T0) == frozenset()
    assert latch.clear(T0) is None  # nothing held: a clear changes nothing


def test_a_request_off_that_never_began_latches_nothing() -> None:
    latch = EmergencyLatch(EmergencyConfig(), T0)
    assert latch.request(False) is False
    assert latch.latched(T0) == frozenset()


def test_no_heartbeat_configured_never_latches() -> None:
    latch = EmergencyLatch(EmergencyConfig(heartbeat_timeout_ms=None), T0)
    assert not latch.silent(T0 + 10**15)
    assert latch.latched(T0 + 10**15) == frozenset()


def test_the_heartbeats_silence_latches_from_the_start() -> None:
    latch = EmergencyLatch(EmergencyConfig(heartbeat_timeout_ms=500), T0)
    assert latch.latched(T0 + 500 * MS) == frozenset()  # at the timeout: not yet
    assert latch.latched(T0 + 500 * MS + 1) == LOST  # a watcher that never showed up
    latch.heartbeat(T0 + 600 * MS)
    assert latch.latched(T0 + 600 * MS) == LOST  # the beat coming back does not clear it
    assert latch.clear(T0 + 600 * MS) is None
    assert latch.latched(T0 + 1_000 * MS) == frozenset()


def test_a_clear_is_refused_while_the_heartbeat_is_silent() -> None:
    latch = EmergencyLatch(EmergencyConfig(heartbeat_timeout_ms=500), T0)
    latch.heartbeat(T0 + 100 * MS)
    assert latch.latched(T0 + 600 * MS) == frozenset()
    assert latch.latched(T0 + 601 * MS) == LOST
    assert latch.clear(T0 + 700 * MS) is ClearRefused.HEARTBEAT_SILENT
    assert latch.latched(T0 + 700 * MS) == LOST
    latch.heartbeat(T0 + 800 * MS)
    assert latch.clear(T0 + 800 * MS) is None


def test_a_clear_in_the_silence_before_it_was_seen_latches_nothing_new() -> None:
    """A clear at a silent time is refused even if no tick saw the silence yet."""
    latch = EmergencyLatch(EmergencyConfig(heartbeat_timeout_ms=500), T0)
    assert latch.clear(T0 + 501 * MS) is ClearRefused.HEARTBEAT_SILENT


def test_a_heartbeat_stamped_in_the_past_does_not_rewind() -> None:
    latch = EmergencyLatch(EmergencyConfig(heartbeat_timeout_ms=500), T0)
    latch.heartbeat(T0 + 400 * MS)
    latch.heartbeat(T0 + 100 * MS)  # an older time (a clock stepping back): ignored
    assert latch.latched(T0 + 900 * MS) == frozenset()
    assert latch.latched(T0 + 900 * MS + 1) == LOST


def test_both_causes_hold_together_and_one_clear_ends_both() -> None:
    latch = EmergencyLatch(EmergencyConfig(heartbeat_timeout_ms=100), T0)
    latch.request(True)
    latch.request(False)
    assert latch.latched(T0 + 200 * MS) == EMERGENCY | LOST
    latch.heartbeat(T0 + 250 * MS)
    assert latch.clear(T0 + 250 * MS) is None
    assert latch.latched(T0 + 250 * MS) == frozenset()


def test_config_takes_any_positive_finite_timeout() -> None:
    assert EmergencyConfig(heartbeat_timeout_ms=0.5).heartbeat_timeout_ms == 0.5
    assert EmergencyConfig(heartbeat_timeout_ms=1e12).heartbeat_timeout_ms == 1e12


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), float("inf"), "500"])
def test_config_refuses_a_timeout_that_is_not_a_positive_number(bad: object) -> None:
    with pytest.raises(ValueError, match="heartbeat_timeout_ms"):
        EmergencyConfig(heartbeat_timeout_ms=bad)  # type: ignore[arg-type]


_STEP = st.one_of(
    st.tuples(st.just("request"), st.booleans()),
    st.tuples(st.just("beat"), st.integers(0, 2_000)),
    st.tuples(st.just("clear"), st.integers(0, 2_000)),
    st.tuples(st.just("look"), st.integers(0, 2_000)),
)


@given(st.lists(_STEP, max_size=40), st.sampled_from([None, 50.0, 500.0]))
def test_nothing_but_a_clear_ends_what_is_held(steps: list[tuple[str, object]], t: float) -> None:
    """Whatever comes, what is held only grows, until a clear that is not refused."""
    latch = EmergencyLatch(EmergencyConfig(heartbeat_timeout_ms=t), T0)
    now = T0
    held = latch.latched(now)
    for kind, arg in steps:
        if kind == "request":
            latch.request(bool(arg))
        elif kind == "beat":
            now += int(arg) * MS  # type: ignore[call-overload]
            latch.heartbeat(now)
        elif kind == "look":
            now += int(arg) * MS  # type: ignore[call-overload]
        else:
            now += int(arg) * MS  # type: ignore[call-overload]
            refused = latch.clear(now)
            if refused is None:
                assert not latch.asked
                assert not latch.silent(now)
                held = latch.latched(now)
                assert held == frozenset()
                continue
            assert latch.latched(now) >= held
        after = latch.latched(now)
        assert after >= held  # nothing else clears it
        if latch.asked:
            assert StopReason.EMERGENCY in after
        if latch.silent(now):
            assert StopReason.HEARTBEAT_LOST in after
        held = after
