"""The end of a gateway: the car stopped if it moves, then handed back (disengaged).

One rule for both ways a gateway ends. An orderly shutdown (SIGTERM, Ctrl-C) closes the intake
and lets the TX cycle play the stop; a task that failed leaves no TX cycle, so the stop's frames
are sent from here, hazards on. Either way the vehicle is disengaged at measured standstill, or
at the stop's bound (an error: it still moves), never while it moves otherwise.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable

import structlog

from vigateway.messages import Mode
from vigateway.node.busguard import BusGuard
from vigateway.node.core import NodeCore
from vigateway.node.reporting import Reporter
from vigateway.node.sdnotify import SdNotify
from vigateway.safety.supervisor import StopReason

_HANDED_BACK = {
    "bound": "disengaged: still moving after the stop's bound",
    "unsent": "disengaged: the stop frames could not be sent",
    "unplayable": "disengaged: the stop could not be played",
}


class HandBack:
    """The stop, then the disengage, for :class:`~vigateway.node.gateway.Gateway`."""

    def __init__(  # noqa: PLR0913 (the parts it ends with, by keyword)
        self,
        core: NodeCore,
        *,
        guard: BusGuard,
        reporter: Reporter,
        notify: Callable[[], SdNotify],
        tx_cycle: Callable[[], None],
        clock: Callable[[], int],
        cycle_s: float,
    ) -> None:
        self.core = core
        self.guard = guard
        self.reporter = reporter
        self.notify = notify
        self.tx_cycle = tx_cycle
        self.clock = clock
        self.cycle_s = cycle_s
        self.log = structlog.get_logger("vigateway")

    async def stop(self, reason: StopReason, *, play: bool) -> str:
        """Stop the car if it moves, until measured standstill or the stop's bound.

        ``play``: the TX cycle is gone (a task failed), so the stop's frames are sent from here
        and a cancellation does not cut the stop short. Returns how it ended: ``standstill``,
        ``bound`` (still moving), ``unsent`` (the frames could not be sent), ``not moving``.
        """
        core = self.core
        if not core.needs_stop(reason, self.clock()):
            return "not moving"
        if play and not self.guard.reading:
            self.guard.start_reader(asyncio.get_running_loop())
        failures = 0
        while not core.may_hand_back(self.clock()):
            if play:
                try:
                    self.tx_cycle()
                    failures = 0
                except Exception:
                    failures += 1
                    if failures >= 3:
                        return "unsent"
            try:
                await asyncio.sleep(self.cycle_s)
            except asyncio.CancelledError:
                if not play:
                    raise
        return "bound" if core.supervisor.stop_overdue(self.clock()) else "standstill"

    async def last_resort(self, err: BaseException) -> str | None:
        """A task failed (or the gateway was cancelled): the stop played, then disengaged.

        Returns how the vehicle was handed back (None: nothing was ever sent, so nothing is
        handed back). Nothing here may hide the error that ended the gateway.
        """
        if not self.core.tx_started:
            with contextlib.suppress(Exception):
                self.log.error("gateway_failed", action="none: nothing was sent", error=repr(err))
            return None
        with contextlib.suppress(Exception):
            self.log.error("gateway_failed", action="safe stop", error=repr(err))
        try:
            ended = await self.stop(StopReason.GATEWAY_ERROR, play=True)
        except Exception:
            ended = "unplayable"
        action = _HANDED_BACK.get(ended, "disengaged at standstill")
        status: object = "failed"
        platform = self.core.platform
        with contextlib.suppress(Exception):
            platform.handle_mode_change_request(Mode.MANUAL)
        for _ in range(3):
            with contextlib.suppress(Exception):
                status = str(platform.send_disengaged())
            with contextlib.suppress(asyncio.CancelledError):
                await asyncio.sleep(self.cycle_s)
        with contextlib.suppress(Exception):
            self.log.error("gateway_failed", action=action, status=status)
        return action

    async def orderly(self) -> str:
        """SIGTERM/SIGINT: the intake closed, the stop if the car moves, then disengaged.

        From here on the intake refuses everything (an engage cannot undo the shutdown).
        Returns how the vehicle was handed back.
        """
        core = self.core
        core.intake.close()
        self.notify().stopping()
        speed = core.sm.odometry.velocity_mps
        self.log.info("stopping", moving=not core.may_hand_back(self.clock()))
        handed_back = "disengaged at standstill" if core.platform.engaged else "it was not engaged"
        ended = await self.stop(StopReason.SHUTDOWN, play=False)
        if ended != "not moving":
            handed_back = f"stopped the car from {speed:.1f} m/s, then disengaged at standstill"
        if ended == "bound":
            now = core.sm.odometry.velocity_mps
            self.log.error("stop_bound_reached", velocity_mps=now, action="disengaged while moving")
            handed_back = (
                f"stopped from {speed:.1f} m/s; disengaged still moving at "
                f"{now:.1f} m/s (the stop's bound)"
            )
        core.platform.handle_mode_change_request(Mode.MANUAL)
        await asyncio.sleep(3 * self.cycle_s)  # the disengaged frames out
        self.reporter.publish_status()
        return handed_back
