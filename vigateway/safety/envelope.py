"""The dynamics envelope: what the vehicle may be asked for at the speed it goes.

A stage of its own after the safety state machine: every TX cycle, the control command that
passed the machine's clamps goes through :meth:`Envelope.step` with the cycle's time and the
vehicle's measured state, and what comes out is what reaches the platform. Every limit is a
:class:`Schedule` over the measured |speed| (Autoware's ``vehicle_cmd_gate`` tables: reference
speeds 0.1, 0.3, 20 and 30 m/s, interpolated linearly and held at the ends); a plain number is a
schedule of one point.

Each quantity is limited by intervals, in a fixed order of precedence:

1. **absolute** bounds at this speed: the tire angle (``steer_rad``) and the lateral
   acceleration ``v^2 |tan d| / L`` (``lat_acc_mps2``) for the angle; ``lon_acc_mps2`` for the
   acceleration; ``speed_mps`` for the target speed;
2. **rates** from the previous output over the step's ``dt``: the angle's (``steer_rate_rps``),
   the lateral acceleration's (``lat_jerk_mps3``), the acceleration's (``lon_jerk_mps3``);
3. **near the vehicle**: the angle within ``steer_diff_rad`` of the measured one.

The output is the command moved into the intersection of all three; where the rates and the
vehicle disagree, the rates win (no jump toward the vehicle); where the absolute bounds at a new
speed and the rates disagree, the absolute bounds win and the output moves as little as it must.

While the vehicle is not engaged the filter follows it: its previous output is the measured
tire angle (and acceleration, when known), so the first engaged output starts there. For
``transition_ms`` after an engage on the move (above ``transition_above_mps``), and after that
until no rate limit acts any more (the stack's command is within reach), the tighter
``transition`` limits apply; they hold back acceleration, never braking. Raw commands (platform
units) have no tire angle here: their steering moves at ``raw_steer_rate_per_s`` and the lateral
envelope does not apply to them.

Pure: times and measurements come in as arguments; no value of any field makes a call raise.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, fields, replace

from vigateway.messages import (
    AckermannControlCommand,
    ControlCommand,
    RawControlCommand,
    VehicleControlCommand,
)

MAX_POINTS = 16
"""A schedule has at most this many breakpoints."""
MAX_STEP_S = 0.1
"""A step longer than this (a stalled cycle) counts as this long: a rate never buys more."""

_NOMINAL_SPEEDS = (0.1, 0.3, 20.0, 30.0)


@dataclass(frozen=True, slots=True)
class Schedule:
    """A limit over the measured |speed|: ``(speed_mps, value)`` breakpoints.

    Linear between breakpoints, held beyond the first and the last. Speeds are finite, at least
    0 and strictly increasing; values finite and above 0; 1 to :data:`MAX_POINTS` points.
    """

    points: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        pts = self.points
        if not 1 <= len(pts) <= MAX_POINTS:
            msg = f"a schedule has 1 to {MAX_POINTS} (speed, value) points, got {len(pts)}"
            raise ValueError(msg)
        for speed, value in pts:
            if not (math.isfinite(speed) and speed >= 0):
                msg = f"a schedule's speeds must be finite and >= 0, got {speed!r}"
                raise ValueError(msg)
            if not (math.isfinite(value) and value > 0):
                msg = f"a schedule's values must be finite and > 0, got {value!r}"
                raise ValueError(msg)
        for (a, _), (b, _) in itertools.pairwise(pts):
            if not a < b:
                msg = f"a schedule's speeds must increase, got {a!r} then {b!r}"
                raise ValueError(msg)

    @classmethod
    def of(cls, *values: float, speeds: tuple[float, ...] = _NOMINAL_SPEEDS) -> Schedule:
        """One value (a constant) or one per reference speed."""
        if len(values) == 1:
            return cls(((0.0, values[0]),))
        return cls(tuple(zip(speeds, values, strict=True)))

    def at(self, speed_mps: float) -> float:
        """The limit at ``|speed_mps|`` (finite)."""
        v = abs(speed_mps)
        pts = self.points
        if v <= pts[0][0]:
            return pts[0][1]
        for (s0, y0), (s1, y1) in itertools.pairwise(pts):
            if v <= s1:
                return y0 + (y1 - y0) * (v - s0) / (s1 - s0)
        return pts[-1][1]

    def peak(self) -> float:
        """The largest value at any speed."""
        return max(value for _, value in self.points)


_MAXIMA: dict[str, float] = {
    # A value past these is no limit at all (a lateral acceleration of 20 m/s^2 is two g).
    "lon_acc_mps2": 20.0,
    "lon_jerk_mps3": 200.0,
    "lat_acc_mps2": 20.0,
    "lat_jerk_mps3": 200.0,
    "steer_rad": 1.5,
    "steer_rate_rps": 10.0,
    "speed_mps": 100.0,
    "steer_diff_rad": 1.5,
    "transition_lon_acc_mps2": 20.0,
    "transition_lon_jerk_mps3": 200.0,
    "transition_lat_acc_mps2": 20.0,
}
"""The largest value each schedule may take."""


@dataclass(frozen=True, slots=True)
class EnvelopeConfig:
    """The envelope's limits; the defaults are Autoware's ``vehicle_cmd_gate`` nominal ones.

    ``steer_diff_rad`` None: the platform reports no tire angle and the output is not kept near
    it. ``wheelbase_m``: the platform's, for the lateral acceleration.
    """

    wheelbase_m: float = 2.7
    lon_acc_mps2: Schedule = field(default_factory=lambda: Schedule.of(5.0, 5.0, 5.0, 4.0))
    lon_jerk_mps3: Schedule = field(default_factory=lambda: Schedule.of(80.0, 5.0, 5.0, 4.0))
    lat_acc_mps2: Schedule = field(default_factory=lambda: Schedule.of(5.0, 5.0, 5.0, 4.0))
    lat_jerk_mps3: Schedule = field(default_factory=lambda: Schedule.of(7.0, 7.0, 7.0, 6.0))
    steer_rad: Schedule = field(default_factory=lambda: Schedule.of(1.0, 1.0, 1.0, 0.8))
    steer_rate_rps: Schedule = field(default_factory=lambda: Schedule.of(1.0, 1.0, 1.0, 0.8))
    speed_mps: Schedule = field(default_factory=lambda: Schedule.of(25.0))
    steer_diff_rad: Schedule | None = field(default_factory=lambda: Schedule.of(1.0, 1.0, 1.0, 0.8))
    transition_ms: float = 2000.0
    transition_above_mps: float = 0.3
    """The transition's limits apply to an engage faster than this (a hand-over on the move);
    from standstill the nominal ones do (their 80 m/s^3 below 0.1 m/s is for pulling away)."""
    transition_lon_acc_mps2: Schedule = field(
        default_factory=lambda: Schedule.of(1.0, 0.9, speeds=(20.0, 30.0))
    )
    transition_lon_jerk_mps3: Schedule = field(
        default_factory=lambda: Schedule.of(0.5, 0.4, speeds=(20.0, 30.0))
    )
    transition_lat_acc_mps2: Schedule = field(
        default_factory=lambda: Schedule.of(2.0, 1.8, speeds=(20.0, 30.0))
    )
    raw_steer_rate_per_s: float = 200.0
    """Raw steering [platform units per second]: full range in a second at the default +/-100."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _MAXIMA:
                if value is None and f.name == "steer_diff_rad":
                    continue
                if not isinstance(value, Schedule):
                    msg = f"EnvelopeConfig.{f.name} must be a Schedule, got {value!r}"
                    raise ValueError(msg)
                if value.peak() > _MAXIMA[f.name]:
                    msg = (
                        f"EnvelopeConfig.{f.name} must be at most {_MAXIMA[f.name]:g}, "
                        f"got {value.peak()!r}"
                    )
                    raise ValueError(msg)
        for name, low, top in (
            ("wheelbase_m", 0.1, 20.0),
            ("transition_ms", 0.0, 600_000.0),
            ("transition_above_mps", 0.0, 100.0),
            ("raw_steer_rate_per_s", 0.001, 100_000.0),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                msg = f"EnvelopeConfig.{name} must be a number, got {value!r}"
                raise ValueError(msg)
            if not (math.isfinite(value) and low <= value <= top):
                msg = (
                    f"EnvelopeConfig.{name} must be finite, from {low:g} to {top:g}, got {value!r}"
                )
                raise ValueError(msg)


@dataclass(frozen=True, slots=True)
class Measured:
    """What the vehicle reports this step: speed, tire angles (None: not reported), accel."""

    speed_mps: float = 0.0
    tire_angle_rad: float | None = None
    rear_angle_rad: float | None = None
    accel_mps2: float | None = None


@dataclass(frozen=True, slots=True)
class Limited:
    """One limit that acted this step: which, on what, the value asked for and the one sent."""

    limit: str
    field: str
    requested: float
    applied: float


LIMITS = (
    "steer_limit",
    "lateral_acceleration",
    "angle_rate",
    "lateral_jerk",
    "steer_diff",
    "longitudinal_acceleration",
    "longitudinal_jerk",
    "speed_limit",
)
"""Every name :attr:`Limited.limit` takes."""

_RATES = frozenset({"angle_rate", "lateral_jerk", "longitudinal_jerk"})


@dataclass(slots=True)
class _Bounds:
    """An interval with the name of the limit behind each end."""

    lo: float = -math.inf
    lo_by: str = ""
    hi: float = math.inf
    hi_by: str = ""

    def cap(self, lo: float, hi: float, name: str) -> None:
        """Narrow to ``[lo, hi]`` (an end that does not narrow keeps its name)."""
        if lo > self.lo:
            self.lo, self.lo_by = lo, name
        if hi < self.hi:
            self.hi, self.hi_by = hi, name

    def empty(self) -> bool:
        return self.lo > self.hi

    def meet(self, other: _Bounds) -> _Bounds:
        """The intersection of both."""
        lo, lo_by = (other.lo, other.lo_by) if other.lo > self.lo else (self.lo, self.lo_by)
        hi, hi_by = (other.hi, other.hi_by) if other.hi < self.hi else (self.hi, self.hi_by)
        return _Bounds(lo, lo_by, hi, hi_by)

    def place(self, value: float) -> tuple[float, str]:
        """``value`` moved into the interval, and the limit that moved it ("" if none)."""
        if value > self.hi:
            return self.hi, self.hi_by
        if value < self.lo:
            return self.lo, self.lo_by
        return value, ""


def _settle(
    target: float, prev: float, absolute: _Bounds, rate: _Bounds, near: _Bounds
) -> tuple[float, str]:
    """The output within the absolute bounds, then the rates, then near the vehicle."""
    limited = absolute.meet(rate)
    if limited.empty():
        # The absolute bounds moved past the rates (the speed rose): move as little as needed.
        return absolute.place(prev)
    close = limited.meet(near)
    if close.empty():
        # The vehicle is beyond reach: go toward it at the rates (near lies wholly on one side,
        # so any point of it is placed at the end of ``limited`` that faces it).
        value, _ = limited.place(near.lo)
        return value, "steer_diff"
    return close.place(target)


@dataclass(frozen=True, slots=True)
class _Step:
    """One step's inputs: its length, the measured speed and state, and the limits found."""

    dt: float
    v: float
    measured: Measured
    found: list[Limited]


class Envelope:
    """The dynamics envelope's state for one gateway: the previous output and the engage."""

    def __init__(self, config: EnvelopeConfig | None = None) -> None:
        self.config = config if config is not None else EnvelopeConfig()
        self._angle = 0.0
        self._rear = 0.0
        self._accel = 0.0
        self._raw_front = 0
        self._raw_rear = 0
        self._speed_mps = 0.0
        self._last_ns: int | None = None
        self._engaged_ns: int | None = None
        self._transition = False
        self._acting: frozenset[str] = frozenset()

    @property
    def in_transition(self) -> bool:
        """Whether the transition limits applied at the last step."""
        return self._transition

    def step(
        self, command: ControlCommand, now_ns: int, measured: Measured, *, engaged: bool
    ) -> tuple[ControlCommand, tuple[Limited, ...]]:
        """The command to send now, and each limit that acted on it.

        ``command`` has passed the safety state machine (its values are finite). While not
        ``engaged`` it passes as it is (nothing moves the vehicle) and the filter follows
        ``measured``.
        """
        dt = 0.0 if self._last_ns is None else min(max(now_ns - self._last_ns, 0) / 1e9, MAX_STEP_S)
        self._last_ns = now_ns
        if not engaged:
            self._follow(measured)
            return command, ()
        if self._engaged_ns is None:
            self._engaged_ns = now_ns
            speed = abs(measured.speed_mps)
            self._transition = not speed <= self.config.transition_above_mps  # NaN: moving
        found: list[Limited] = []
        out = self._shape(command, dt, measured, found)
        elapsed_ms = (now_ns - self._engaged_ns) / 1e6
        if self._transition and elapsed_ms >= self.config.transition_ms:
            self._transition = any(f.limit in _RATES for f in found)
        return out, tuple(found)

    def acting_changed(self, found: tuple[Limited, ...]) -> frozenset[str] | None:
        """The set of limits acting, when it differs from the last call's (for one log line)."""
        now = frozenset(f.limit for f in found)
        if now == self._acting:
            return None
        self._acting = now
        return now

    # --- following the vehicle ------------------------------------------------------------------

    def _follow(self, m: Measured) -> None:
        self._engaged_ns = None
        self._transition = False
        if math.isfinite(m.speed_mps):
            self._speed_mps = m.speed_mps
        if m.tire_angle_rad is not None and math.isfinite(m.tire_angle_rad):
            self._angle = m.tire_angle_rad
        if m.rear_angle_rad is not None and math.isfinite(m.rear_angle_rad):
            self._rear = m.rear_angle_rad
        accel = m.accel_mps2
        self._accel = accel if accel is not None and math.isfinite(accel) else 0.0

    # --- shaping --------------------------------------------------------------------------------

    def _shape(
        self, command: ControlCommand, dt: float, m: Measured, found: list[Limited]
    ) -> ControlCommand:
        if math.isfinite(m.speed_mps):
            self._speed_mps = m.speed_mps
        st = _Step(dt, self._speed_mps, m, found)  # a speed it cannot read: the last it could
        match command:
            case AckermannControlCommand():
                lat, lon = command.lateral, command.longitudinal
                angle = self._front(lat.steering_tire_angle, st)
                accel = self._longitudinal(lon.acceleration, st)
                speed = self._speed(lon.speed, st)
                return replace(
                    command,
                    lateral=replace(lat, steering_tire_angle=angle),
                    longitudinal=replace(lon, acceleration=accel, speed=speed),
                )
            case VehicleControlCommand():
                before = self._angle
                angle = self._front(command.front_wheel_angle_rad, st)
                rear = self._rear_axle(command.rear_wheel_angle_rad, before, st)
                accel = self._longitudinal(command.long_accel_mps2, st)
                speed = self._speed(command.velocity_mps, st)
                return replace(
                    command,
                    front_wheel_angle_rad=angle,
                    rear_wheel_angle_rad=rear,
                    long_accel_mps2=accel,
                    velocity_mps=speed,
                )
            case RawControlCommand():
                front = self._raw(command.front_steer, self._raw_front, "front_steer", st)
                rear = self._raw(command.rear_steer, self._raw_rear, "rear_steer", st)
                self._raw_front, self._raw_rear = front, rear
                return replace(command, front_steer=front, rear_steer=rear)
            case _:
                # High-level: the intake turns these into Ackermann commands before the state
                # machine, so none reaches here but as one.
                return command

    def _front(self, target: float, st: _Step) -> float:
        other = math.tan(self._rear)
        settled = self._axle(target, self._angle, other, 0.0, st, st.measured.tire_angle_rad)
        self._angle = _report(settled, target, "steering_tire_angle", st)
        return self._angle

    def _rear_axle(self, target: float, before: float, st: _Step) -> float:
        front = math.tan(self._angle)
        shift = front - math.tan(before)
        settled = self._axle(target, self._rear, front, shift, st, st.measured.rear_angle_rad)
        self._rear = _report(settled, target, "rear_wheel_angle_rad", st)
        return self._rear

    def _axle(  # noqa: PLR0913, PLR0917 (one axle's inputs)
        self,
        target: float,
        prev: float,
        other_tan: float,
        shift: float,
        st: _Step,
        measured: float | None,
    ) -> tuple[float, str]:
        """One axle's angle, the other axle's tangent given.

        The path's curvature is ``|tan d - other_tan| / L``; ``shift`` is how far the other
        axle's tangent moved in this step (the lateral jerk is the curvature's change, both
        axles together).
        """
        cfg, v = self.config, st.v
        lat_acc = (cfg.transition_lat_acc_mps2 if self._transition else cfg.lat_acc_mps2).at(v)
        absolute, rate, near = _Bounds(), _Bounds(), _Bounds()
        steer = cfg.steer_rad.at(v)
        absolute.cap(-steer, steer, "steer_limit")
        rate_step = cfg.steer_rate_rps.at(v) * st.dt
        rate.cap(prev - rate_step, prev + rate_step, "angle_rate")
        v2 = v * v
        if v2 > 0:
            reach = lat_acc * cfg.wheelbase_m / v2
            absolute.cap(
                math.atan(other_tan - reach), math.atan(other_tan + reach), "lateral_acceleration"
            )
            jerk = cfg.lat_jerk_mps3.at(v) * st.dt * cfg.wheelbase_m / v2
            centre = math.tan(prev) + shift
            rate.cap(math.atan(centre - jerk), math.atan(centre + jerk), "lateral_jerk")
        diff = cfg.steer_diff_rad
        if diff is not None and measured is not None and math.isfinite(measured):
            d = diff.at(v)
            near.cap(measured - d, measured + d, "steer_diff")
        return _settle(target, prev, absolute, rate, near)

    def _longitudinal(self, target: float, st: _Step) -> float:
        cfg, prev, v = self.config, self._accel, st.v
        # The transition's limits hold back acceleration, never braking.
        rising = self._transition and target > prev
        top = (cfg.transition_lon_acc_mps2 if self._transition else cfg.lon_acc_mps2).at(v)
        jerk = (cfg.transition_lon_jerk_mps3 if rising else cfg.lon_jerk_mps3).at(v) * st.dt
        absolute, rate = _Bounds(), _Bounds()
        absolute.cap(-cfg.lon_acc_mps2.at(v), top, "longitudinal_acceleration")
        rate.cap(prev - jerk, prev + jerk, "longitudinal_jerk")
        settled = _settle(target, prev, absolute, rate, _Bounds())
        self._accel = _report(settled, target, "acceleration", st)
        return self._accel

    def _speed(self, target: float, st: _Step) -> float:
        top = self.config.speed_mps.at(st.v)
        bounds = _Bounds()
        bounds.cap(-top, top, "speed_limit")
        return _report(bounds.place(target), target, "speed", st)

    def _raw(self, target: int, prev: int, name: str, st: _Step) -> int:
        step = self.config.raw_steer_rate_per_s * st.dt
        # Whole units, never past the rate: rounded toward the previous value.
        value = min(max(target, math.ceil(prev - step)), math.floor(prev + step))
        if value != target:
            st.found.append(Limited("angle_rate", name, target, value))
        return value


def _report(settled: tuple[float, str], target: float, name: str, st: _Step) -> float:
    """The settled value; a limit that moved it is recorded."""
    value, by = settled
    if by and value != target:
        st.found.append(Limited(by, name, target, value))
    return value
