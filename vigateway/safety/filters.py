"""Stamp-driven signal filters: a first-order low-pass and a high-frequency content detector.

Both take the sample time as an argument (``stamp_ns``) and never read a clock, so the same
sequence of samples always gives the same outputs. A sample whose stamp does not advance, or whose
value is not finite, changes nothing. Both are total: any int stamp (however large or negative)
and any float value leave them in a finite state, and their memory is bounded whatever the rate.
"""

from __future__ import annotations

import math
from collections import deque

_NS_PER_S = 1_000_000_000
_MAX_DT_NS = 3600 * _NS_PER_S  # a longer gap filters like an hour: alpha is 1 long before
_MAX_HIGH = 1e100  # the high-pass part is capped before squaring: the energy stays finite
_BUCKETS = 256  # samples closer than window / _BUCKETS share one energy entry


def finite_float(value: object) -> float | None:
    """Return ``value`` as a finite float, or None when it is not a finite number."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        result = float(value)
    except OverflowError:  # an int too large for a float
        return None
    return result if math.isfinite(result) else None


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        msg = f"{name} must be finite and > 0, got {value!r}"
        raise ValueError(msg)


class LowPassFilter:
    """First-order low-pass filter with a corner frequency, for irregularly spaced samples.

    ``alpha = 1 - exp(-dt * 2 * pi * cutoff_hz)`` with ``dt`` from the stamps; the first finite
    sample initialises the output. A sample with ``dt <= 0`` or a non-finite value returns the
    last output unchanged (``initial`` before any sample was accepted).
    """

    __slots__ = ("_cutoff_hz", "_output", "_stamp_ns")

    def __init__(self, cutoff_hz: float, initial: float = 0.0) -> None:
        _positive("cutoff_hz", cutoff_hz)
        self._cutoff_hz = cutoff_hz
        self._output = initial
        self._stamp_ns: int | None = None

    @property
    def output(self) -> float:
        """The last output."""
        return self._output

    @property
    def cutoff_hz(self) -> float:
        """The corner frequency in Hz."""
        return self._cutoff_hz

    def alpha(self, dt_s: float) -> float:
        """Return the smoothing factor for a step of ``dt_s`` seconds."""
        return 1.0 - math.exp(-dt_s * 2.0 * math.pi * self._cutoff_hz)

    def update(self, value: float, stamp_ns: int) -> float:
        """Feed one sample and return the filtered value."""
        x = finite_float(value)
        if x is None:
            return self._output
        if self._stamp_ns is None:
            self._output = x
            self._stamp_ns = stamp_ns
            return x
        dt_ns = stamp_ns - self._stamp_ns
        if dt_ns <= 0:
            return self._output
        output = self._output + self.alpha(min(dt_ns, _MAX_DT_NS) / _NS_PER_S) * (x - self._output)
        # Two samples of opposite sign near the float limits overflow the step: start over there.
        self._output = output if math.isfinite(output) else x
        self._stamp_ns = stamp_ns
        return self._output

    def reset(self, initial: float = 0.0) -> None:
        """Forget every sample."""
        self._output = initial
        self._stamp_ns = None


class Derivative:
    """The rate of change of a sampled signal (a measured speed's: the acceleration), smoothed.

    The finite difference of successive samples, through a :class:`LowPassFilter` with corner
    ``cutoff_hz``. ``value`` is None until two samples with increasing stamps have come; a
    non-finite sample is passed over.
    """

    __slots__ = ("_filter", "_last", "_value")

    def __init__(self, cutoff_hz: float) -> None:
        self._filter = LowPassFilter(cutoff_hz)
        self._last: tuple[float, int] | None = None
        self._value: float | None = None

    @property
    def value(self) -> float | None:
        """The smoothed rate of change per second (None before two samples)."""
        return self._value

    def update(self, value: float, stamp_ns: int) -> float | None:
        """Feed one sample; the smoothed rate of change."""
        x = finite_float(value)
        if x is None:
            return self._value
        last, self._last = self._last, (x, stamp_ns)
        if last is None or stamp_ns <= last[1]:
            return self._value
        rate = (x - last[0]) / (min(stamp_ns - last[1], _MAX_DT_NS) / _NS_PER_S)
        self._value = self._filter.update(rate, stamp_ns)
        return self._value


class HighFrequencyDetector:
    """Flags a signal whose content above ``cutoff_hz`` is too strong.

    Each sample is split by a :class:`LowPassFilter`; the remainder ``x - lowpass(x)`` is the
    high-pass part. Its square, integrated over the sample intervals of the last ``window_ms``
    and divided by the whole window, is a mean square; the signal is flagged while that exceeds
    ``rms_threshold ** 2``. Dividing by the whole window (not by the span seen so far) means a
    single step decays out instead of being flagged at start-up, while a sustained oscillation
    fills the window and is flagged. Samples closer together than ``window_ms / 256`` share one
    entry of the window, so the window holds at most 257 entries whatever the sample rate.
    """

    __slots__ = (
        "_bucket_ns",
        "_energy",
        "_flagged",
        "_lowpass",
        "_stamp_ns",
        "_threshold_sq",
        "_window_ns",
    )

    def __init__(self, cutoff_hz: float, window_ms: float, rms_threshold: float) -> None:
        _positive("window_ms", window_ms)
        _positive("rms_threshold", rms_threshold)
        self._lowpass = LowPassFilter(cutoff_hz)
        self._window_ns = max(1, round(window_ms * 1_000_000))
        self._bucket_ns = self._window_ns // _BUCKETS
        self._threshold_sq = rms_threshold * rms_threshold
        self._energy: deque[tuple[int, float]] = deque()
        self._stamp_ns: int | None = None
        self._flagged = False

    @property
    def flagged(self) -> bool:
        """Whether the last accepted sample left the signal flagged."""
        return self._flagged

    def mean_square(self) -> float:
        """The current windowed mean square of the high-pass part."""
        return sum(e for _, e in self._energy) * _NS_PER_S / self._window_ns

    def update(self, value: float, stamp_ns: int) -> bool:
        """Feed one sample; return whether the signal is flagged."""
        x = finite_float(value)
        if x is None:
            return self._flagged
        if self._stamp_ns is None:
            self._lowpass.update(x, stamp_ns)
            self._stamp_ns = stamp_ns
            return self._flagged
        dt_ns = stamp_ns - self._stamp_ns
        if dt_ns <= 0:
            return self._flagged
        high = min(max(-_MAX_HIGH, x - self._lowpass.update(x, stamp_ns)), _MAX_HIGH)
        self._stamp_ns = stamp_ns
        # A gap longer than the window contributes one window at most.
        energy = high * high * min(dt_ns, self._window_ns) / _NS_PER_S
        energy_ = self._energy
        if energy_ and stamp_ns - energy_[-1][0] < self._bucket_ns:
            first, before = energy_.pop()
            energy_.append((first, before + energy))
        else:
            energy_.append((stamp_ns, energy))
        while energy_[0][0] <= stamp_ns - self._window_ns:
            energy_.popleft()
        self._flagged = self.mean_square() > self._threshold_sq
        return self._flagged

    def reset(self) -> None:
        """Forget every sample."""
        self._lowpass.reset()
        self._energy.clear()
        self._stamp_ns = None
        self._flagged = False
