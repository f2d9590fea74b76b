"""The node's decisions, with no I/O: admission, the TX decision, received frames, the hand-back.

Synchronous and driven by events, each with its time as an argument, in h11's manner: the
asyncio :class:`~vigateway.node.gateway.Gateway` owns the tasks, the timers and the sockets and
calls in here when something happens; what the core decides goes out through the parts it was
given (the platform sends its frames through its sender, the reporter publishes, the watchdog
ticks the supervisor). So every rule of the node runs the same in a test that calls it with the
times it likes as in the running gateway.

- :meth:`NodeCore.admit`: a command of either link through the screen (a mode request that
  changes nothing is free; a budget for every sender together) and the intake, then acted on;
- :meth:`NodeCore.tx`: one TX cycle's decision (the stack's command, the stop, or neutral), the
  dynamics envelope, the frames;
- :meth:`NodeCore.frame`: a frame from the bus, and the vehicle dropping out of by-wire;
- :meth:`NodeCore.recovered`: the bus is back (disengage: control returns after an engage);
- :meth:`NodeCore.needs_stop` and :meth:`NodeCore.may_hand_back`: the one hand-back rule.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, Protocol

import structlog

from vigateway.config import Config
from vigateway.errors import ConfigError
from vigateway.messages import (
    EMERGENCY_MESSAGES,
    AckermannControlCommand,
    ControlCommand,
    Emergency,
    EmergencyClear,
    EmergencyHeartbeat,
    EmergencyRequest,
    Mode,
    ModeChangeRequest,
    VehicleControlCommand,
    VehicleStateCommand,
    ViFeature,
)
from vigateway.platforms.interface import PlatformInterface, PlatformStatus
from vigateway.safety import DbwState, SafetyStateMachine
from vigateway.safety.emergency import ClearRefused, EmergencyConfig, EmergencyLatch
from vigateway.safety.envelope import Envelope, EnvelopeConfig, Limited, Measured
from vigateway.safety.filters import Derivative
from vigateway.safety.intake import Intake, IntakeConfig, Message, RejectCode, Rejected
from vigateway.safety.plausibility import Observed, PlausibilityMonitor
from vigateway.safety.rate import TokenBucket
from vigateway.safety.state_machine import Finding
from vigateway.safety.supervisor import (
    DEFAULT_CAUSES,
    Motion,
    Phase,
    StopReason,
    Supervisor,
    SupervisorConfig,
)

if TYPE_CHECKING:  # the frames' type only: the core never touches a bus
    from can import Message as Frame

_ACCEL_ESTIMATE_HZ = 2.0
"""The corner of the measured speed's derivative: the acceleration the envelope starts from."""
_STOPPED = frozenset({Phase.STOPPING, Phase.HOLDING})
_WHEELS = tuple(f"wheel_speed_{w}_radps" for w in ("fl", "fr", "rl", "rr"))
"""The wheel speeds a platform reports among its extras (rad/s)."""
_COUNTED = frozenset({RejectCode.OLD_DATA, RejectCode.OUT_OF_ORDER, RejectCode.FUTURE_STAMP})


class Guard(Protocol):
    """What the core tells the bus guard (:class:`~vigateway.node.busguard.BusGuard`)."""

    def cycle(self, *, failed: bool) -> None:
        """A TX cycle ran (its send failed: ``failed``)."""
        ...  # pragma: no cover - a protocol

    def error_frame(self, frame: Frame, now_ns: int) -> None:
        """An error frame arrived."""
        ...  # pragma: no cover - a protocol

    def foreign_frame(self, frame: Frame, now_ns: int) -> None:
        """A frame with one of our command ids that we did not send."""
        ...  # pragma: no cover - a protocol


class Reports(Protocol):
    """What the core tells the reporter (:class:`~vigateway.node.reporting.Reporter`)."""

    def findings(self, findings: tuple[Finding, ...]) -> None:
        """The safety state machine's findings of one pass."""
        ...  # pragma: no cover - a protocol

    def limited(self, found: tuple[Limited, ...], changed: frozenset[str] | None) -> None:
        """What the envelope limited this cycle (and what it acts on now, if that changed)."""
        ...  # pragma: no cover - a protocol

    def take_reports(self) -> None:
        """The platform may hold new reports."""
        ...  # pragma: no cover - a protocol

    def publish_status(self) -> None:
        """The status to everyone."""
        ...  # pragma: no cover - a protocol

    def publish(self, obj: dict[str, object]) -> None:
        """One report to every link."""
        ...  # pragma: no cover - a protocol


