"""TokenBucket: at most ``burst`` at once, ``rate_hz`` a second after that, time as an argument."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from vigateway.safety.rate import TokenBucket

S = 1_000_000_000


def test_a_new_bucket_is_full_and_empties_after_its_burst() -> None:
    bucket = TokenBucket(rate_hz=10.0, burst=3.0, last_ns=5 * S)
    assert [bucket.take(5 * S) for _ in range(4)] == [True, True, True, False]
    assert bucket.tokens == 0.0


def test_it_refills_at_its_rate_and_never_past_its_burst() -> None:
    bucket = TokenBucket(rate_hz=10.0, burst=3.0, last_ns=0)
    for _ in range(3):
        bucket.take(0)
    assert not bucket.take(S // 20)  # half a token: not yet
    assert bucket.take(S // 10)  # one token after a tenth of a second
    assert not bucket.take(S // 10)
    assert bucket.take(100 * S)  # a long pause refills up to the burst only
    assert bucket.tokens == 2.0


def test_a_clock_that_steps_back_refills_nothing() -> None:
    bucket = TokenBucket(rate_hz=1000.0, burst=1.0, last_ns=10 * S)
    assert bucket.take(10 * S)
    assert not bucket.take(5 * S)
    assert bucket.last_ns == 10 * S
    assert not bucket.take(10 * S + S // 2000)  # half a token since the last time seen
    assert bucket.take(10 * S + S // 1000)


@given(
    rate=st.floats(1.0, 1e5),
    burst=st.integers(1, 100),
    gaps=st.lists(st.integers(0, S // 10), min_size=1, max_size=300),
)
def test_takes_in_any_span_are_bounded_by_burst_plus_rate(
    rate: float, burst: int, gaps: list[int]
) -> None:
    """The invariant: over any span, takes <= burst + rate * span (floats: one spare)."""
    bucket = TokenBucket(rate_hz=rate, burst=float(burst), last_ns=0)
    now, taken = 0, []
    for gap in gaps:
        now += gap
        if bucket.take(now):
            taken.append(now)
    for i, start in enumerate(taken):
        for j in range(i, len(taken)):
            span_s = (taken[j] - start) / S
            assert j - i + 1 <= burst + rate * span_s + 1e-6
