"""LowPassFilter: alpha = 1 - exp(-dt * 2 pi fc), stamps in, no clock."""

from __future__ import annotations

import math

import pytest

from vigateway.safety import LowPassFilter
from vigateway.safety.filters import Derivative

MS = 1_000_000


def test_first_sample_initialises() -> None:
    lp = LowPassFilter(cutoff_hz=1.0)
    assert lp.output == 0.0
    assert lp.update(5.0, 100 * MS) == 5.0
    assert lp.cutoff_hz == 1.0


def test_step_follows_alpha() -> None:
    lp = LowPassFilter(cutoff_hz=2.0)
    lp.update(0.0, 0)
    alpha = 1 - math.exp(-0.05 * 2 * math.pi * 2.0)
    assert lp.update(1.0, 50 * MS) == pytest.approx(alpha)
    assert lp.update(1.0, 100 * MS) == pytest.approx(alpha + alpha * (1 - alpha))
    assert lp.alpha(0.05) == pytest.approx(alpha)


def test_converges_to_a_constant() -> None:
    lp = LowPassFilter(cutoff_hz=5.0)
    for i in range(200):
        y = lp.update(3.0 if i else 0.0, i * 10 * MS)
    assert y == pytest.approx(3.0)


@pytest.mark.parametrize("dt_ms", [0, -10])
def test_non_advancing_stamp_returns_last_output(dt_ms: int) -> None:
    lp = LowPassFilter(cutoff_hz=1.0)
    lp.update(1.0, 1000 * MS)
    assert lp.update(100.0, (1000 + dt_ms) * MS) == 1.0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_returns_last_output(bad: float) -> None:
    lp = LowPassFilter(cutoff_hz=1.0, initial=0.5)
    assert lp.update(bad, 0) == 0.5  # before any sample: the initial value
    lp.update(2.0, 10 * MS)
    assert lp.update(bad, 20 * MS) == 2.0
    # The rejected sample did not move the filter's clock either.
    alpha = lp.alpha(0.02)
    assert lp.update(3.0, 30 * MS) == pytest.approx(2.0 + alpha)


def test_reset_forgets() -> None:
    lp = LowPassFilter(cutoff_hz=1.0)
    lp.update(4.0, 0)
    lp.reset(initial=1.0)
    assert lp.output == 1.0
    assert lp.update(7.0, 5 * MS) == 7.0


@pytest.mark.parametrize("fc", [0.0, -1.0, math.nan, math.inf])
def test_rejects_bad_cutoff(fc: float) -> None:
    with pytest.raises(ValueError, match="cutoff_hz"):
        LowPassFilter(cutoff_hz=fc)


def test_the_derivative_of_a_ramp_is_its_slope() -> None:
    d = Derivative(2.0)
    assert d.value is None
    assert d.update(0.0, 0) is None  # one sample: no rate yet
    assert d.update(1.0, 0) is None  # the same stamp: passed over
    assert d.update(2.0, 1_000_000_000) == pytest.approx(1.0)  # from (1.0, 0)
    for k in range(2, 50):
        d.update(1.0 + k, k * 1_000_000_000)
    assert d.value == pytest.approx(1.0)
    assert d.update(math.nan, 60 * 1_000_000_000) == pytest.approx(1.0)  # passed over


def test_the_derivative_is_smoothed() -> None:
    d = Derivative(0.1)
    d.update(0.0, 0)
    d.update(0.0, 10_000_000)  # a first rate of 0
    assert d.update(1.0, 20_000_000) == pytest.approx(
        100 * (1 - math.exp(-0.01 * 2 * math.pi * 0.1))
    )
