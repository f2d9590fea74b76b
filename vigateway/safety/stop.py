r"""The smooth stop: a jerk-limited deceleration to standstill, hazards on, then a brake hold.

Planned once, when the stop starts, from the measured speed and the acceleration being commanded
then; evaluated at any later time with :meth:`SmoothStop.at`. The profile is worked in the
direction of motion (speed ``s = |v|``, acceleration ``a`` positive along the motion) and is a
list of constant-jerk segments::

    a |                                  the acceleration ramps from a0 to -decel at the jerk
   a0 *\                                limit, holds, then ramps back to zero so that the
      | \                               speed reaches zero with zero acceleration.
    0 +--\----------------------/---*---- HOLD: speed 0, brake-hold acceleration.
      |   \____________________/
 -dec |   t1        t2          t3

When the speed is too low to reach ``decel`` the peak deceleration ``p = sqrt(J*s0 + a0^2/2)``
is used instead (two segments). When the vehicle is already braking harder than it could ease out
of before stopping, the acceleration only ramps towards zero and the stop ends at standstill.
Steering is held at its value when the stop started. Pure: time comes in as ``now_ns``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from vigateway.messages import Blinker
from vigateway.safety.filters import finite_float

_NS_PER_S = 1_000_000_000
_MAX_T_NS = 10**18  # about 32 years: any later time is long after standstill


@dataclass(frozen=True, slots=True)
class StopConfig:
    """Smooth-stop parameters: deceleration [m/s^2], jerk [m/s^3], brake hold [m/s^2]."""

    decel_mps2: float = 2.0
    jerk_mps3: float = 1.5
    hold_accel_mps2: float = 1.0

    def __post_init__(self) -> None:
        for name in ("decel_mps2", "jerk_mps3", "hold_accel_mps2"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                msg = f"StopConfig.{name} must be finite and > 0, got {value!r}"
                raise ValueError(msg)


class StopPhase(StrEnum):
    """Where a smooth stop is."""

    DECELERATING = "decelerating"
    HOLDING = "holding"


@dataclass(frozen=True, slots=True)
class StopCommand:
    """What to command at one instant of a smooth stop (vehicle frame: forward positive)."""

    phase: StopPhase
    velocity_mps: float
    accel_mps2: float
    jerk_mps3: float
    front_wheel_angle_rad: float
    blinker: Blinker = Blinker.HAZARD


@dataclass(frozen=True, slots=True)
class _Segment:
    duration_s: float
    jerk_mps3: float


@dataclass(frozen=True, slots=True)
class SmoothStop:
    """A planned smooth stop; build it with :func:`plan_smooth_stop`."""

    start_ns: int
    direction: float
    speed_mps: float
    accel_mps2: float
    front_wheel_angle_rad: float
    hold_accel_mps2: float
    segments: tuple[_Segment, ...]

    @property
    def duration_s(self) -> float:
        """Time from the start to standstill."""
        return sum(s.duration_s for s in self.segments)

    def at(self, now_ns: int) -> StopCommand:
        """The command at ``now_ns`` (times before the start count as the start)."""
        t = max(0, min(now_ns - self.start_ns, _MAX_T_NS)) / _NS_PER_S
        a, s = self.accel_mps2, self.speed_mps
        for seg in self.segments:
            dt = min(t, seg.duration_s)
            s_next = s + a * dt + 0.5 * seg.jerk_mps3 * dt * dt
            a_next = a + seg.jerk_mps3 * dt
            if s_next <= 0:
                break
            if t <= seg.duration_s:
                d = self.direction
                return StopCommand(
                    StopPhase.DECELERATING,
                    d * s_next,
                    d * a_next,
                    d * seg.jerk_mps3,
                    self.front_wheel_angle_rad,
                )
            t -= seg.duration_s
            a, s = a_next, s_next
        # Standstill: brake against the last direction of motion.
        return StopCommand(
            StopPhase.HOLDING,
            0.0,
            -self.direction * self.hold_accel_mps2,
            0.0,
            self.front_wheel_angle_rad,
        )


def plan_smooth_stop(
    config: StopConfig,
    *,
    velocity_mps: float,
    accel_mps2: float,
    front_wheel_angle_rad: float,
    start_ns: int,
) -> SmoothStop:
    """Plan a stop from the measured speed and current acceleration (vehicle frame).

    Non-finite inputs: an unknown speed plans no deceleration phase (brake hold at once, which
    brakes a moving car at ``hold_accel_mps2`` until it stops); an unknown acceleration counts as
    zero; an unknown steering angle is held at zero.
    """
    v = finite_float(velocity_mps)
    a = finite_float(accel_mps2) or 0.0
    steer = finite_float(front_wheel_angle_rad) or 0.0
    if v is None or v == 0:
        direction = -1.0 if a < 0 else 1.0  # the way it was about to move
        return SmoothStop(start_ns, direction, 0.0, 0.0, steer, config.hold_accel_mps2, ())
    direction = math.copysign(1.0, v)
    s0, a0 = abs(v), direction * a
    return SmoothStop(
        start_ns, direction, s0, a0, steer, config.hold_accel_mps2, _segments(config, s0, a0)
    )


def _segments(config: StopConfig, s0: float, a0: float) -> tuple[_Segment, ...]:
    d, j = config.decel_mps2, config.jerk_mps3
    if a0 < 0 and a0 * a0 / (2 * j) >= s0:
        # Braking too hard to ease out before standstill: ease out as far as the speed allows.
        return (_Segment(-a0 / j, j),)
    peak = math.sqrt(j * s0 + a0 * a0 / 2)
    if peak < d:
        # Too slow to reach the full deceleration: ramp to the peak and straight back out.
        return (_Segment((a0 + peak) / j, -j), _Segment(peak / j, j))
    ramp_in = _Segment(abs(a0 + d) / j, -j if a0 > -d else j)
    ramp_in_dv = (d * d - a0 * a0) / (2 * ramp_in.jerk_mps3)
    ramp_out_dv = -d * d / (2 * j)
    hold = (s0 + ramp_in_dv + ramp_out_dv) / d
    return (ramp_in, _Segment(hold, 0.0), _Segment(d / j, j))