class Ticks(Protocol):
    """What the core asks of the watchdog (:class:`~vigateway.node.watchdog.Watchdog`)."""

    implausible: frozenset[StopReason]
    """What the plausibility monitor finds now."""

    def tick(self, now_ns: int) -> Phase:
        """The state of things to the supervisor; the phase to act on."""
        ...  # pragma: no cover - a protocol

    def tx_ran(self, now_ns: int) -> None:
        """A TX cycle ran."""
        ...  # pragma: no cover - a protocol


def supervisor_config(config: Config) -> SupervisorConfig:
    """The supervisor's settings from ``[watchdog]`` and ``[stop]``."""
    wd = config.watchdog
    return SupervisorConfig(
        command_timeout_ms=wd.command_timeout_ms,
        resume_cycles=wd.resume_cycles,
        resume_requires_engage=wd.resume_requires_engage,
        startup_timeout_ms=wd.startup_timeout_ms,
        profiles=config.stop.profiles(),
        causes=DEFAULT_CAUSES | config.stop.causes,
        disengage_after_ms=wd.disengage_after_ms,
    )


def intake_config(config: Config, platform: PlatformInterface) -> IntakeConfig:
    """The intake's settings from ``[node]``, for what the platform supports."""
    node = config.node
    return IntakeConfig(
        control_kind=node.control_command,
        features=config.features & platform.features(),
        max_age_ms=node.max_command_age_ms,
        max_future_ms=node.max_command_future_ms,
        accel_filter_hz=node.accel_filter_hz,
        steer_filter_hz=node.steer_filter_hz,
        high_level_gain_per_s=node.high_level_gain_per_s,
        wheelbase_m=platform.wheelbase_m,
    )


def envelope_config(config: Config, platform: PlatformInterface) -> EnvelopeConfig:
    """The config's envelope for this platform.

    The platform's wheelbase; no distance to a measured angle where the vehicle reports none.
    """
    envelope = config.envelope
    steer_diff = envelope.steer_diff_rad
    if not platform.measures("odometry.front_wheel_angle_rad"):
        steer_diff = None
    try:
        return replace(envelope, wheelbase_m=platform.wheelbase_m, steer_diff_rad=steer_diff)
    except ValueError as err:
        where = str(config.path) if config.path else None
        msg = str(err).removeprefix("EnvelopeConfig.")
        raise ConfigError(msg, path=where, key="platform.wheelbase_m") from err


def intake_budgets(rate_hz: float, start_ns: int) -> dict[str, TokenBucket]:
    """The intake's work for every sender and link together, one budget per kind.

    Control commands, and the stack's requests (state commands, mode changes): a flood of one
    kind never starves the other.
    """
    burst = max(10.0, rate_hz / 50)
    return {kind: TokenBucket(rate_hz, burst, start_ns) for kind in ("control", "request")}


