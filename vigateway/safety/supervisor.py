"""The supervisor: when the gateway drives, when it stops the car, and when control comes back.

The phases change on four events, by the table :data:`TRANSITIONS` (``{phase: {event: next}}``;
a pair it does not hold is refused: :class:`~vigateway.safety.transitions.IllegalTransitionError`)::

    WAITING  --COMMAND (the first fresh one)--> ACTIVE
    any      --STOP------------------------------> STOPPING (a stop under way goes on)
    STOPPING --STANDSTILL (the profile's)-------> HOLDING (brake hold, hazards)
    STOPPING/HOLDING --RESUME (the resume rule)--> ACTIVE

What fires them is the condition-triggered part, code beside the table in :meth:`Supervisor.tick`:
no command for ``command_timeout_ms`` while ACTIVE (stop, ``stale_commands``); the vehicle's
reports stale, the bus failing, another node sending our command ids, the vehicle reporting a
fault or a driver override (stop, critical, every tick while it lasts), and the causes given as
``held`` (the plausibility monitor's findings while they last, the emergency latch's until it
is cleared); :meth:`Supervisor.stop` (shutdown, a violation, a failed task). Each cause stops
with its profile (``causes``: comfortable or emergency); a stop under way is planned again only
for a harder one, and keeps its first cause as its reason otherwise.

Resume rule: the condition that caused the stop is gone (a critical one: reports fresh again, the
bus sending again, no foreign sender; nothing held), the stack has sent
``resume_cycles`` commands in a row with no gap longer than ``command_timeout_ms``, and, when
``resume_requires_engage`` (the default), the stack has asked to engage (mode AUTONOMOUS)
after the stop began. After :meth:`Supervisor.require_engage` (the bus was reopened or
recovered from bus-off, the vehicle dropped out: it was disengaged) the engage is required
whatever the setting. A shutdown stop never resumes.

Vehicle reports are not stale before the first of them arrived, until ``startup_timeout_ms``
after the start. Pure: time comes in as ``now_ns``; the stop itself is
:func:`~vigateway.safety.stop.plan_smooth_stop`.

Handing the vehicle back (a shutdown, a failed gateway): :meth:`Supervisor.may_disengage` is
true only at measured standstill (``|v| <= STANDSTILL_MPS``), or once the stop has run for its
planned duration plus ``disengage_after_ms`` (the bound, reported as such by the caller). A
planned profile that reached zero is not a stopped car.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from vigateway.messages import NS_PER_MS
from vigateway.safety.filters import finite_float
from vigateway.safety.stop import SmoothStop, StopCommand, StopConfig, StopPhase, plan_smooth_stop
from vigateway.safety.transitions import next_state

_MAX_PLAN_S = 24 * 3600.0  # a plan longer than a day (an absurd measured speed) counts as a day
STANDSTILL_MPS = 0.1
"""A measured speed at or below this is standstill: the vehicle may be handed back."""


class Phase(StrEnum):
    """What the gateway is doing."""

    WAITING = "waiting"
    ACTIVE = "active"
    STOPPING = "stopping"
    HOLDING = "holding"


class Event(StrEnum):
    """What moves the supervisor from one phase to another."""

    COMMAND = "command"
    """A fresh command was accepted."""
    STOP = "stop"
    """A stop was asked for, or a condition calls for one."""
    STANDSTILL = "standstill"
    """The stop profile reached its hold."""
    RESUME = "resume"
    """The resume rule holds: control goes back to the stack."""


TRANSITIONS: dict[Phase, dict[Event, Phase]] = {
    Phase.WAITING: {Event.COMMAND: Phase.ACTIVE, Event.STOP: Phase.STOPPING},
    Phase.ACTIVE: {Event.COMMAND: Phase.ACTIVE, Event.STOP: Phase.STOPPING},
    Phase.STOPPING: {
        Event.COMMAND: Phase.STOPPING,
        Event.STOP: Phase.STOPPING,
        Event.STANDSTILL: Phase.HOLDING,
        Event.RESUME: Phase.ACTIVE,
    },
    Phase.HOLDING: {
        Event.COMMAND: Phase.HOLDING,
        Event.STOP: Phase.HOLDING,
        Event.RESUME: Phase.ACTIVE,
    },
}
"""The phase after each event, by phase; an event a phase does not list cannot happen there."""


class StopReason(StrEnum):
    """Why the car is being stopped."""

    STALE_COMMANDS = "stale_commands"
    STALE_VEHICLE = "stale_vehicle_reports"
    BUS_ERROR = "bus_error"
    FOREIGN_SENDER = "foreign_sender"
    """Frames with the gateway's own command ids that it did not send (a second sender)."""
    VEHICLE_FAULT = "vehicle_fault"
    """The vehicle reports a fault of its DBW system, or a driver taking over (the platform
    has disengaged it)."""
    EMERGENCY = "emergency_request"
    """The stack or an operator asked for an emergency stop: held until an explicit clear."""
    HEARTBEAT_LOST = "emergency_heartbeat_lost"
    """The external emergency heartbeat fell silent: held until an explicit clear."""
    ACTUATOR_UNRESPONSIVE = "actuator_unresponsive"
    """Asked to accelerate (or to move off), the vehicle does not (the plausibility monitor)."""
    BRAKE_UNRESPONSIVE = "brake_unresponsive"
    """Asked to slow down, the vehicle does not."""
    STEERING_UNRESPONSIVE = "steering_unresponsive"
    """The reported tire angle stays away from the one asked."""
    IMPLAUSIBLE_REPORT = "implausible_report"
    """The reported speed changes faster than any car can."""
    SPEED_MISMATCH = "speed_mismatch"
    """The vehicle's two speed sources (its speed and its wheels') disagree."""
    VIOLATION = "safety_violation"
    DISENGAGE_REQUEST = "disengage_request"
    """The stack asked to disengage a moving car: stopped, then disengaged at standstill."""
    SHUTDOWN = "shutdown"
    GATEWAY_ERROR = "gateway_error"
    """A task of the gateway failed: the last-resort stop, then the process ends."""


