"""A simulated drive-by-wire vehicle: pure, stepped by the caller with ``dt``.

Kinematic bicycle (``yaw_rate = v tan(steer) / wheelbase``); acceleration and steering follow
their commands through a first-order lag with rate limits (jerk, steering rate); gear changes
take ``gear_shift_s`` and only happen at standstill; lights, wipers, horn and hand brake follow
their commands after ``body_delay_s``. The DBW system is engaged while the gateway asks for it
and no driver override is active; fuel drains slowly with distance.

Longitudinal control, by what the commands carry: a target speed is tracked by a proportional
controller within ``max_accel_mps2`` / ``max_decel_mps2`` and, when an acceleration comes with it,
within that acceleration's magnitude; an acceleration alone is followed as it is; raw throttle
and brake percentages scale the limits.
Accelerations are in the vehicle frame (forward positive); the gear bounds the motion: no
backwards motion in Drive or Low, no forwards motion in Reverse, none at all in Park.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from vigateway.messages import Blinker, Gear, Headlight, Wiper

_STANDSTILL_MPS = 0.05
_MIN_TRACKING_DECEL_MPS2 = 1.0


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Physical parameters of the simulated vehicle."""

    wheelbase_m: float = 2.8
    wheel_radius_m: float = 0.33
    accel_tau_s: float = 0.15
    max_jerk_mps3: float = 20.0
    max_accel_mps2: float = 4.0
    max_decel_mps2: float = 8.0
    speed_gain_per_s: float = 1.5
    steer_tau_s: float = 0.05
    max_steer_rad: float = 0.6
    max_steer_rate_radps: float = 1.0
    gear_shift_s: float = 0.5
    body_delay_s: float = 0.2
    fuel_pct: float = 75.0
    fuel_per_km_pct: float = 0.5


@dataclass(slots=True)
class Commands:
    """The latest commands the vehicle decoded (None: never commanded)."""

    accel_mps2: float | None = None
    speed_mps: float | None = None
    steer_rad: float | None = None
    throttle_pct: float | None = None
    brake_pct: float | None = None
    raw_steer_pct: float | None = None
    gear: int = Gear.NO_COMMAND
    blinker: int = Blinker.NO_COMMAND
    headlight: int = Headlight.NO_COMMAND
    wiper: int = Wiper.NO_COMMAND
    horn: bool | None = None
    hand_brake: bool | None = None


@dataclass(slots=True)
class _Pending:
    value: int | bool
    due_s: float


