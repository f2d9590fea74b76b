"""The gateway: the node's tasks under one TaskGroup, between the command link and the CAN bus.

The wiring, the timers and the lifecycle; every decision is the node core's
(:mod:`vigateway.node.core`). The tasks: **safety** acts on what the command link
(:mod:`vigateway.link.server`) queued; **can** is the TX cycle (:mod:`vigateway.node.tx`), the bus
guard (:mod:`vigateway.node.busguard`) reading the bus on the loop; **watchdog** feeds the
supervisor (:mod:`vigateway.node.watchdog`); **ros2** the DDS link when it is on. A task that
fails ends the group: the car is stopped, then disengaged (:mod:`vigateway.node.handback`), and
the error propagates; an orderly shutdown (SIGTERM, SIGINT) stops a moving car, then disengages.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import time
from collections import Counter
from collections.abc import Callable
from typing import TYPE_CHECKING

import can
import structlog

from vigateway.bus import ManagedBus
from vigateway.config import Config
from vigateway.errors import BusError, ConfigError, LinkError
from vigateway.link.auth import Verifier, load_key
from vigateway.link.server import LinkServer, Received
from vigateway.messages import NS_PER_MS, Emergency
from vigateway.node.busguard import BusGuard
from vigateway.node.core import NodeCore
from vigateway.node.handback import HandBack
from vigateway.node.reporting import Reporter
from vigateway.node.sdnotify import SdNotify
from vigateway.node.tx import TxSchedule
from vigateway.node.watchdog import Watchdog
from vigateway.platforms.interface import PlatformInterface
from vigateway.safety.intake import Message, Rejected

if TYPE_CHECKING:
    from vigateway.ros2.link import Ros2Link

_SLICE_NS, _BATCH = 1_000_000, 8  # the safety task's turn: a slow machine keeps up too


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
        self.config, self.bus, self.platform = config, bus, platform
        self.recorder, self.clock = recorder, clock
        self.log = structlog.get_logger("vigateway")
        self.counts: Counter[str] = Counter()
        self.core = core = NodeCore(
            config, platform, start_ns=clock(), counts=self.counts, on_fresh=self._fresh
        )
        self.sm, self.supervisor, self.intake = core.sm, core.supervisor, core.intake
        self.queue: asyncio.Queue[Received | None] = asyncio.Queue(config.link.queue_size)
        self.link = LinkServer(config.link, self.queue, clock=clock, screen=core.screen)
        if config.link.key_file is not None:
            key = load_key(config.link.key_file)
            self.link.verifier = Verifier(key, config.link.auth_max_age_ms)
        self.listening = asyncio.Event()
        """Set once the link's sockets are open (``link.udp_address`` is known)."""
        self.guard = BusGuard(
            bus, config, counts=self.counts, clock=clock, on_frame=self.on_frame,
            on_recovered=core.recovered,
        )  # fmt: skip
        self.schedule = TxSchedule(config.node.cycle_time_ms, platform.state_cycle_ms, self.counts)
        self.reporter = Reporter(
            link=self.link, platform=platform, sm=self.sm, supervisor=self.supervisor,
            guard=self.guard, counts=self.counts, kind=config.node.control_command,
            features=core.features, clock=clock,
        )  # fmt: skip
        self.watchdog = Watchdog(
            supervisor=self.supervisor, platform=platform, guard=self.guard,
            reporter=self.reporter, schedule=self.schedule, notify=notify or SdNotify({}),
            clock=clock, motion=lambda: core.sent_motion, latched=core.latch.latched,
        )  # fmt: skip
        core.attach(guard=self.guard, reports=self.reporter, watchdog=self.watchdog)
        self.status = self.reporter.status  # what the gateway is doing, for the link and logs
        self.bus_health = self.guard.health  # the controller's state and its error frames
        self.tx_lateness_ns = self.schedule.lateness_ns  # how late each cycle's frame went
        self.ending = HandBack(
            core, guard=self.guard, reporter=self.reporter, notify=lambda: self.watchdog.notify,
            tx_cycle=self.tx_cycle, clock=clock, cycle_s=config.node.cycle_time_ms / 1000,
        )  # fmt: skip
        self._done = asyncio.Event()
        self.handed_back: str | None = None
        """How the vehicle was handed back at the end (for the command line), once it was."""
        self._expiry: asyncio.TimerHandle | None = None
        self.ros2 = self._ros2_link() if config.ros2.enabled else None

    def _ros2_link(self) -> Ros2Link:
        try:
            from vigateway.ros2.link import Ros2Link  # noqa: PLC0415 (the optional extra)
        except ImportError as err:
            msg = f"the ROS 2 link needs the ros2 extra ({err.name} is missing): "
            where = str(self.config.path) if self.config.path else None
            raise ConfigError(
                msg + "pip install 'vigateway[ros2]'", path=where, key="ros2.enabled"
            ) from err
        link = Ros2Link(
            self.config.ros2, admit=self.admit, set_emergency=self._emergency, clock=self.clock,
            realtime_stamps=self.config.node.stamp_clock == "realtime", counts=self.counts,
        )  # fmt: skip
        self.reporter.sinks.append(link.publish_report)
        return link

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
                    tg.create_task(self._done.wait(), name="ingest")  # the link, on the loop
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
            self.watchdog.notify.close()

    async def _ros2(self, link: Ros2Link) -> None:
        """The ROS 2 link until the gateway is done; each second, a look for another gateway."""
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

    async def _listen_first(self) -> None:
        """Hear the bus (and DDS) before sending: another gateway may already drive this."""
        self.guard.start_reader(asyncio.get_running_loop())
        listen_s = max(self.config.node.startup_listen_ms, 3 * self.config.node.cycle_time_ms)
        await asyncio.sleep(listen_s / 1000)
        if self.guard.heard_foreign():
            ids = ", ".join(f"0x{i:X}" for i in sorted(self.guard.foreign_ids))
            msg = f"frames with this gateway's command ids ({ids}) are already on the bus: "
            raise BusError(msg + "another node drives this vehicle; not starting")
        others = self.ros2.other_gateways() if self.ros2 is not None else []
        if others:
            msg = f"another vehicle interface is on DDS domain {self.config.ros2.domain_id} "
            raise LinkError(
                msg + f"({'; '.join(others)}): one stack would drive both; not starting"
            )
        self.guard.foreign_ids.clear()
        self.guard.sending = True

    # --- the link's messages -------------------------------------------------------------------

    async def _safety(self) -> None:
        """Act on the link's messages; the TX cycle first.

        A queue that is never empty would keep the loop here (a get from a non-empty queue
        does not yield): after ``_BATCH`` messages and ``_SLICE_NS`` of work the task lets the
        timers run.
        """
        queue = self.queue
        while True:
            item = await queue.get()
            started_ns, done = self.clock(), 0
            while item is not None:
                self.handle(item)
                done += 1
                if queue.empty():
                    break
                if done >= _BATCH and self.clock() - started_ns > _SLICE_NS:
                    await asyncio.sleep(0)
                    started_ns, done = self.clock(), 0
                item = queue.get_nowait()
            if item is None:
                return

    def handle(self, item: Received) -> None:
        """Act on one message the link screened and queued; answer it if it is refused."""
        result = self.core.intake_pass(
            item.message, item.arrived_ns, clock_offset_ns=self._offset()
        )
        if result is not None:
            self.link.reject(item.addr, item.transport, item.json, str(result.code), result.reason)

    def admit(self, message: Message | Emergency, arrived_ns: int) -> Rejected | None:
        """A command of the ROS 2 link (screened here): acted on, or why not."""
        return self.core.admit(message, arrived_ns, clock_offset_ns=self._offset())

    def _offset(self) -> int | None:
        """Realtime minus monotonic now, if the stack stamps on CLOCK_REALTIME (a step moves it)."""
        if self.config.node.stamp_clock == "realtime":
            return time.time_ns() - time.monotonic_ns()
        return None

    def _fresh(self, arrived_ns: int) -> None:
        """A control command was admitted: its expiry is watched, and it goes out soon."""
        if self._expiry is not None:
            self._expiry.cancel()
        timeout_ns = self.config.watchdog.command_timeout_ms * NS_PER_MS
        delay_s = (arrived_ns + timeout_ns - self.clock()) / 1e9 + 0.0005
        self._expiry = asyncio.get_running_loop().call_later(max(0.0, delay_s), self._expired)
        if self.config.node.tx_on_command:
            self.schedule.prompt()

    def _expired(self) -> None:
        if not self._done.is_set():
            self.watchdog.tick(self.clock())

    def _emergency(self, on: bool) -> None:
        if not self._done.is_set():
            self.core.emergency(on, self.clock())

    # --- the bus -------------------------------------------------------------------------------

    async def _can(self) -> None:
        loop = asyncio.get_running_loop()
        if not self.guard.reading:
            self.guard.start_reader(loop)
        try:
            await self.schedule.run(self.tx_cycle, lambda: self.guard.after_cycle(loop), self._done)
        finally:
            self.guard.stop_reader(join=True)

    def tx_cycle(self, *, state: bool = True) -> None:
        """One TX cycle: the core decides and sends; the command's latency is measured."""
        self.schedule.sent()  # whatever is fresh goes out in this frame
        arrived_ns = self.core.tx(self.clock(), state=state)
        if arrived_ns is not None:
            self.reporter.latency(self.clock() - arrived_ns)

    def on_frame(self, frame: can.Message) -> None:
        """A frame from the bus (in the loop thread)."""
        if self.recorder is not None:
            self.recorder.on_message_received(frame)
        self.core.frame(frame, self.clock())

    # --- the end -------------------------------------------------------------------------------

    async def _watchdog(self, shutdown: asyncio.Event) -> None:
        await self.watchdog.run(shutdown, self.config.node.summary_interval_s)
        await self._orderly_stop()

    async def _last_resort(self, err: BaseException) -> None:
        """A task failed (or the gateway was cancelled): stop the car, then hand it back."""
        self._done.set()
        self.handed_back = await self.ending.last_resort(err)

    async def _orderly_stop(self) -> None:
        """SIGTERM/SIGINT: stop the car if it moves, then disengage, then end the tasks."""
        self.handed_back = await self.ending.orderly()
        self._done.set()
        self.schedule.wake()
        while True:  # the safety task's end-of-queue marker
            try:
                self.queue.put_nowait(None)
            except asyncio.QueueFull:
                self.queue.get_nowait()  # drop the oldest: nothing is acted on any more
            else:
                return
