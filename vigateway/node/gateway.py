"""The gateway: four tasks under one TaskGroup, between the command link and the CAN bus.

- **ingest**: the command link (:mod:`vigateway.link.server`) queues accepted messages;
- **safety**: drops old and out-of-order commands, low-pass filters them if configured, makes
  them safe with :class:`~vigateway.safety.SafetyStateMachine` and publishes every report;
- **can**: every ``cycle_time_ms``, on absolute monotonic deadlines, sends the latest safe
  command (zero-order hold), or the safe stop, through the platform; receives on the running
  loop (:class:`~vigateway.bus.BusReader`) and feeds the reports to the safety state machine;
  when the interface goes away it keeps the cycle going (the stop frames are attempted) and
  reopens the bus with a doubling backoff;
- **watchdog**: the :class:`~vigateway.safety.supervisor.Supervisor` (stale commands, stale
  vehicle reports, bus failures), systemd notifications, status and the periodic summary.

Bus faults: a send refused is retried within the cycle (:class:`~vigateway.bus.ManagedBus`);
``bus.failed_cycles_critical`` failed cycles in a row, a receive failure, the interface gone,
bus-off, error-passive or a storm of error frames (:mod:`vigateway.node.bushealth`) are
critical (the safe stop). So is a frame with one of the gateway's own command ids that it did
not send (another node commands the car). After the bus was reopened or recovered from bus-off
the vehicle is disengaged and control returns only after an explicit engage.

A crash of any task ends the group: the gateway makes a last attempt to send the platform's
disengaged frames and the error propagates (the process exits non-zero). An orderly shutdown
(SIGTERM/SIGINT) stops the car if it moves, then disengages.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import math
import time
from collections import Counter, deque
from collections.abc import Callable

import can
import msgspec
import structlog

from vigateway.bus import BusReader, ManagedBus
from vigateway.config import Config
from vigateway.errors import BusError
from vigateway.link import protocol
from vigateway.link.auth import Verifier, load_key
from vigateway.link.server import LinkServer, Received
from vigateway.messages import (
    NS_PER_MS,
    AckermannControlCommand,
    ControlCommand,
    Mode,
    VehicleControlCommand,
    VehicleStateCommand,
    ViFeature,
)
from vigateway.node.bushealth import BusHealth, BusHealthConfig
from vigateway.node.sdnotify import SdNotify
from vigateway.platforms.interface import PlatformInterface, PlatformStatus
from vigateway.safety import SafetyStateMachine, StopConfig
from vigateway.safety.intake import (
    Intake,
    IntakeConfig,
    Message,
    RejectCode,
    Rejected,
)
from vigateway.safety.state_machine import Finding
from vigateway.safety.supervisor import Motion, Phase, StopReason, Supervisor, SupervisorConfig

_FINE_S = 0.001  # epoll wakes in whole milliseconds
_FIGURES = 20_000  # latencies and TX lateness kept for the summary and the benchmarks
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
        self.notify = notify or SdNotify({})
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
        self.queue: asyncio.Queue[Received | None] = asyncio.Queue(config.link.queue_size)
        self.link = LinkServer(config.link, self.queue)
        self.listening = asyncio.Event()
        """Set once the link's sockets are open (``link.udp_address`` is known)."""
        if config.link.key_file is not None:
            self.link.verifier = Verifier(
                load_key(config.link.key_file), config.link.auth_max_age_ms
            )
        self.counts: Counter[str] = Counter()
        self._bus_ok = True
        self._failed_cycles = 0
        self._rx_error: Exception | None = None
        self._reader: BusReader | None = None
        self._reopen_at_ns = 0
        self._reopen_backoff_ns = 0
        self._foreign_ns: int | None = None
        self._foreign_ids: set[int] = set()
        self._last_mode_request: Mode | None = None
        b = config.bus
        self.bus_health = BusHealth(BusHealthConfig(b.error_passive_limit_ms, b.error_frames_per_s))
        self._sent_motion = Motion()
        self._seen: dict[str, int] = {}
        self._ready = False
        self._tx_started = False
        """Set when the first frame was sent: before it, a failure leaves the bus untouched."""
        self._done = asyncio.Event()
        self._tx_prompt = False
        self._tx_waiter: asyncio.Future[None] | None = None
        self._expiry: asyncio.TimerHandle | None = None
        self._pending_arrival_ns: int | None = None
        # The latest figures only: memory stays flat however long the gateway runs.
        self.latencies_ns: deque[int] = deque(maxlen=_FIGURES)
        self.tx_lateness_ns: deque[int] = deque(maxlen=_FIGURES)
        self.phase = Phase.WAITING

    # --- the task group ------------------------------------------------------------------------

    async def run(self, shutdown: asyncio.Event) -> None:
        """Run until ``shutdown`` is set and the orderly stop is done, or a task fails.

        Nothing goes on the bus before start-up has succeeded: the link's sockets are open and
        the bus was heard for ``node.startup_listen_ms`` without another sender of our command
        ids (else :class:`~vigateway.errors.BusError`, and the bus is left alone).
        """
        try:
            await self.link.start()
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
            except BaseException as err:
                await self._last_resort(err)
                raise
        finally:
            self._stop_reader()
            if self._expiry is not None:
                self._expiry.cancel()
            self.link.close()
            self.notify.close()

    async def _listen_first(self) -> None:
        """Hear the bus before sending: another gateway may already drive this vehicle."""
        loop = asyncio.get_running_loop()
        self._start_reader(loop)
        listen_s = max(self.config.node.startup_listen_ms, 3 * self.config.node.cycle_time_ms)
        await asyncio.sleep(listen_s / 1000)
        if self._foreign_ns is not None:
            ids = ", ".join(f"0x{i:X}" for i in sorted(self._foreign_ids))
            msg = (
                f"frames with this gateway's command ids ({ids}) are already on the bus: "
                "another node drives this vehicle; not starting"
            )
            raise BusError(msg)
        self._foreign_ids.clear()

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
        with contextlib.suppress(Exception):
            self.log.error("gateway_failed", action=action, status=status, cancelled=cancelled)

    async def _play_stop(self) -> tuple[str, bool]:
        """The TX cycle of the last resort: returns what was done and whether it was cancelled."""
        loop = asyncio.get_running_loop()
        if self._reader is None:
            self._start_reader(loop)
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
        while True:
            item = await self.queue.get()
            if item is None:
                return
            self.handle(item)

    def _finish(self) -> None:
        """End the tasks: the loops see ``_done``, the safety task its end-of-queue marker."""
        self._done.set()
        _resolve_if(self._tx_waiter)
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
        """Act on one message from the link: the intake admits it or says why not."""
        offset = None
        if self.config.node.stamp_clock == "realtime":
            offset = time.time_ns() - time.monotonic_ns()  # of this moment: a clock step moves it
        result = self.intake.accept(_model(item.message), item.arrived_ns, clock_offset_ns=offset)
        self._publish_findings(self.intake.findings)
        if isinstance(result, Rejected):
            self._rejected(item, result)
            return
        if result.unstamped:
            self.counts["unstamped"] += 1
        if result.mode is not None:
            self._mode_change(result.mode)
        elif result.fresh:
            self._fresh(item.arrived_ns)

    def _rejected(self, item: Received, result: Rejected) -> None:
        if result.code in _COUNTED:
            self.counts[str(result.code)] += 1
        self.reject(item, str(result.code), result.reason)
        if result.code is RejectCode.SAFETY_VIOLATION:
            self.counts["violations"] += 1
            if self.config.node.on_violation_action == "stop":
                self.supervisor.stop(StopReason.VIOLATION, self.clock(), self._sent_motion)

    def _mode_change(self, mode: Mode) -> None:
        self.platform.handle_mode_change_request(mode)
        if mode == Mode.AUTONOMOUS:
            self.supervisor.engage()
        # One line per change of the request, not per datagram: a stack (or a flood) repeating
        # its engage must not fill the journal.
        if mode != self._last_mode_request:
            self._last_mode_request = mode
            self.log.info("mode_change_request", mode=mode.name)
        else:
            self.counts["mode_change_repeated"] += 1
        self.publish_status()

    def _fresh(self, arrived_ns: int) -> None:
        """A control command was admitted: the stack is alive, and it goes out soon."""
        self.supervisor.command(arrived_ns)
        self._pending_arrival_ns = arrived_ns
        self._arm_expiry(arrived_ns)
        if self.config.node.tx_on_command:
            self._prompt_tx()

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
            self._tick(self.clock())

    def _publish_findings(self, findings: tuple[Finding, ...]) -> None:
        for f in findings:
            self.counts[f"report_{f.report}"] += 1
            self.link.publish(
                {
                    "type": "safety_report",
                    "report": str(f.report),
                    "field": f.field,
                    "requested": _plain(f.requested),
                    "applied": _plain(f.applied),
                }
            )

    # --- CAN task ------------------------------------------------------------------------------

    async def _can(self) -> None:
        loop = asyncio.get_running_loop()
        if self._reader is None:
            self._start_reader(loop)
        period_s = self.config.node.cycle_time_ms / 1000
        state_every = self._state_every()
        try:
            deadline = loop.time()
            cycle = 0
            prompted = False
            while not self._done.is_set():
                sent_at = loop.time()
                self.tx_cycle(state=cycle % state_every == 0)
                if self.bus.gone:
                    self._try_reopen(loop)
                cycle += 1
                deadline += period_s
                now = loop.time()
                if now > deadline + period_s:  # fell far behind: start from now
                    self.counts["tx_overrun"] += 1
                    deadline = now
                # A fresh command may follow a cycle frame at once, another fresh command half
                # a cycle after it: at most about twice the cycle rate.
                earliest = sent_at + period_s / 2 if prompted else sent_at
                prompted = await self._wait_for_cycle(deadline, earliest)
                if prompted:
                    # A fresh command: send it now, and hold the next cycle frame a quarter
                    # cycle longer, so that a stack at the cycle rate is sent on its commands.
                    self.counts["tx_prompt"] += 1
                    deadline = loop.time() + period_s / 4
                    continue
                # Let a command that arrived during the precise sleep reach the safety task
                # (datagram -> queue -> task: two turns of the loop), so this frame carries it.
                await asyncio.sleep(0)
                await asyncio.sleep(0)
                lateness = loop.time() - deadline
                self.tx_lateness_ns.append(round(lateness * 1e9))
        finally:
            self._stop_reader(join=True)

    def _start_reader(self, loop: asyncio.AbstractEventLoop) -> None:
        self._rx_error = None
        self._reader = BusReader(self.bus.bus, loop, self.on_frame, self.on_rx_error)
        self._reader.start()

    def _stop_reader(self, *, join: bool = False) -> None:
        if self._reader is not None:
            self._reader.stop(join=join)
            self._reader = None

    def _try_reopen(self, loop: asyncio.AbstractEventLoop) -> None:
        """The interface went away: reopen it, with a doubling backoff.

        The first attempt after ``reopen_backoff_ms``, then doubling up to
        ``reopen_backoff_max_ms``. The TX cycle goes on meanwhile.
        """
        now_ns = self.clock()
        b = self.config.bus
        if self._reopen_backoff_ns == 0:
            self._reopen_backoff_ns = round(b.reopen_backoff_ms * NS_PER_MS)
            self._reopen_at_ns = now_ns + self._reopen_backoff_ns
            self.log.error("bus_gone", channel=str(self.bus.bus.channel_info), error=self._why())
            return
        if now_ns < self._reopen_at_ns:
            return
        self._stop_reader()
        try:
            self.bus.reopen()
        except BusError as err:
            self.counts["bus_reopen_failed"] += 1
            limit_ns = round(b.reopen_backoff_max_ms * NS_PER_MS)
            self._reopen_backoff_ns = min(2 * self._reopen_backoff_ns, limit_ns)
            self._reopen_at_ns = now_ns + self._reopen_backoff_ns
            self.log.warning(
                "bus_reopen_failed", error=str(err), retry_in_ms=self._reopen_backoff_ns / 1e6
            )
            return
        self._reopen_backoff_ns = 0
        self._failed_cycles = 0
        self._bus_ok = True
        self._start_reader(loop)
        self._recovered("bus_reopened")

    def _why(self) -> str | None:
        return str(self._rx_error) if self._rx_error is not None else None

    def _recovered(self, event: str) -> None:
        """The bus is back: the vehicle may have dropped out of by-wire, so disengage."""
        self.counts[event] += 1
        self.platform.handle_mode_change_request(Mode.MANUAL)
        self._last_mode_request = Mode.MANUAL
        self.supervisor.require_engage()
        self.log.warning(event, action="disengaged: control returns after an engage")
        self.publish_status()

    async def _wait_for_cycle(self, deadline: float, earliest_prompt: float) -> bool:
        """Sleep until ``deadline``; return True early when a fresh command should go out now.

        A fresh command goes out at once (``tx_on_command``) from ``earliest_prompt`` on.
        The loop's timers wake in whole milliseconds (epoll), so the last ``_FINE_S`` before a
        deadline are slept precisely with ``time.sleep``, holding the loop that long at most.
        """
        loop = asyncio.get_running_loop()
        while True:
            now = loop.time()
            if self._tx_prompt and now >= earliest_prompt:
                self._tx_prompt = False
                return True
            if now >= deadline - _FINE_S:
                time.sleep(max(0.0, deadline - loop.time()))
                return False
            wake_at = deadline - _FINE_S
            if self._tx_prompt:
                wake_at = min(wake_at, earliest_prompt)
            waiter = loop.create_future()
            self._tx_waiter = waiter
            timer = loop.call_at(wake_at, _resolve, waiter)
            try:
                await waiter
            finally:
                timer.cancel()
                self._tx_waiter = None

    def _prompt_tx(self) -> None:
        """A fresh command is ready: wake the TX cycle."""
        self._tx_prompt = True
        if self._tx_waiter is not None:
            _resolve(self._tx_waiter)

    def _state_every(self) -> int:
        state_ms = getattr(self.platform, "state_cycle_ms", None) or self.config.node.cycle_time_ms
        return max(1, round(state_ms / self.config.node.cycle_time_ms))

    def tx_cycle(self, *, state: bool = True) -> None:
        """One TX cycle: decide what goes out and send it through the platform."""
        now_ns = self.clock()
        phase = self._tick(now_ns)
        if phase in (Phase.STOPPING, Phase.HOLDING):
            stop = self.supervisor.stop_command(now_ns)
            hazard = ViFeature.HAZARD_LIGHTS in self.platform.features()
            control, state_cmd = self.intake.stop_commands(stop, now_ns, hazard=hazard)
            state = True
        elif phase is Phase.ACTIVE and self.control is not None:
            control, state_cmd = self.control, self.state
        else:
            control, state_cmd = self.intake.neutral(), VehicleStateCommand()
        self._tx_prompt = False  # whatever is fresh goes out in this frame
        self._tx_started = True
        status = self.platform.send_control_command(control)
        if state:
            self.platform.send_state_command(state_cmd)
        failed = status is PlatformStatus.BUS_ERROR
        self._failed_cycles = self._failed_cycles + 1 if failed else 0
        self._bus_ok = self._failed_cycles < self.config.bus.failed_cycles_critical
        self.counts[f"tx_{status}"] += 1
        self._sent_motion = _motion(control, self.sm.odometry.velocity_mps)
        if self._pending_arrival_ns is not None:
            self.latencies_ns.append(self.clock() - self._pending_arrival_ns)
            self._pending_arrival_ns = None
        # The TX cycle runs: that is what the systemd watchdog watches (a critical fault is the
        # gateway's own to handle, with the safe stop and the bus reopen).
        if self.notify.watchdog_interval_s is not None:
            last = self._seen.get("watchdog_ping", 0)
            if now_ns - last >= self.notify.watchdog_interval_s * 1e9:
                self._seen["watchdog_ping"] = now_ns
                self.notify.watchdog()

    def on_frame(self, frame: can.Message) -> None:
        """A frame from the bus (in the loop thread)."""
        now_ns = self.clock()
        if self.recorder is not None:
            self.recorder.on_message_received(frame)
        self.counts["rx_frames"] += 1
        if frame.is_error_frame:
            health = self.bus_health
            recoveries = health.recoveries
            health.on_error_frame(frame.arbitration_id, bytes(frame.data), now_ns)
            if health.recoveries > recoveries:
                self._recovered("bus_off_recovered")
            return
        status = self.platform.update(frame, now_ns)
        if status is PlatformStatus.FOREIGN:
            if len(self._foreign_ids) < 16:
                self._foreign_ids.add(frame.arbitration_id)
            if not self._foreign(now_ns):
                self.log.error(
                    "foreign_sender", id=f"0x{frame.arbitration_id:X}", action="safe stop"
                )
            self._foreign_ns = now_ns
        self._take_reports()

    def _foreign(self, now_ns: int) -> bool:
        """Another node sent one of our command ids within ``foreign_sender_hold_ms``."""
        last = self._foreign_ns
        hold_ns = self.config.watchdog.foreign_sender_hold_ms * NS_PER_MS
        return last is not None and now_ns - last <= hold_ns

    def on_rx_error(self, exc: Exception) -> None:
        """The bus failed while receiving: the reader ended, the bus must be reopened."""
        self._rx_error = exc
        self.counts["rx_error"] += 1
        self.bus.mark_gone()

    def _take_reports(self) -> None:
        p = self.platform
        odometry, state, extras = p.odometry, p.state_report, p.extras
        if odometry is not None and self._seen.get("odometry") != odometry.received_ns:
            self._seen["odometry"] = odometry.received_ns
            self.sm.update(odometry.value, None)
            self._publish_findings(self.sm.findings())
            self.link.publish({"type": "vehicle_odometry", **_builtins(odometry.value)})
        if state is not None and self._seen.get("state") != state.received_ns:
            self._seen["state"] = state.received_ns
            self.sm.update(None, state.value)
            self._publish_findings(self.sm.findings())
            self.link.publish({"type": "vehicle_state_report", **_builtins(state.value)})
        if extras is not None and self._seen.get("extras") != extras.received_ns:
            self._seen["extras"] = extras.received_ns
            last = self._seen.get("extras_published", 0)
            if extras.received_ns - last >= 100 * NS_PER_MS:  # 10 Hz is plenty
                self._seen["extras_published"] = extras.received_ns
                self.link.publish(
                    {
                        "type": "platform_report",
                        "received_ns": extras.received_ns,
                        **_builtins(extras.value),
                    }
                )

    # --- watchdog task -------------------------------------------------------------------------

    def _tick(self, now_ns: int) -> Phase:
        stale = self.platform.stale_reports(now_ns)
        phase = self.supervisor.tick(
            now_ns,
            self._sent_motion,
            stale_reports=bool(stale),
            reports_seen=self.platform.odometry is not None,
            bus_ok=self._bus_ok and not self.bus.gone and self.bus_health.critical(now_ns) is None,
            foreign_sender=self._foreign(now_ns),
            vehicle_fault=bool(self.platform.vehicle_faults()),
        )
        if phase is not self.phase:
            level = self.log.warning if phase in (Phase.STOPPING, Phase.HOLDING) else self.log.info
            level(
                "phase",
                phase=str(phase),
                was=str(self.phase),
                reason=str(self.supervisor.reason) if self.supervisor.reason else None,
                critical=sorted(self.supervisor.critical),
                stale=list(stale),
            )
            self.phase = phase
            if phase is Phase.STOPPING:
                self._prompt_tx()  # the first stop frame goes out now, not at the next cycle
            self.publish_status()
            self.notify.status(self.status_line())
        return phase

    async def _watchdog(self, shutdown: asyncio.Event) -> None:
        # A second line besides the TX cycle's own tick and the timer at each command's expiry,
        # at half a cycle (the frequent wake also keeps the TX cycle's timing tight, measured).
        period_s = self.config.node.cycle_time_ms / 2000
        summary_ns = round(self.config.node.summary_interval_s * 1e9)
        last_summary = last_status = self.clock()
        while not shutdown.is_set():
            now_ns = self.clock()
            self._tick(now_ns)
            if not self._ready and self.platform.odometry is not None:
                self._ready = True
                self.notify.ready(self.status_line())
                self.log.info("ready", platform=type(self.platform).name)
            if now_ns - last_status >= 1_000_000_000:
                last_status = now_ns
                self.publish_status()
            if now_ns - last_summary >= summary_ns:
                self._summary(now_ns - last_summary)
                last_summary = now_ns
            await asyncio.sleep(period_s)
        await self._orderly_stop()

    async def _orderly_stop(self) -> None:
        """SIGTERM/SIGINT: stop the car if it moves, then disengage, then end the tasks.

        From here on the intake refuses everything (an engage cannot undo the shutdown). The
        vehicle is handed back at measured standstill, or at the stop's bound (an error).
        """
        self.intake.close()
        self.notify.stopping()
        s = self.supervisor
        moving = not s.may_disengage(self.clock(), self.sm.odometry.velocity_mps)
        self.log.info("stopping", moving=moving)
        if self.platform.engaged and moving:
            s.stop(StopReason.SHUTDOWN, self.clock(), self._sent_motion)
            while not s.may_disengage(self.clock(), self.sm.odometry.velocity_mps):
                await asyncio.sleep(self.config.node.cycle_time_ms / 1000)
            if s.stop_overdue(self.clock()):
                self.log.error(
                    "stop_bound_reached",
                    velocity_mps=self.sm.odometry.velocity_mps,
                    action="disengaged while moving",
                )
        self.platform.handle_mode_change_request(Mode.MANUAL)
        await asyncio.sleep(3 * self.config.node.cycle_time_ms / 1000)  # disengaged frames out
        self.publish_status()
        self._finish()

    # --- status --------------------------------------------------------------------------------

    def status(self) -> dict[str, object]:
        """What the gateway is doing, for the link and the logs."""
        now_ns = self.clock()
        return {
            "type": "status",
            "phase": str(self.supervisor.phase),
            "reason": str(self.supervisor.reason) if self.supervisor.reason else None,
            "critical": sorted(str(c) for c in self.supervisor.critical),
            "engaged": self.platform.engaged,
            "control_command": self.kind,
            "features": sorted(str(f) for f in self.features),
            "stale_reports": list(self.platform.stale_reports(now_ns)),
            "bus": self._bus_state(now_ns),
            "counters": {
                **self.counts,
                **self.link.counts,
                **self.platform.counters,
                **self.bus.counts,
                **self.bus_health.counts,
            },
        }

    def _bus_state(self, now_ns: int) -> str:
        if self.bus.gone:
            return "gone"
        if self._failed_cycles:
            return "send_failing"
        return self.bus_health.state(now_ns)

    def status_line(self) -> str:
        """A short line for systemd."""
        s = self.supervisor
        engaged = "engaged" if self.platform.engaged else "disengaged"
        line = f"{s.phase}, {engaged}"
        if s.reason:
            line += f", {s.reason}"
        return line

    def publish_status(self) -> None:
        """Send the status to every subscriber."""
        self.link.publish(self.status())

    def _summary(self, interval_ns: int) -> None:
        seconds = interval_ns / 1e9
        lat = sorted(self.latencies_ns)
        p50 = lat[len(lat) // 2] / 1e3 if lat else None
        p99 = lat[min(len(lat) - 1, int(len(lat) * 0.99))] / 1e3 if lat else None
        counts = dict(self.counts)
        self.log.info(
            "summary",
            seconds=round(seconds, 1),
            phase=str(self.supervisor.phase),
            engaged=self.platform.engaged,
            accepted=self.link.counts.get("accepted", 0),
            rejected=sum(v for k, v in self.link.counts.items() if k.startswith("rejected_")),
            dropped_old=counts.get("old_data", 0) + counts.get("out_of_order", 0),
            rx_frames=counts.get("rx_frames", 0),
            tx_ok=counts.get("tx_ok", 0),
            latency_p50_us=p50,
            latency_p99_us=p99,
            subscribers=self.link.subscribers,
        )


def _resolve_if(future: asyncio.Future[None] | None) -> None:
    if future is not None:
        _resolve(future)


def _resolve(future: asyncio.Future[None]) -> None:
    if not future.done():
        future.set_result(None)


def _model(message: protocol.Inbound) -> Message:
    """The intake's value of a link message."""
    model = protocol.to_message(message)
    assert model is not None  # noqa: S101 (the link queues commands and mode changes only)
    return model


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


def _plain(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, int | float | str | bool) or value is None:
        return value
    return str(value)


def _builtins(value: object) -> dict[str, object]:
    out = msgspec.to_builtins(value)
    assert isinstance(out, dict)  # noqa: S101 (a dataclass encodes to a dict)
    return out
