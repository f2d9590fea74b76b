"""The gateway: four tasks under one TaskGroup, between the command link and the CAN bus.

This module is the wiring and the lifecycle, the admission of what the link receives and the TX
decision; the other rooms are their own modules:

- **ingest**: the command link (:mod:`vigateway.link.server`) queues accepted messages;
- **safety**: each one through the command intake (:mod:`vigateway.safety.intake`: stamps,
  kind, filters, the safety state machine); mode changes to the platform;
- **can**: the TX cycle (:mod:`vigateway.node.tx`) sends the latest safe command (zero-order
  hold), or the safe stop, through the platform; the bus guard (:mod:`vigateway.node.busguard`)
  reads the bus on the loop, counts failed cycles and reopens a bus whose interface went away;
- **watchdog**: the supervisor's inputs, the phase's news, systemd
  (:mod:`vigateway.node.watchdog`); reports, status and summaries (:mod:`vigateway.node.reporting`).

After the bus was reopened or recovered from bus-off the vehicle is disengaged and control
returns only after an explicit engage. A crash of any task ends the group: the gateway plays the
stop and then disengages (:meth:`Gateway._last_resort`), and the error propagates (the process
exits non-zero). An orderly shutdown (SIGTERM/SIGINT) stops the car if it moves, then disengages.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import math
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING

import can
import structlog

from vigateway.bus import ManagedBus
from vigateway.config import Config
from vigateway.errors import BusError, ConfigError, LinkError
from vigateway.link import protocol
from vigateway.link.auth import Verifier, load_key
from vigateway.link.server import LinkServer, Received
from vigateway.messages import (
    NS_PER_MS,
    AckermannControlCommand,
    ControlCommand,
    Mode,
    ModeChangeRequest,
    VehicleControlCommand,
    VehicleStateCommand,
    ViFeature,
)
from vigateway.node.busguard import BusGuard
from vigateway.node.bushealth import BusHealth
from vigateway.node.reporting import Reporter
from vigateway.node.sdnotify import SdNotify
from vigateway.node.tx import TxSchedule
from vigateway.node.watchdog import Watchdog
from vigateway.platforms.interface import PlatformInterface, PlatformStatus
from vigateway.safety import DbwState, SafetyStateMachine, StopConfig
from vigateway.safety.envelope import Envelope, EnvelopeConfig, Measured
from vigateway.safety.filters import Derivative
from vigateway.safety.intake import (
    Intake,
    IntakeConfig,
    Message,
    RejectCode,
    Rejected,
)
from vigateway.safety.rate import TokenBucket
from vigateway.safety.supervisor import Motion, Phase, StopReason, Supervisor, SupervisorConfig

if TYPE_CHECKING:
    from vigateway.ros2.link import Ros2Link

_ACCEL_ESTIMATE_HZ = 2.0
"""The corner of the measured speed's derivative: the acceleration the envelope starts from."""
_SLICE_NS = 250_000
"""The link's messages are acted on for at most this long before the loop's timers run."""
_STOPPED = frozenset({Phase.STOPPING, Phase.HOLDING})
_COUNTED = frozenset({RejectCode.OLD_DATA, RejectCode.OUT_OF_ORDER, RejectCode.FUTURE_STAMP})