FINAL = frozenset({StopReason.SHUTDOWN, StopReason.GATEWAY_ERROR})
"""Stops that never resume: the gateway is ending."""


class StopProfile(StrEnum):
    """How hard a stop brakes: the two of Autoware's minimum-risk manoeuvres."""

    COMFORTABLE = "comfortable"
    EMERGENCY = "emergency"


COMFORTABLE_STOP = StopConfig(decel_mps2=1.0, jerk_mps3=0.3, hold_accel_mps2=1.0)
"""Autoware's comfortable stop operator: -1.0 m/s^2 at 0.3 m/s^3."""
EMERGENCY_STOP = StopConfig(decel_mps2=2.5, jerk_mps3=1.5, hold_accel_mps2=1.0)
"""Autoware's emergency stop operator: -2.5 m/s^2 at 1.5 m/s^3."""

_GENTLE = frozenset(
    {
        StopReason.DISENGAGE_REQUEST,  # nothing is wrong: the stack hands the car back
        StopReason.ACTUATOR_UNRESPONSIVE,  # the car does not speed up; the brake may be sound
        StopReason.SPEED_MISMATCH,  # one speed source is wrong; control is intact
    }
)
DEFAULT_CAUSES: dict[StopReason, StopProfile] = {
    r: StopProfile.COMFORTABLE if r in _GENTLE else StopProfile.EMERGENCY for r in StopReason
}
"""Which profile each cause stops with (the reasons are argued in docs/behaviour.md)."""


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    """The watchdog's settings."""

    command_timeout_ms: float = 200
    resume_cycles: int = 10
    resume_requires_engage: bool = True
    startup_timeout_ms: float = 5000
    profiles: dict[StopProfile, StopConfig] = field(
        default_factory=lambda: {
            StopProfile.COMFORTABLE: COMFORTABLE_STOP,
            StopProfile.EMERGENCY: EMERGENCY_STOP,
        }
    )
    causes: dict[StopReason, StopProfile] = field(default_factory=lambda: dict(DEFAULT_CAUSES))
    """A cause not listed stops with the emergency profile."""
    disengage_after_ms: float = 5000
    """A stop still not at measured standstill this long after its plan ended: hand back."""

    def __post_init__(self) -> None:
        for name in ("command_timeout_ms", "startup_timeout_ms", "disengage_after_ms"):
            if not getattr(self, name) > 0:
                msg = f"SupervisorConfig.{name} must be > 0, got {getattr(self, name)!r}"
                raise ValueError(msg)
        if self.resume_cycles < 1:
            msg = f"SupervisorConfig.resume_cycles must be >= 1, got {self.resume_cycles!r}"
            raise ValueError(msg)
        if set(self.profiles) != set(StopProfile):
            msg = f"SupervisorConfig.profiles must give each of {[str(p) for p in StopProfile]}"
            raise ValueError(msg)

    def profile(self, reason: StopReason) -> StopConfig:
        """The stop profile a cause stops with."""
        return self.profiles[self.causes.get(reason, StopProfile.EMERGENCY)]


