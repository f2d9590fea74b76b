"""The plausibility monitor: whether the vehicle does what it is asked, its reports physical.

Autoware.Auto's failure analysis leaves three failures of the vehicle unmitigated: commands not
acknowledged, commands not executed, and wrong data from the vehicle. Fresh counters and valid
checksums say nothing about either. Each TX cycle the monitor compares what the frame asked
for with what the vehicle reports, and says what it finds once it has lasted:

- ``actuator_unresponsive``: asked to accelerate, it does not: above ``min_speed_mps`` the
  acceleration achieved stays ``accel_error_mps2`` below the one asked for ``accel_ms``
  (tier4 pacmod_interface's 1.0 m/s^2 for 1 s above 1.39 m/s); from standstill, asked for at
  least ``start_accel_mps2`` forwards, it has not moved after ``start_ms``;
- ``brake_unresponsive``: asked to slow down above ``min_speed_mps``, the deceleration achieved
  stays ``accel_error_mps2`` short of the one asked for ``accel_ms``.

A command that also carries a target speed asks for its acceleration only on the way there: at
the target (within ``speed_margin_mps``) an acceleration not achieved is the vehicle holding its
speed, as asked, and is not judged.
Besides:

- ``steering_unresponsive``: the tire angle reported stays ``steer_error_rad`` from the one
  asked (after the rate limits) for ``steer_ms``;
- ``implausible_report``: the reported speed changes faster than any car can, past
  ``max_report_accel_mps2`` over at least ``report_window_ms`` (a jump, not a fast stop).
- ``speed_mismatch``: the vehicle's speed and its wheels' (where the platform reports both and
  the wheel radius is known) differ by more than ``speed_mismatch_mps`` for
  ``speed_mismatch_ms``, in magnitude (a speed without sign is compared as it is).

Directions follow the travel: in reverse the asked and achieved accelerations are both turned
round. The monitor watches only while the vehicle is engaged by wire (it obeys no one else
otherwise), but for the two about the reports themselves (``implausible_report``,
``speed_mismatch``), which hold engaged or not; a finding lasts as long as its condition and
clears with it. Pure: the times come
in as arguments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from vigateway.messages import NS_PER_MS


class Implausible(StrEnum):
    """What the monitor can find."""

    ACTUATOR_UNRESPONSIVE = "actuator_unresponsive"
    BRAKE_UNRESPONSIVE = "brake_unresponsive"
    STEERING_UNRESPONSIVE = "steering_unresponsive"
    IMPLAUSIBLE_REPORT = "implausible_report"
    SPEED_MISMATCH = "speed_mismatch"


@dataclass(frozen=True, slots=True)
class PlausibilityConfig:
    """The monitor's thresholds and how long each must hold (see the module's text)."""

    accel_error_mps2: float = 1.0
    accel_ms: float = 1000
    min_speed_mps: float = 1.39
    start_accel_mps2: float = 0.5
    start_ms: float = 2000
    standstill_mps: float = 0.1
    speed_margin_mps: float = 0.5
    steer_error_rad: float = 0.1
    steer_ms: float = 1000
    max_report_accel_mps2: float = 15.0
    report_window_ms: float = 100
    speed_mismatch_mps: float = 1.0
    speed_mismatch_ms: float = 500

    def __post_init__(self) -> None:
        for name in self.__slots__:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                msg = f"PlausibilityConfig.{name} must be finite and above 0, not {value!r}"
                raise ValueError(msg)


@dataclass(frozen=True, slots=True)
class Observed:
    """One TX cycle: what the frame asks of the vehicle, and what the vehicle reports.

    ``asked_speed_mps``: the target speed the command carries, if it carries one; ``speed_mps``
    and ``report_ns``: the latest reported speed and when it was received (None before the
    first report); ``accel_mps2``: the acceleration measured from it (filtered), None until
    known; ``steer_rad``: the reported tire angle, None where the vehicle reports none;
    ``wheel_speed_mps``: the wheels' speed (their mean, times the radius), None where the vehicle
    reports none or the radius is not known.
    """

    asked_accel_mps2: float
    asked_speed_mps: float | None
    asked_steer_rad: float
    speed_mps: float | None
    report_ns: int | None
    accel_mps2: float | None
    steer_rad: float | None
    wheel_speed_mps: float | None = None


class _Lasting:
    """A condition and since when it has held."""

    __slots__ = ("_since_ns",)

    def __init__(self) -> None:
        self._since_ns: int | None = None

    def reset(self) -> None:
        """The condition is not watched: it starts again when it is."""
        self._since_ns = None

    def holds(self, condition: bool, now_ns: int, for_ns: float) -> bool:
        """Whether ``condition`` has held for ``for_ns`` by ``now_ns`` (False resets it)."""
        if not condition:
            self._since_ns = None
            return False
        if self._since_ns is None:
            self._since_ns = now_ns
        return now_ns - self._since_ns >= for_ns


class PlausibilityMonitor:
    """Call :meth:`step` every TX cycle; it returns what it finds now."""

    def __init__(self, config: PlausibilityConfig) -> None:
        self.config = config
        self._accel_ns = config.accel_ms * NS_PER_MS
        self._start_ns = config.start_ms * NS_PER_MS
        self._steer_ns = config.steer_ms * NS_PER_MS
        self._window_ns = config.report_window_ms * NS_PER_MS
        self._mismatch_ns = config.speed_mismatch_ms * NS_PER_MS
        self._actuator = _Lasting()
        self._start = _Lasting()
        self._brake = _Lasting()
        self._steer = _Lasting()
        self._mismatch = _Lasting()
        self._reference: tuple[int, float] | None = None
        """A report at least a window old: the implausible jump is measured from it."""
        self._jumped = False

    def step(self, now_ns: int, seen: Observed, *, engaged: bool) -> frozenset[Implausible]:
        """What is implausible now (empty while not engaged)."""
        found: set[Implausible] = set()
        if self._report_jumped(seen):
            found.add(Implausible.IMPLAUSIBLE_REPORT)
        if self._speeds_disagree(now_ns, seen):
            found.add(Implausible.SPEED_MISMATCH)
        if not engaged or seen.speed_mps is None:
            for lasting in (self._actuator, self._start, self._brake, self._steer):
                lasting.reset()
            return frozenset(found)
        c = self.config
        speed = seen.speed_mps
        direction = -1.0 if speed < 0 else 1.0
        asked = seen.asked_accel_mps2 * direction
        moving = abs(speed) >= c.min_speed_mps
        # How far the target speed is ahead (above 0) or behind (below 0), along the travel.
        target = seen.asked_speed_mps
        ahead = math.inf if target is None else (target - speed) * direction
        behind = math.inf if target is None else -ahead
        if seen.accel_mps2 is not None:
            achieved = seen.accel_mps2 * direction
            short = asked > 0 and ahead > c.speed_margin_mps
            short = short and asked - achieved > c.accel_error_mps2
            if self._actuator.holds(moving and short, now_ns, self._accel_ns):
                found.add(Implausible.ACTUATOR_UNRESPONSIVE)
            lacking = asked < 0 and behind > c.speed_margin_mps
            lacking = lacking and achieved - asked > c.accel_error_mps2
            if self._brake.holds(moving and lacking, now_ns, self._accel_ns):
                found.add(Implausible.BRAKE_UNRESPONSIVE)
        still = abs(speed) < c.standstill_mps
        leaving = target is None or abs(target) > c.speed_margin_mps
        stuck = still and leaving and seen.asked_accel_mps2 >= c.start_accel_mps2
        if self._start.holds(stuck, now_ns, self._start_ns):
            found.add(Implausible.ACTUATOR_UNRESPONSIVE)
        if seen.steer_rad is not None:
            off = abs(seen.asked_steer_rad - seen.steer_rad) > c.steer_error_rad
            if self._steer.holds(off, now_ns, self._steer_ns):
                found.add(Implausible.STEERING_UNRESPONSIVE)
        return frozenset(found)

    def _speeds_disagree(self, now_ns: int, seen: Observed) -> bool:
        """Whether the two speed sources have differed past the limit for its time."""
        speed, wheels = seen.speed_mps, seen.wheel_speed_mps
        apart = (
            speed is not None
            and wheels is not None
            and abs(abs(speed) - abs(wheels)) > self.config.speed_mismatch_mps
        )
        return self._mismatch.holds(apart, now_ns, self._mismatch_ns)

    def _report_jumped(self, seen: Observed) -> bool:
        """Whether the reported speed changed faster than physics since the reference report."""
        if seen.speed_mps is None or seen.report_ns is None:
            return False
        if self._reference is None:
            self._reference = (seen.report_ns, seen.speed_mps)
            return False
        then_ns, then = self._reference
        elapsed_ns = seen.report_ns - then_ns
        if elapsed_ns >= self._window_ns:
            rate = abs(seen.speed_mps - then) / (elapsed_ns / 1e9)
            self._jumped = rate > self.config.max_report_accel_mps2
            self._reference = (seen.report_ns, seen.speed_mps)
        return self._jumped