class Gateway:
    """The vehicle interface node. Build it, then ``await run(shutdown)``."""

    def __init__(  # noqa: PLR0913 (the last three are keyword-only options)
        self,
        config: Config,
        bus: ManagedBus,
        platform: PlatformInterface,
        *,
        notify: SdNotify | None = None,
        recorder: can.Listener | None = None,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.config = config
        self.bus = bus
        self.platform = platform
        self.recorder = recorder
        self.clock = clock
        self.log = structlog.get_logger("vigateway")
        safety = config.safety
        self.sm = SafetyStateMachine(safety.state_machine, safety.on_violation, safety.raise_on)
        wd = config.watchdog
        self.supervisor = Supervisor(
            SupervisorConfig(
                command_timeout_ms=wd.command_timeout_ms,
                resume_cycles=wd.resume_cycles,
                resume_requires_engage=wd.resume_requires_engage,
                startup_timeout_ms=wd.startup_timeout_ms,
                stop=StopConfig(wd.stop_decel_mps2, wd.stop_jerk_mps3, wd.hold_accel_mps2),
                disengage_after_ms=wd.disengage_after_ms,
            ),
            clock(),
        )
        node = config.node
        self.kind = node.control_command
        self.features = config.features & platform.features()
        self.intake = Intake(
            IntakeConfig(
                control_kind=node.control_command,
                features=self.features,
                max_age_ms=node.max_command_age_ms,
                max_future_ms=node.max_command_future_ms,
                accel_filter_hz=node.accel_filter_hz,
                steer_filter_hz=node.steer_filter_hz,
                high_level_gain_per_s=node.high_level_gain_per_s,
                wheelbase_m=platform.wheelbase_m,
            ),
            self.sm,
        )
        self._budgets = _intake_budgets(node.max_intake_hz, clock())
        self.envelope = Envelope(envelope_for(config, platform))
        self._measured_accel = Derivative(_ACCEL_ESTIMATE_HZ)
        self._steer_measured = tuple(
            platform.measures(f"odometry.{axle}_wheel_angle_rad") for axle in ("front", "rear")
        )
        self.queue: asyncio.Queue[Received | None] = asyncio.Queue(config.link.queue_size)
        self.link = LinkServer(config.link, self.queue, clock=clock, screen=self.screen)
        self.listening = asyncio.Event()
        """Set once the link's sockets are open (``link.udp_address`` is known)."""
        if config.link.key_file is not None:
            self.link.verifier = Verifier(
                load_key(config.link.key_file), config.link.auth_max_age_ms
            )
        self.counts: Counter[str] = Counter()
        self.guard = BusGuard(
            bus,
            config,
            counts=self.counts,
            clock=clock,
            on_frame=self.on_frame,
            on_recovered=self._recovered,
        )
        self.schedule = TxSchedule(node.cycle_time_ms, platform.state_cycle_ms, self.counts)
        self.reporter = Reporter(
            link=self.link,
            platform=platform,
            sm=self.sm,
            supervisor=self.supervisor,
            guard=self.guard,
            counts=self.counts,
            kind=self.kind,
            features=self.features,
            clock=clock,
        )
        self.watchdog = Watchdog(
            supervisor=self.supervisor,
            platform=platform,
            guard=self.guard,
            reporter=self.reporter,
            schedule=self.schedule,
            notify=notify or SdNotify({}),
            clock=clock,
            motion=lambda: self._sent_motion,
        )
        self._last_mode_request: Mode | None = None
        self._disengage_pending = False
        """The stack asked to disengage a moving car: the stop runs, the disengage waits."""
        self._sent_motion = Motion()
        self._tx_started = False
        """Set when the first frame was sent: before it, a failure leaves the bus untouched."""
        self._done = asyncio.Event()
        self.handed_back: str | None = None
        """How the vehicle was handed back at the end (for the command line), once it was."""
        self._expiry: asyncio.TimerHandle | None = None
        self._pending_arrival_ns: int | None = None
        self.ros2: Ros2Link | None = None
        if config.ros2.enabled:
            try:
                from vigateway.ros2.link import Ros2Link  # noqa: PLC0415 (the optional extra)
            except ImportError as err:
                msg = (
                    f"the ROS 2 link needs the ros2 extra ({err.name} is missing): "
                    "pip install 'vigateway[ros2]'"
                )
                where = str(config.path) if config.path else None
                raise ConfigError(msg, path=where, key="ros2.enabled") from err
            self.ros2 = Ros2Link(
                config.ros2,
                admit=self.admit,
                set_emergency=self._emergency,
                clock=clock,
                realtime_stamps=config.node.stamp_clock == "realtime",
                counts=self.counts,
            )
            self.reporter.sinks.append(self.ros2.publish_report)

    # --- what the other rooms hold --------------------------------------------------------------

    @property
    def notify(self) -> SdNotify:
        """The notification socket of systemd (a stand-in that does nothing outside it)."""
        return self.watchdog.notify

    @notify.setter
    def notify(self, notify: SdNotify) -> None:
        self.watchdog.notify = notify

    @property
    def phase(self) -> Phase:
        """The phase acted on."""
        return self.watchdog.phase

    @property
    def bus_health(self) -> BusHealth:
        """The controller's state and the error frames."""
        return self.guard.health

    @property
    def latencies_ns(self) -> deque[int]:
        """Command arrival -> its first frame sent, the latest ones."""
        return self.reporter.latencies_ns

    @property
    def tx_lateness_ns(self) -> deque[int]:
        """How late each cycle frame went out, the latest ones."""
        return self.schedule.lateness_ns

    def status(self) -> dict[str, object]:
        """What the gateway is doing, for the link and the logs."""
        return self.reporter.status()

    def status_line(self) -> str:
        """A short line for systemd."""
        return self.reporter.status_line()

    def publish_status(self) -> None:
        """Send the status to every subscriber."""
        self.reporter.publish_status()

    # --- the task group ------------------------------------------------------------------------

    async def run(self, shutdown: asyncio.Event) -> None:
        """Run until ``shutdown`` is set and the orderly stop is done, or a task fails.

        Nothing goes on the bus before start-up has succeeded: the link's sockets are open and
        the bus was heard for ``node.startup_listen_ms`` without another sender of our command
        ids (else :class:`~vigateway.errors.BusError`, and the bus is left alone).
        """
        try:
            await self.link.start()
            if self.ros2 is not None:
                self.ros2.start(asyncio.get_running_loop())
            self.listening.set()
            host, port = self.link.udp_address or ("", 0)
            self.log.info("link_listening", udp=f"{host}:{port}", unix=self.config.link.unix_path)
            await self._listen_first()
            # Everything built so far lives as long as the gateway: keep it out of the
            # collector's way, so that a full collection does not stall a cycle.
            gc.freeze()
            try:
                async with asyncio.TaskGroup() as tg:
                    tg.create_task(self._ingest(), name="ingest")
                    tg.create_task(self._safety(), name="safety")
                    tg.create_task(self._can(), name="can")
                    tg.create_task(self._watchdog(shutdown), name="watchdog")
                    if self.ros2 is not None:
                        tg.create_task(self._ros2(self.ros2), name="ros2")
            except BaseException as err:
                await self._last_resort(err)
                raise
        finally:
            self.guard.stop_reader()
            if self._expiry is not None:
                self._expiry.cancel()
            self.link.close()
            if self.ros2 is not None:
                self.ros2.close()
            self.notify.close()

    async def _ros2(self, link: Ros2Link) -> None:
        """The ROS 2 link until the gateway is done (it ends with the other tasks).

        Every second it looks for another vehicle interface on the domain (said loudly).
        """
        running = asyncio.create_task(link.run())
        try:
            while not self._done.is_set():
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._done.wait(), 1.0)
                    break
                link.other_gateways()
        finally:
            running.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await running

    def _emergency(self, on: bool) -> None:
        """The stack's emergency request: the watchdog stops the car while it lasts.

        A request ticks the watchdog at once: the stop starts (and its first frame goes out)
        even if the request ends before the next tick.
        """
        if on != self.watchdog.emergency:
            self.watchdog.emergency = on
            self.counts["emergency_requests" if on else "emergency_cleared"] += 1
            level = self.log.warning if on else self.log.info
            level("emergency_request", on=on)
            if on and not self._done.is_set():
                self.watchdog.tick(self.clock())

    async def _listen_first(self) -> None:
        """Hear the bus before sending: another gateway may already drive this vehicle."""
        loop = asyncio.get_running_loop()
        self.guard.start_reader(loop)
        listen_s = max(self.config.node.startup_listen_ms, 3 * self.config.node.cycle_time_ms)
        await asyncio.sleep(listen_s / 1000)
        if self.guard.heard_foreign():
            ids = ", ".join(f"0x{i:X}" for i in sorted(self.guard.foreign_ids))
            msg = (
                f"frames with this gateway's command ids ({ids}) are already on the bus: "
                "another node drives this vehicle; not starting"
            )
            raise BusError(msg)
        others = self.ros2.other_gateways() if self.ros2 is not None else []
        if others:
            msg = (
                f"another vehicle interface is on DDS domain {self.config.ros2.domain_id} "
                f"({'; '.join(others)}): one stack would drive both; not starting"
            )
            raise LinkError(msg)
        self.guard.foreign_ids.clear()
        self.guard.sending = True

    async def _last_resort(self, err: BaseException) -> None:
        """A task failed (or the gateway was cancelled): stop the car, then hand it back.

        The TX cycle goes on here, playing the smooth stop from the last measured speed with
        hazards on, until measured standstill or the stop's bound; then the vehicle is
        disengaged. Nothing here may hide the error that ended the gateway.
        """
        self._done.set()
        if not self._tx_started:
            with contextlib.suppress(Exception):
                self.log.error("gateway_failed", action="none: nothing was sent", error=repr(err))
            return
        action = "disengaged at standstill"
        cancelled = False
        try:
            if self.platform.engaged and not self.supervisor.may_disengage(
                self.clock(), self.sm.odometry.velocity_mps
            ):
                with contextlib.suppress(Exception):
                    self.log.error("gateway_failed", action="safe stop", error=repr(err))
                self.supervisor.stop(StopReason.GATEWAY_ERROR, self.clock(), self._sent_motion)
                action, cancelled = await self._play_stop()
        except Exception:
            action = "disengaged: the stop could not be played"
        status: object = "failed"
        with contextlib.suppress(Exception):
            self.platform.handle_mode_change_request(Mode.MANUAL)
        for _ in range(3):
            with contextlib.suppress(Exception):
                status = str(self.platform.send_disengaged())
            try:
                await asyncio.sleep(self.config.node.cycle_time_ms / 1000)
            except asyncio.CancelledError:
                cancelled = True
        self.handed_back = action
        with contextlib.suppress(Exception):
            self.log.error("gateway_failed", action=action, status=status, cancelled=cancelled)

    async def _play_stop(self) -> tuple[str, bool]:
        """The TX cycle of the last resort: returns what was done and whether it was cancelled."""
        loop = asyncio.get_running_loop()
        if not self.guard.reading:
            self.guard.start_reader(loop)
        period_s = self.config.node.cycle_time_ms / 1000
        failures = 0
        cancelled = False
        while not self.supervisor.may_disengage(self.clock(), self.sm.odometry.velocity_mps):
            try:
                self.tx_cycle()
                failures = 0
            except Exception:
                failures += 1
                if failures >= 3:
                    return "disengaged: the stop frames could not be sent", cancelled
            try:
                await asyncio.sleep(period_s)
            except asyncio.CancelledError:
                cancelled = True
        if self.supervisor.stop_overdue(self.clock()):
            return "disengaged: still moving after the stop's bound", cancelled
        return "disengaged at standstill", cancelled

    async def _ingest(self) -> None:
        """The link's lifetime in the group.

        Its sockets were opened before the first frame; the loop reads them (each wake-up
        bounded), and they close when the gateway ends.
        """
        await self._done.wait()

    # --- safety task ---------------------------------------------------------------------------

    async def _safety(self) -> None:
        """Act on the link's messages; the TX cycle first.

        A queue that is never empty would keep the loop here (a get from a non-empty queue
        does not yield): after ``_SLICE_NS`` of work the task lets the timers run.
        """
        queue = self.queue
        while True:
            item = await queue.get()
            started_ns = self.clock()
            while item is not None:
                self.handle(item)
                if queue.empty():
                    break
                if self.clock() - started_ns > _SLICE_NS:
                    await asyncio.sleep(0)
                    started_ns = self.clock()
                item = queue.get_nowait()
            if item is None:
                return

    def _finish(self) -> None:
        """End the tasks: the loops see ``_done``, the safety task its end-of-queue marker."""
        self._done.set()
        self.schedule.wake()
        while True:
            try:
                self.queue.put_nowait(None)
            except asyncio.QueueFull:
                self.queue.get_nowait()  # drop the oldest: nothing is acted on any more
            else:
                return

    def reject(self, item: Received, code: str, reason: str) -> None:
        """Answer a message that is not acted on."""
        self.link.reject(item.addr, item.transport, item.json, code, reason)

    def handle(self, item: Received) -> None:
        """Act on one message from the link (screened by it): the intake admits it, or why not."""
        assert not isinstance(item.message, protocol.Subscribe)  # noqa: S101 (the link's own)
        result = self._intake_pass(item.message, item.arrived_ns)
        if result is not None:
            self.reject(item, str(result.code), result.reason)

    def admit(self, message: Message, arrived_ns: int) -> Rejected | None:
        """Pass one command of any link through the intake and act on it; why not, if refused."""
        screened = self.screen(message, arrived_ns)
        if screened is False:
            return self._intake_pass(message, arrived_ns)
        return None if screened is True else screened

    def screen(self, message: Message, now_ns: int) -> Rejected | bool:
        """Before the intake: True when done already, a refusal, or False: to the intake.

        A mode request that changes nothing is done at no cost; the rest come within the
        intake's budget (``node.max_intake_hz``, every sender and link together, control
        commands and requests each their own), else they are refused ``busy``.
        """
        if isinstance(message, ModeChangeRequest) and self._unchanged(message.mode):
            self.counts["mode_change_repeated"] += 1
            return True
        request = isinstance(message, (ModeChangeRequest, VehicleStateCommand))
        kind = "request" if request else "control"
        if self._budgets[kind].take(now_ns):
            return False
        self.counts[f"intake_busy_{kind}"] += 1
        rate = self.config.node.max_intake_hz
        return Rejected(RejectCode.BUSY, f"more than {rate:g} {kind}s a second from all")

    def _intake_pass(self, message: Message, arrived_ns: int) -> Rejected | None:
        offset = None
        if self.config.node.stamp_clock == "realtime":
            offset = time.time_ns() - time.monotonic_ns()  # of this moment: a clock step moves it
        result = self.intake.accept(message, arrived_ns, clock_offset_ns=offset)
        self.reporter.findings(self.intake.findings)
        if isinstance(result, Rejected):
            self._rejected(result)
            return result
        if result.unstamped:
            self.counts["unstamped"] += 1
        if result.mode is not None:
            self._mode_change(result.mode)
        elif result.fresh:
            self._fresh(arrived_ns)
        return None

    def _unchanged(self, mode: Mode) -> bool:
        """A mode request the same as the last one, with the vehicle already where it asks."""
        if mode != self._last_mode_request or self.intake.closed:
            return False
        if mode == Mode.AUTONOMOUS:
            return self.platform.engaged and self.supervisor.phase not in _STOPPED
        return self._disengage_pending or not self.platform.engaged

    def _rejected(self, result: Rejected) -> None:
        if result.code in _COUNTED:
            self.counts[str(result.code)] += 1
        if result.code is RejectCode.SAFETY_VIOLATION:
            self.counts["violations"] += 1
            if self.config.node.on_violation_action == "stop":
                self.supervisor.stop(StopReason.VIOLATION, self.clock(), self._sent_motion)

    def _mode_change(self, mode: Mode) -> None:
        if mode == Mode.MANUAL and self._stop_before_disengage():
            mode_now = None  # disengaged at standstill, by the TX cycle
        else:
            mode_now = mode
            self._disengage_pending = False  # an engage withdraws a disengage under way
        if mode_now is not None:
            self.platform.handle_mode_change_request(mode_now)
        if mode == Mode.AUTONOMOUS:
            self.supervisor.engage()
        # One line per change of the request, not per datagram: a stack (or a flood) repeating
        # its engage must not fill the journal.
        if mode != self._last_mode_request:
            self._last_mode_request = mode
            self.log.info("mode_change_request", mode=mode.name)
        self.publish_status()

    def _stop_before_disengage(self) -> bool:
        """A disengage asked while the car moves: start the stop; True if the disengage waits."""
        now_ns = self.clock()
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
        self.supervisor.stop(StopReason.DISENGAGE_REQUEST, now_ns, self._sent_motion)
        self.supervisor.require_engage()
        return True

    def _disengage_if_stopped(self, now_ns: int) -> None:
        """The disengage the stack asked for at speed, once the car stands (or the stop's bound)."""
        if self._disengage_pending and self.supervisor.may_disengage(
            now_ns, self.sm.odometry.velocity_mps
        ):
            self._disengage_pending = False
            self.platform.handle_mode_change_request(Mode.MANUAL)
            self.log.info("disengaged", action="at standstill, as the stack asked")
            self.publish_status()

    def _fresh(self, arrived_ns: int) -> None:
        """A control command was admitted: the stack is alive, and it goes out soon."""
        self.supervisor.command(arrived_ns)
        self._pending_arrival_ns = arrived_ns
        self._arm_expiry(arrived_ns)
        if self.config.node.tx_on_command:
            self.schedule.prompt()

    @property
    def control(self) -> ControlCommand | None:
        """The latest safe control command."""
        return self.intake.control

    @property
    def state(self) -> VehicleStateCommand:
        """The latest safe state command."""
        return self.intake.state

    def _arm_expiry(self, arrived_ns: int) -> None:
        """Check the command timeout the moment this command goes stale (besides every tick)."""
        if self._expiry is not None:
            self._expiry.cancel()
        loop = asyncio.get_running_loop()
        timeout_ns = self.config.watchdog.command_timeout_ms * NS_PER_MS
        delay_s = (arrived_ns + timeout_ns - self.clock()) / 1e9 + 0.0005
        self._expiry = loop.call_later(max(0.0, delay_s), self._expired)

    def _expired(self) -> None:
        if not self._done.is_set():
            self.watchdog.tick(self.clock())

    # --- CAN task ------------------------------------------------------------------------------

    async def _can(self) -> None:
        loop = asyncio.get_running_loop()
        if not self.guard.reading:
            self.guard.start_reader(loop)
        try:
            await self.schedule.run(self.tx_cycle, lambda: self.guard.after_cycle(loop), self._done)
        finally:
            self.guard.stop_reader(join=True)

    def tx_cycle(self, *, state: bool = True) -> None:
        """One TX cycle: decide what goes out and send it through the platform."""
        now_ns = self.clock()
        phase = self.watchdog.tick(now_ns)
        self._disengage_if_stopped(now_ns)
        if phase in (Phase.STOPPING, Phase.HOLDING):
            stop = self.supervisor.stop_command(now_ns)
            hazard = ViFeature.HAZARD_LIGHTS in self.platform.features()
            control, state_cmd = self.intake.stop_commands(stop, now_ns, hazard=hazard)
            state = True
        elif phase is Phase.ACTIVE and self.control is not None:
            control, state_cmd = self.control, self.state
        else:
            control, state_cmd = self.intake.neutral(), VehicleStateCommand()
        control = self._enveloped(control, now_ns)
        self.schedule.sent()  # whatever is fresh goes out in this frame
        self._tx_started = True
        status = self.platform.send_control_command(control)
        if state:
            self.platform.send_state_command(state_cmd)
        self.guard.cycle(failed=status is PlatformStatus.BUS_ERROR)
        self.counts[f"tx_{status}"] += 1
        self._sent_motion = _motion(control, self.sm.odometry.velocity_mps)
        if self._pending_arrival_ns is not None:
            self.reporter.latencies_ns.append(self.clock() - self._pending_arrival_ns)
            self._pending_arrival_ns = None
        self.watchdog.tx_ran(now_ns)

    def _enveloped(self, control: ControlCommand, now_ns: int) -> ControlCommand:
        """The command through the dynamics envelope, at the vehicle's measured state."""
        odometry = self.sm.odometry
        stamped = self.platform.odometry
        accel = None
        if stamped is not None:
            accel = self._measured_accel.update(odometry.velocity_mps, stamped.received_ns)
        measured = Measured(
            odometry.velocity_mps,
            odometry.front_wheel_angle_rad if self._steer_measured[0] else None,
            odometry.rear_wheel_angle_rad if self._steer_measured[1] else None,
            accel,
        )
        shaped, found = self.envelope.step(control, now_ns, measured, engaged=self.platform.engaged)
        changed = self.envelope.acting_changed(found)
        if found or changed is not None:
            self.reporter.limited(found, changed)
        return shaped

    def on_frame(self, frame: can.Message) -> None:
        """A frame from the bus (in the loop thread)."""
        now_ns = self.clock()
        if self.recorder is not None:
            self.recorder.on_message_received(frame)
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
        self.reporter.take_reports()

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
        self.publish_status()

    def _recovered(self, event: str) -> None:
        """The bus is back: the vehicle may have dropped out of by-wire, so disengage."""
        self.counts[event] += 1
        self.platform.handle_mode_change_request(Mode.MANUAL)
        self._last_mode_request = Mode.MANUAL
        self.supervisor.require_engage()
        self.log.warning(event, action="disengaged: control returns after an engage")
        self.publish_status()

    # --- watchdog task -------------------------------------------------------------------------

    async def _watchdog(self, shutdown: asyncio.Event) -> None:
        node = self.config.node
        await self.watchdog.run(shutdown, node.summary_interval_s, node.cycle_time_ms / 2000)
        await self._orderly_stop()

    async def _orderly_stop(self) -> None:
        """SIGTERM/SIGINT: stop the car if it moves, then disengage, then end the tasks.

        From here on the intake refuses everything (an engage cannot undo the shutdown). The
        vehicle is handed back at measured standstill, or at the stop's bound (an error).
        """
        self.intake.close()
        self.notify.stopping()
        s = self.supervisor
        speed = self.sm.odometry.velocity_mps
        moving = not s.may_disengage(self.clock(), speed)
        self.log.info("stopping", moving=moving)
        engaged = self.platform.engaged
        self.handed_back = "disengaged at standstill" if engaged else "it was not engaged"
        if self.platform.engaged and moving:
            s.stop(StopReason.SHUTDOWN, self.clock(), self._sent_motion)
            while not s.may_disengage(self.clock(), self.sm.odometry.velocity_mps):
                await asyncio.sleep(self.config.node.cycle_time_ms / 1000)
            self.handed_back = (
                f"stopped the car from {speed:.1f} m/s, then disengaged at standstill"
            )
            if s.stop_overdue(self.clock()):
                self.log.error(
                    "stop_bound_reached",
                    velocity_mps=self.sm.odometry.velocity_mps,
                    action="disengaged while moving",
                )
                self.handed_back = (
                    f"stopped from {speed:.1f} m/s; disengaged still moving at "
                    f"{self.sm.odometry.velocity_mps:.1f} m/s (the stop's bound)"
                )
        self.platform.handle_mode_change_request(Mode.MANUAL)
        await asyncio.sleep(3 * self.config.node.cycle_time_ms / 1000)  # disengaged frames out
        self.publish_status()
        self._finish()


def _intake_budgets(rate_hz: float, start_ns: int) -> dict[str, TokenBucket]:
    """The intake's work for every sender and link together, one budget per kind.

    Control commands, and the stack's requests (state commands, mode changes): a flood of one
    kind never starves the other.
    """
    burst = max(10.0, rate_hz / 50)
    return {kind: TokenBucket(rate_hz, burst, start_ns) for kind in ("control", "request")}


def envelope_for(config: Config, platform: PlatformInterface) -> EnvelopeConfig:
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