@dataclass(slots=True)
class VehicleModel:
    """State of the simulated vehicle; advance it with :meth:`step`."""

    params: VehicleParams = field(default_factory=VehicleParams)
    t_s: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    velocity_mps: float = 0.0
    accel_mps2: float = 0.0
    steer_rad: float = 0.0
    gear: int = Gear.PARK
    blinker: int = Blinker.OFF
    headlight: int = Headlight.OFF
    wiper: int = Wiper.OFF
    horn: bool = False
    hand_brake: bool = False
    fuel_pct: float = 75.0
    engage_requested: bool = False
    driver_override: bool = False
    stuck_gear: bool = False
    """Fault injection: the transmission ignores gear requests."""
    unresponsive: bool = False
    """Fault injection: engaged and reporting as ever, but neither drive, brake nor steering
    follow their commands (the car coasts, its wheel held)."""
    steering_unresponsive: bool = False
    """Fault injection: the steering alone ignores its commands (held where it is)."""
    speed_mismatch: bool = False
    """Fault injection: the wheel-speed sensors read twice the speed (the vehicle's own speed
    stays true), as a wrong tyre size or a failing sensor would."""
    commands: Commands = field(default_factory=Commands)
    _pending: dict[str, _Pending] = field(default_factory=dict)

    @property
    def dbw_engaged(self) -> bool:
        """Whether the DBW system has control."""
        return self.engage_requested and not self.driver_override

    def command_body(self, name: str, value: int | bool) -> None:
        """Ask for a gear, light, wiper, horn or hand-brake state (NO_COMMAND is ignored)."""
        if isinstance(value, int) and not isinstance(value, bool) and value == 0:
            return
        if name == "gear" and self.stuck_gear:
            return
        current = getattr(self, name)
        pending = self._pending.get(name)
        if value == current:
            self._pending.pop(name, None)
        elif pending is None or pending.value != value:
            delay = self.params.gear_shift_s if name == "gear" else self.params.body_delay_s
            self._pending[name] = _Pending(value, self.t_s + delay)

    def _desired_accel(self) -> float:
        p, c = self.params, self.commands
        if not self.dbw_engaged or self.unresponsive:
            return 0.0
        if c.speed_mps is not None:
            return self._speed_mode_accel(c.speed_mps, c.accel_mps2)
        if c.accel_mps2 is not None:
            return c.accel_mps2
        if c.throttle_pct is not None or c.brake_pct is not None:
            drive = (c.throttle_pct or 0.0) / 100 * p.max_accel_mps2
            brake = (c.brake_pct or 0.0) / 100 * p.max_decel_mps2
            direction = -1.0 if self.gear == Gear.REVERSE else 1.0
            moving = math.copysign(1.0, self.velocity_mps) if self.velocity_mps else direction
            return direction * drive - moving * brake
        return 0.0

    def _speed_mode_accel(self, speed_mps: float, accel_mps2: float | None) -> float:
        p = self.params
        target = -abs(speed_mps) if self.gear == Gear.REVERSE else abs(speed_mps)
        limit = p.max_decel_mps2 if accel_mps2 is None else max(abs(accel_mps2), 0.1)
        if target == 0:
            # A stop (or a brake hold): brake at the commanded rate until standstill.
            if self.velocity_mps == 0:
                return 0.0
            return -math.copysign(min(limit, p.max_decel_mps2), self.velocity_mps)
        a = p.speed_gain_per_s * (target - self.velocity_mps)
        if accel_mps2 is not None:
            # The commanded acceleration bounds how hard the speed is tracked; towards a lower
            # speed the vehicle brakes at least gently, however little deceleration is asked.
            slowing = abs(target) < abs(self.velocity_mps)
            bound = max(limit, _MIN_TRACKING_DECEL_MPS2) if slowing else limit
            a = min(max(-bound, a), bound)
        return min(max(-p.max_decel_mps2, a), p.max_accel_mps2)

    def _desired_steer(self) -> float:
        c = self.commands
        if not self.dbw_engaged or self.unresponsive or self.steering_unresponsive:
            return self.steer_rad
        if c.steer_rad is not None:
            return c.steer_rad
        if c.raw_steer_pct is not None:
            return c.raw_steer_pct / 100 * self.params.max_steer_rad
        return self.steer_rad

    def step(self, dt_s: float) -> None:
        """Advance the vehicle by ``dt_s`` seconds."""
        if dt_s <= 0:
            return
        p = self.params
        self.t_s += dt_s
        # Longitudinal: lag towards the demand, within the jerk limit.
        target = self._desired_accel()
        lagged = self.accel_mps2 + (target - self.accel_mps2) * (
            1 - math.exp(-dt_s / p.accel_tau_s)
        )
        step = p.max_jerk_mps3 * dt_s
        self.accel_mps2 = min(max(self.accel_mps2 - step, lagged), self.accel_mps2 + step)
        v = self.velocity_mps + self.accel_mps2 * dt_s
        if self.gear == Gear.PARK or self.hand_brake:
            v = 0.0
        elif self.gear in (Gear.DRIVE, Gear.LOW):
            v = max(v, 0.0)
        elif self.gear == Gear.REVERSE:
            v = min(v, 0.0)
        self.velocity_mps = v
        # Lateral: lag and rate limit, within the steering range.
        demand = min(max(-p.max_steer_rad, self._desired_steer()), p.max_steer_rad)
        lagged = self.steer_rad + (demand - self.steer_rad) * (1 - math.exp(-dt_s / p.steer_tau_s))
        step = p.max_steer_rate_radps * dt_s
        self.steer_rad = min(max(self.steer_rad - step, lagged), self.steer_rad + step)
        # Kinematic bicycle.
        self.yaw_rad += v * math.tan(self.steer_rad) / p.wheelbase_m * dt_s
        self.x_m += v * math.cos(self.yaw_rad) * dt_s
        self.y_m += v * math.sin(self.yaw_rad) * dt_s
        self.fuel_pct = max(0.0, self.fuel_pct - abs(v) * dt_s / 1000 * p.fuel_per_km_pct)
        # Body and gear requests that have waited long enough.
        for name, pending in list(self._pending.items()):
            if pending.due_s > self.t_s:
                continue
            if name == "gear" and abs(self.velocity_mps) > _STANDSTILL_MPS:
                continue  # a gear only changes at standstill
            setattr(self, name, pending.value)
            del self._pending[name]

    @property
    def wheel_speed_radps(self) -> float:
        """Wheel speed (all four alike: no slip in this model; twice it with the fault)."""
        factor = 2.0 if self.speed_mismatch else 1.0
        return factor * self.velocity_mps / self.params.wheel_radius_m