class NodeCore:
    """The safety core's parts as the node uses them, and the rules between them."""

    def __init__(
        self,
        config: Config,
        platform: PlatformInterface,
        *,
        start_ns: int,
        counts: Counter[str],
        on_fresh: Callable[[int], None],
    ) -> None:
        self.config = config
        self.platform = platform
        self.counts = counts
        self.on_fresh = on_fresh
        """Told each admitted control command's arrival (the shell arms its expiry, prompts TX)."""
        self.log = structlog.get_logger("vigateway")
        safety = config.safety
        self.sm = SafetyStateMachine(safety.state_machine, safety.on_violation, safety.raise_on)
        self.supervisor = Supervisor(supervisor_config(config), start_ns)
        self.intake = Intake(intake_config(config, platform), self.sm)
        self.features = self.intake.config.features
        self.envelope = Envelope(envelope_config(config, platform))
        self.monitor = PlausibilityMonitor(config.plausibility)
        heartbeat_ms = config.emergency.heartbeat_timeout_ms
        self.latch = EmergencyLatch(EmergencyConfig(heartbeat_ms), start_ns)
        """The emergency stop that holds until an explicit clear (the watchdog reads it)."""
        self._refusal_said: ClearRefused | None = None
        self._accel_now: float | None = None
        """The acceleration measured from the reported speed, as of the last cycle."""
        self.budgets = intake_budgets(config.node.max_intake_hz, start_ns)
        self.sent_motion = Motion()
        """What the last frame asked of the vehicle (a stop starts from it)."""
        self.tx_started = False
        """Set when the first frame was sent: before it, a failure leaves the bus untouched."""
        self._measured_accel = Derivative(_ACCEL_ESTIMATE_HZ)
        self._steer_measured = tuple(
            platform.measures(f"odometry.{axle}_wheel_angle_rad") for axle in ("front", "rear")
        )
        self._last_mode_request: Mode | None = None
        self._disengage_pending = False
        """The stack asked to disengage a moving car: the stop runs, the disengage waits."""
        self._pending_arrival_ns: int | None = None
        self.tap: Callable[[str, object], None] | None = None
        """Told each message screened (``received``) and each command sent (``sent_control``,
        ``sent_state``): a recorder's."""
        self.guard: Guard | None = None
        self.reports: Reports | None = None
        self.watchdog: Ticks | None = None

    def attach(self, *, guard: Guard, reports: Reports, watchdog: Ticks) -> None:
        """The parts built on the core's own (they read its supervisor and state machine)."""
        self.guard, self.reports, self.watchdog = guard, reports, watchdog

    # --- admission -----------------------------------------------------------------------------

    def admit(
        self, message: Message | Emergency, arrived_ns: int, *, clock_offset_ns: int | None = None
    ) -> Rejected | None:
        """A command of any link, screened, through the intake and acted on; why not, if not."""
        screened = self.screen(message, arrived_ns)
        if screened is False:
            assert not isinstance(message, EMERGENCY_MESSAGES)  # noqa: S101 (the screen's)
            return self.intake_pass(message, arrived_ns, clock_offset_ns=clock_offset_ns)
        return None if screened is True else screened

    def screen(self, message: Message | Emergency, now_ns: int) -> Rejected | bool:
        """Before the intake: True when done already, a refusal, or False: to the intake.

        The emergency stop's messages are done here, whatever the budget; a mode request that
        changes nothing is done at no cost; the rest come within the intake's budget
        (``node.max_intake_hz``, every sender and link together, control commands and requests
        each their own), else they are refused ``busy``.
        """
        if self.tap is not None:
            self.tap("received", message)
        match message:
            case EmergencyRequest():
                self.emergency(message.emergency, now_ns)
                return True
            case EmergencyClear():
                return self.clear_emergency(now_ns) or True
            case EmergencyHeartbeat():
                self.latch.heartbeat(now_ns)
                self.counts["emergency_heartbeats"] += 1
                return True
        if isinstance(message, ModeChangeRequest) and self._unchanged(message.mode):
            self.counts["mode_change_repeated"] += 1
            return True
        request = isinstance(message, (ModeChangeRequest, VehicleStateCommand))
        kind = "request" if request else "control"
        if self.budgets[kind].take(now_ns):
            return False
        self.counts[f"intake_busy_{kind}"] += 1
        rate = self.config.node.max_intake_hz
        return Rejected(RejectCode.BUSY, f"more than {rate:g} {kind}s a second from all")

    def intake_pass(
        self, message: Message, arrived_ns: int, *, clock_offset_ns: int | None = None
    ) -> Rejected | None:
        """One message through the intake (screened before), acted on; why not, if refused.

        ``clock_offset_ns``: realtime minus monotonic at the arrival, when the stack stamps on
        CLOCK_REALTIME.
        """
        result = self.intake.accept(message, arrived_ns, clock_offset_ns=clock_offset_ns)
        assert self.reports is not None  # noqa: S101 (attached before the first message)
        self.reports.findings(self.intake.findings)
        if isinstance(result, Rejected):
            self._rejected(result, arrived_ns)
            return result
        if result.unstamped:
            self.counts["unstamped"] += 1
        if result.mode is not None:
            self._mode_change(result.mode, arrived_ns)
        elif result.fresh:
            self.supervisor.command(arrived_ns)
            self._pending_arrival_ns = arrived_ns
            self.on_fresh(arrived_ns)
        return None

    def _unchanged(self, mode: Mode) -> bool:
        """A mode request the same as the last one, with the vehicle already where it asks."""
        if mode != self._last_mode_request or self.intake.closed:
            return False
        if mode == Mode.AUTONOMOUS:
            return self.platform.engaged and self.supervisor.phase not in _STOPPED
        return self._disengage_pending or not self.platform.engaged

    def _rejected(self, result: Rejected, now_ns: int) -> None:
        if result.code in _COUNTED:
            self.counts[str(result.code)] += 1
        if result.code is RejectCode.SAFETY_VIOLATION:
            self.counts["violations"] += 1
            if self.config.node.on_violation_action == "stop":
                self.supervisor.stop(StopReason.VIOLATION, now_ns, self.sent_motion)

    def _mode_change(self, mode: Mode, now_ns: int) -> None:
        if mode == Mode.MANUAL and self._stop_before_disengage(now_ns):
            mode_now = None  # disengaged at standstill, by the TX cycle
        else:
            mode_now = mode
            self._disengage_pending = False  # an engage withdraws a disengage under way
        if mode_now is not None:
            self.platform.handle_mode_change_request(mode_now)
        if mode == Mode.AUTONOMOUS:
            self.supervisor.engage()
        if mode != self._last_mode_request:  # one line per change of the request
            self._last_mode_request = mode
            self.log.info("mode_change_request", mode=mode.name)
        assert self.reports is not None  # noqa: S101 (attached before the first message)
        self.reports.publish_status()

    def _stop_before_disengage(self, now_ns: int) -> bool:
        """A disengage asked while the car moves: start the stop; True if the disengage waits."""
        if (
            self.config.node.disengage_at_speed == "hand_over"
            or not self.platform.engaged
            or self.supervisor.may_disengage(now_ns, self.sm.odometry.velocity_mps)
        ):
            return False
        if not self._disengage_pending:
            self._disengage_pending = True
            self.log.warning(
                "disengage_at_speed",
                velocity_mps=round(self.sm.odometry.velocity_mps, 2),
                action="safe stop, then disengage at standstill",
            )
        self.supervisor.stop(StopReason.DISENGAGE_REQUEST, now_ns, self.sent_motion)
        self.supervisor.require_engage()
        return True

    def _disengage_if_stopped(self, now_ns: int) -> None:
        """The disengage the stack asked for at speed, once the car stands (or the stop's bound)."""
        if self._disengage_pending and self.may_hand_back(now_ns):
            self._disengage_pending = False
            self.platform.handle_mode_change_request(Mode.MANUAL)
            self.log.info("disengaged", action="at standstill, as the stack asked")
            assert self.reports is not None  # noqa: S101 (attached before the first cycle)
            self.reports.publish_status()

    def emergency(self, on: bool, now_ns: int) -> None:
        """The stack's or an operator's emergency request: the stop holds until a clear.

        A request ticks the watchdog at once: the stop starts (and its first frame goes out)
        even if the request ends before the next tick. Its end only allows a clear.
        """
        assert self.watchdog is not None  # noqa: S101 (attached before the first message)
        was = self.latch.asked
        held = StopReason.EMERGENCY in self.latch.latched(now_ns)
        if self.latch.request(on):
            self.counts["emergency_requests"] += 1
            if not held:  # one line a stop: a request while it holds adds nothing to say
                self.log.warning(
                    "emergency_request", on=True, action="safe stop, held until cleared"
                )
                self.watchdog.tick(now_ns)
        elif was and not on:
            self.counts["emergency_request_ended"] += 1

    def clear_emergency(self, now_ns: int) -> Rejected | None:
        """The explicit clear of a held emergency stop; why not, if it may not clear yet.

        Cleared, the stop ends by the resume rule (fresh commands and an engage).
        """
        assert self.watchdog is not None  # noqa: S101 (attached before the first message)
        assert self.reports is not None  # noqa: S101
        held = self.latch.latched(now_ns)
        refused = self.latch.clear(now_ns)
        if refused is not None:
            self.counts["emergency_clear_refused"] += 1
            if refused is not self._refusal_said:  # a line per reason, not per clear asked
                self._refusal_said = refused
                self.log.warning("emergency_clear_refused", why=str(refused))
            return Rejected(RejectCode.EMERGENCY_HELD, str(refused))
        self._refusal_said = None
        if held:
            self.counts["emergency_cleared"] += 1
            self.log.warning("emergency_cleared", was=sorted(str(r) for r in held))
            self.watchdog.tick(now_ns)
            self.reports.publish_status()
        return None

    # --- the TX decision ---------------------------------------------------------------------

    def tx(self, now_ns: int, *, state: bool = True) -> int | None:
        """One TX cycle: what goes out (the stack's command, the stop, or neutral), sent.

        Returns the arrival of the command this frame is the first to carry (its latency is
        the shell's to measure), if one is.
        """
        assert self.watchdog is not None  # noqa: S101 (attached before the first cycle)
        assert self.guard is not None  # noqa: S101
        assert self.reports is not None  # noqa: S101
        phase = self.watchdog.tick(now_ns)
        self._disengage_if_stopped(now_ns)
        if phase in _STOPPED:
            stop = self.supervisor.stop_command(now_ns)
            hazard = ViFeature.HAZARD_LIGHTS in self.platform.features()
            control, state_cmd = self.intake.stop_commands(stop, now_ns, hazard=hazard)
            state = True
        elif phase is Phase.ACTIVE and self.intake.control is not None:
            control, state_cmd = self.intake.control, self.intake.state
        else:
            control, state_cmd = self.intake.neutral(), VehicleStateCommand()
        control = self._enveloped(control, now_ns)
        self.tx_started = True
        status = self.platform.send_control_command(control)
        if state:
            self.platform.send_state_command(state_cmd)
        if self.tap is not None:
            self.tap("sent_control", control)
            if state:
                self.tap("sent_state", state_cmd)
        self.guard.cycle(failed=status is PlatformStatus.BUS_ERROR)
        self.counts[f"tx_{status}"] += 1
        self.sent_motion = _motion(control, self.sm.odometry.velocity_mps)
        self._plausible(now_ns, control)
        self.watchdog.tx_ran(now_ns)
        arrived_ns, self._pending_arrival_ns = self._pending_arrival_ns, None
        return arrived_ns

    def _plausible(self, now_ns: int, control: ControlCommand) -> None:
        """The vehicle against what it was asked: what the monitor finds is critical.

        A finding that is new is logged and reported, and the watchdog ticks at once: the stop
        starts with the next frame.
        """
        assert self.watchdog is not None  # noqa: S101 (attached before the first cycle)
        assert self.reports is not None  # noqa: S101
        stamped = self.platform.odometry
        odometry = self.sm.odometry
        seen = Observed(
            asked_accel_mps2=self.sent_motion.accel_mps2,
            asked_speed_mps=_target_speed(control),
            asked_steer_rad=self.sent_motion.steer_rad,
            speed_mps=odometry.velocity_mps if stamped is not None else None,
            report_ns=stamped.received_ns if stamped is not None else None,
            accel_mps2=self._accel_now,
            steer_rad=odometry.front_wheel_angle_rad if self._steer_measured[0] else None,
            wheel_speed_mps=self._wheel_speed(),
        )
        engaged = self.platform.dbw_state is DbwState.ENABLED
        found = frozenset(StopReason(f) for f in self.monitor.step(now_ns, seen, engaged=engaged))
        new = found - self.watchdog.implausible
        self.watchdog.implausible = found
        for reason in sorted(new):
            self.counts[f"implausible_{reason}"] += 1
            self.log.error(
                "implausible",
                finding=str(reason),
                asked_accel_mps2=round(seen.asked_accel_mps2, 2),
                speed_mps=round(odometry.velocity_mps, 2),
                action="safe stop",
            )
            self.reports.publish(
                {"type": "safety_report", "report": "implausible", "finding": str(reason)}
            )
        if new:
            self.watchdog.tick(now_ns)

    def _wheel_speed(self) -> float | None:
        """The wheels' mean speed in m/s, where the vehicle reports them and the radius is known."""
        radius, extras = self.platform.wheel_radius_m, self.platform.extras
        if radius is None or extras is None:
            return None
        values = extras.value.values
        wheels = [abs(values[k]) for k in _WHEELS if k in values and math.isfinite(values[k])]
        return sum(wheels) / len(wheels) * radius if wheels else None

    def _enveloped(self, control: ControlCommand, now_ns: int) -> ControlCommand:
        """The command through the dynamics envelope, at the vehicle's measured state."""
        odometry = self.sm.odometry
        stamped = self.platform.odometry
        accel = None
        if stamped is not None:
            accel = self._measured_accel.update(odometry.velocity_mps, stamped.received_ns)
        self._accel_now = accel
        measured = Measured(
            odometry.velocity_mps,
            odometry.front_wheel_angle_rad if self._steer_measured[0] else None,
            odometry.rear_wheel_angle_rad if self._steer_measured[1] else None,
            accel,
        )
        shaped, found = self.envelope.step(control, now_ns, measured, engaged=self.platform.engaged)
        changed = self.envelope.acting_changed(found)
        if found or changed is not None:
            assert self.reports is not None  # noqa: S101 (attached before the first cycle)
            self.reports.limited(found, changed)
        return shaped

    # --- the bus -------------------------------------------------------------------------------

    def frame(self, frame: Frame, now_ns: int) -> None:
        """A frame from the bus: to the platform; the vehicle may have dropped out of by-wire."""
        assert self.guard is not None  # noqa: S101 (attached before the first frame)
        assert self.reports is not None  # noqa: S101
        self.counts["rx_frames"] += 1
        if frame.is_error_frame:
            self.guard.error_frame(frame, now_ns)
            return
        engaged = self.platform.engaged
        confirmed = self.platform.dbw_state is DbwState.ENABLED
        if self.platform.update(frame, now_ns) is PlatformStatus.FOREIGN:
            self.guard.foreign_frame(frame, now_ns)
        if engaged and not self.platform.engaged:
            self._dropped_out(confirmed=confirmed)
        self.reports.take_reports()

    def _dropped_out(self, *, confirmed: bool) -> None:
        """The vehicle is out of by-wire, unasked: the gateway lost control of it, or never had it.

        Once the vehicle had reported itself engaged (``confirmed``): the driver took over, the
        kit faulted, or it judged the gateway's commands late (an error). Before: it did not
        take the engage. Nothing sent now moves the vehicle; the stack's next engage asks again.
        """
        event = "dbw_dropped_out" if confirmed else "dbw_engage_refused"
        self.counts[event] += 1
        self.supervisor.require_engage()
        speed = self.sm.odometry.velocity_mps
        (self.log.error if confirmed else self.log.warning)(
            event,
            velocity_mps=round(speed, 2) if math.isfinite(speed) else None,
            phase=str(self.supervisor.phase),
            faults=list(self.platform.vehicle_faults()),
            action="none possible: the vehicle is not by wire; control returns after an engage",
        )
        assert self.reports is not None  # noqa: S101 (attached before the first frame)
        self.reports.publish_status()

    def recovered(self, event: str) -> None:
        """The bus is back: the vehicle may have dropped out of by-wire, so disengage."""
        self.counts[event] += 1
        self.platform.handle_mode_change_request(Mode.MANUAL)
        self._last_mode_request = Mode.MANUAL
        self.supervisor.require_engage()
        self.log.warning(event, action="disengaged: control returns after an engage")
        assert self.reports is not None  # noqa: S101 (attached before the bus runs)
        self.reports.publish_status()

    # --- the hand-back -------------------------------------------------------------------------

    def may_hand_back(self, now_ns: int) -> bool:
        """The vehicle may be disengaged now: measured standstill, or the stop's bound."""
        return self.supervisor.may_disengage(now_ns, self.sm.odometry.velocity_mps)

    def needs_stop(self, reason: StopReason, now_ns: int) -> bool:
        """Before the vehicle is handed back (shutdown, a failed task): stop it if it moves.

        True if the stop started: the vehicle is engaged and moving (the TX cycle plays the
        stop until :meth:`may_hand_back`).
        """
        if not self.platform.engaged or self.may_hand_back(now_ns):
            return False
        self.supervisor.stop(reason, now_ns, self.sent_motion)
        return True


def _target_speed(control: ControlCommand) -> float | None:
    """The target speed a command carries with its acceleration, if it carries one."""
    match control:
        case AckermannControlCommand():
            return control.longitudinal.speed
        case VehicleControlCommand():
            return control.velocity_mps
        case _:
            return None


def _motion(control: ControlCommand, velocity_mps: float) -> Motion:
    match control:
        case AckermannControlCommand():
            return Motion(
                velocity_mps, control.longitudinal.acceleration, control.lateral.steering_tire_angle
            )
        case VehicleControlCommand():
            return Motion(velocity_mps, control.long_accel_mps2, control.front_wheel_angle_rad)
        case _:
            return Motion(velocity_mps, 0.0, 0.0)