def _harder(a: StopConfig, b: StopConfig) -> bool:
    """Whether profile ``a`` stops the car sooner than ``b`` (more deceleration, then jerk)."""
    return (a.decel_mps2, a.jerk_mps3) > (b.decel_mps2, b.jerk_mps3)


@dataclass(frozen=True, slots=True)
class Motion:
    """What the vehicle is doing now: measured speed, the accel and steering being sent."""

    velocity_mps: float = 0.0
    accel_mps2: float = 0.0
    steer_rad: float = 0.0


class Supervisor:
    """Decides, every cycle, whether the stack's command or a safe stop goes out."""

    def __init__(self, config: SupervisorConfig, start_ns: int) -> None:
        self.config = config
        self._start_ns = start_ns
        self._timeout_ns = round(config.command_timeout_ms * NS_PER_MS)
        self._startup_ns = round(config.startup_timeout_ms * NS_PER_MS)
        self._disengage_after_ns = round(config.disengage_after_ms * NS_PER_MS)
        self._phase = Phase.WAITING
        self._reason: StopReason | None = None
        self._stop_plan: SmoothStop | None = None
        self._profile = config.profile(StopReason.EMERGENCY)
        self._last_command_ns: int | None = None
        self._fresh = 0
        self._engaged_since_stop = False
        self._must_engage = False
        self._reports_seen = False
        self._conditions: set[StopReason] = set()
        self._transitions = 0

    @property
    def phase(self) -> Phase:
        """What the gateway is doing."""
        return self._phase

    @property
    def reason(self) -> StopReason | None:
        """Why the car is stopping or held (None while waiting or active)."""
        return self._reason

    @property
    def stop_plan(self) -> SmoothStop | None:
        """The stop under way (set exactly while stopping or holding)."""
        return self._stop_plan

    @property
    def transitions(self) -> int:
        """How many times the phase changed."""
        return self._transitions

    def _fire(self, event: Event) -> None:
        """Move by the table; refuse a pair it does not hold."""
        after = next_state(TRANSITIONS, self._phase, event)
        if after is not self._phase:
            self._phase = after
            self._transitions += 1

    @property
    def critical(self) -> frozenset[StopReason]:
        """The conditions present now (stale reports, a failing bus, an emergency request)."""
        return frozenset(self._conditions)

    def command(self, now_ns: int) -> None:
        """A fresh command was accepted."""
        last = self._last_command_ns
        self._fresh = (
            self._fresh + 1 if last is not None and now_ns - last <= self._timeout_ns else 1
        )
        self._last_command_ns = now_ns
        self._fire(Event.COMMAND)

    def engage(self) -> None:
        """The stack asked to engage."""
        if self._phase in (Phase.STOPPING, Phase.HOLDING):
            self._engaged_since_stop = True

    def require_engage(self) -> None:
        """The vehicle was disengaged behind the stack's back: resume only after an engage."""
        self._must_engage = True
        self._engaged_since_stop = False

    def stop(self, reason: StopReason, now_ns: int, motion: Motion) -> None:
        """Start a safe stop with the profile of its cause.

        A stop under way goes on; a cause with a harder profile plans it again from the motion
        now (the reason becomes that cause), a cause with the same or a gentler profile changes
        nothing but a final reason (shutdown, a failed task), which always takes its place.
        """
        profile = self.config.profile(reason)
        stopping = self._phase in (Phase.STOPPING, Phase.HOLDING)
        harder = not stopping or _harder(profile, self._profile)
        if harder and self._phase is not Phase.HOLDING:
            self._stop_plan = plan_smooth_stop(
                profile,
                velocity_mps=motion.velocity_mps,
                accel_mps2=motion.accel_mps2,
                front_wheel_angle_rad=motion.steer_rad,
                start_ns=now_ns,
            )
        if not stopping:
            self._engaged_since_stop = False
            self._fresh = 0
        self._fire(Event.STOP)
        if self._reason not in FINAL and (harder or reason in FINAL):
            self._reason = reason
        if harder:
            self._profile = profile

    @property
    def profile(self) -> StopConfig | None:
        """The profile of the stop under way (None while waiting or active)."""
        return self._profile if self._stop_plan is not None else None

    def tick(  # noqa: PLR0913 (the state of things, by keyword)
        self,
        now_ns: int,
        motion: Motion,
        *,
        stale_reports: bool,
        reports_seen: bool,
        bus_ok: bool,
        foreign_sender: bool = False,
        vehicle_fault: bool = False,
        held: frozenset[StopReason] = frozenset(),
    ) -> Phase:
        """Take the state of things at ``now_ns``; return the phase to act on.

        ``held``: the other causes present now (what the plausibility monitor finds, what the
        emergency latch holds).
        """
        self._reports_seen = self._reports_seen or reports_seen
        self._conditions.clear()
        started_ns = now_ns - self._start_ns
        if stale_reports and (self._reports_seen or started_ns > self._startup_ns):
            self._conditions.add(StopReason.STALE_VEHICLE)
        if not bus_ok:
            self._conditions.add(StopReason.BUS_ERROR)
        if foreign_sender:
            self._conditions.add(StopReason.FOREIGN_SENDER)
        if vehicle_fault:
            self._conditions.add(StopReason.VEHICLE_FAULT)
        self._conditions.update(held)
        for condition in sorted(self._conditions):
            self.stop(condition, now_ns, motion)
        if self._phase is Phase.ACTIVE:
            assert self._last_command_ns is not None  # noqa: S101 (ACTIVE follows a command)
            if now_ns - self._last_command_ns > self._timeout_ns:
                self.stop(StopReason.STALE_COMMANDS, now_ns, motion)
        if self._phase is Phase.STOPPING and self.stop_command(now_ns).phase is StopPhase.HOLDING:
            self._fire(Event.STANDSTILL)
        if self._phase in (Phase.STOPPING, Phase.HOLDING) and self._may_resume(now_ns):
            self._fire(Event.RESUME)
            self._stop_plan = None
            self._reason = None
            self._must_engage = False
        return self._phase

    def _may_resume(self, now_ns: int) -> bool:
        if self._reason in FINAL or self._conditions:
            return False
        last = self._last_command_ns
        if last is None or now_ns - last > self._timeout_ns:
            return False
        if self._fresh < self.config.resume_cycles:
            return False
        engage_needed = self.config.resume_requires_engage or self._must_engage
        return self._engaged_since_stop or not engage_needed

    def may_disengage(self, now_ns: int, velocity_mps: float) -> bool:
        """Whether the vehicle may be handed back now: measured standstill, or the stop's bound.

        An unknown (non-finite) speed is not standstill.
        """
        v = finite_float(velocity_mps)
        if v is not None and abs(v) <= STANDSTILL_MPS:
            return True
        return self.stop_overdue(now_ns)

    def stop_overdue(self, now_ns: int) -> bool:
        """Whether a stop under way has run past its plan plus ``disengage_after_ms``."""
        plan = self._stop_plan  # set exactly while stopping or holding
        if plan is None:
            return False
        planned_ns = round(min(plan.duration_s, _MAX_PLAN_S) * 1e9)  # never NaN: finite inputs
        return now_ns - plan.start_ns > planned_ns + self._disengage_after_ns

    def stop_command(self, now_ns: int) -> StopCommand:
        """The stop profile's command at ``now_ns`` (only while stopping or holding)."""
        assert self._stop_plan is not None  # noqa: S101 (set by stop())
        return self._stop_plan.at(now_ns)
