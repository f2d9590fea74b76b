"""The simulated vehicle's DBW ECU: the mapping seen from the vehicle side.

It decodes the gateway's command frames with the same codecs the gateway encodes them with, and
sends the report messages at their cycle times with correct counters and checksums, encoded from
the :class:`~vigateway.sim.model.VehicleModel`. :class:`SimEcu` itself does no I/O and reads no
clock: :func:`serve` runs it on a python-can bus.

Fault injection (:class:`Faults`): stop sending a report, freeze it (the same bytes again),
corrupt its checksum, skip counter values; on the model, a stuck gear and a driver override.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from vigateway.bus import BusReader
from vigateway.errors import BusError
from vigateway.messages import NS_PER_MS, ReportedMode
from vigateway.platforms.integrity import CounterCheck, RollingCounter
from vigateway.platforms.mapping import DecodedFrame, MessageCodec, VehicleMapping
from vigateway.safety.intake import tire_angle_for_curvature
from vigateway.sim.model import VehicleModel, VehicleParams

ENABLE_TIMEOUT_NS = 200 * NS_PER_MS
"""The ECU drops out of by-wire when enable requests stop for this long."""

_CONTROL = {
    "accel_mps2": "accel_mps2",
    "speed_mps": "speed_mps",
    "steer_rad": "steer_rad",
    "throttle": "throttle_pct",
    "brake": "brake_pct",
    "steer": "raw_steer_pct",
}
_BODY = ("gear", "blinker", "headlight", "wiper")
_FLAGS = ("horn", "hand_brake")


@dataclass(slots=True)
class Faults:
    """Report messages (by DBC name) to misbehave on."""

    silent: set[str] = field(default_factory=set)
    frozen: set[str] = field(default_factory=set)
    bad_checksum: set[str] = field(default_factory=set)
    skip_counter: set[str] = field(default_factory=set)
    reported: dict[str, float] = field(default_factory=dict)
    """Report targets held at a value (``{"fault.brake": 1.0}``, ``{"dbw.ready": 0.0}``)."""


class SimEcu:
    """Serves a :class:`VehicleModel` through a mapping."""

    def __init__(
        self,
        mapping: VehicleMapping,
        model: VehicleModel | None = None,
        faults: Faults | None = None,
        enable_timeout_ns: int = ENABLE_TIMEOUT_NS,
    ) -> None:
        if enable_timeout_ns <= 0:
            msg = f"enable_timeout_ns must be > 0, got {enable_timeout_ns}"
            raise ValueError(msg)
        self.mapping = mapping
        self.enable_timeout_ns = enable_timeout_ns
        self.model = model or VehicleModel(VehicleParams(wheelbase_m=mapping.platform.wheelbase_m))
        self.faults = faults or Faults()
        self.counts: Counter[str] = Counter()
        self.last_decoded: dict[str, DecodedFrame] = {}
        self._commands = {(c.frame_id, c.is_extended): c for c in mapping.tx}
        self._checks = {c.name: CounterCheck(c.counter_bits) for c in mapping.tx if c.counter_bits}
        self._enables: dict[str, tuple[bool, int]] = {}
        self._counters = {c.name: RollingCounter(c.counter_bits or 8) for c in mapping.rx}
        self._next_due: dict[str, int] = {}
        self._last_bytes: dict[str, bytes] = {}
        self._now_ns: int | None = None

    # --- commands in ---------------------------------------------------------------------------

    def codec_for(self, frame: can.Message) -> MessageCodec | None:
        """The command codec of a frame's id, if it is one of the gateway's messages."""
        return self._commands.get((frame.arbitration_id, frame.is_extended_id))

    def receive(self, frame: can.Message, now_ns: int) -> bool:
        """Take one frame from the bus; return whether it was a good command frame."""
        codec = self.codec_for(frame)
        if codec is None:
            self.counts["not_a_command"] += 1
            return False
        if len(frame.data) != codec.length:
            self.counts["wrong_length"] += 1
            return False
        decoded = codec.decode(bytes(frame.data))
        check = self._checks.get(codec.name)
        if not decoded.checksum_ok or (
            check is not None and decoded.counter is not None and not check.check(decoded.counter)
        ):
            self.counts["rejected"] += 1
            return False
        self.counts[codec.name] += 1
        self.last_decoded[codec.name] = decoded
        if decoded.enable is not None:
            self._enables[codec.name] = (decoded.enable, now_ns)
        self._refresh_engagement(now_ns)
        if decoded.enable if decoded.enable is not None else self.model.dbw_engaged:
            self._apply(decoded)
        return True

    def _refresh_engagement(self, now_ns: int) -> None:
        recent = [on for on, t in self._enables.values() if now_ns - t <= self.enable_timeout_ns]
        self.model.engage_requested = bool(recent) and all(recent)

    def _apply(self, decoded: DecodedFrame) -> None:
        commands = self.model.commands
        for name, value in decoded.values.items():
            if name in _CONTROL:
                setattr(commands, _CONTROL[name], value)
            elif name == "curvature":  # a kit that steers by curvature: its tire angle
                wheelbase = self.mapping.platform.wheelbase_m
                commands.steer_rad = tire_angle_for_curvature(value, wheelbase)
            elif self.model.dbw_engaged and name in _BODY:
                self.model.command_body(name, round(value))
            elif self.model.dbw_engaged and name in _FLAGS:
                self.model.command_body(name, bool(round(value)))

    # --- time ----------------------------------------------------------------------------------

    def step(self, now_ns: int) -> None:
        """Advance the model to ``now_ns``."""
        if self._now_ns is not None:
            self.model.step((now_ns - self._now_ns) / 1e9)
        self._now_ns = now_ns
        self._refresh_engagement(now_ns)

    # --- reports out ---------------------------------------------------------------------------

    def report_values(self) -> dict[str, float]:
        """Everything the vehicle can report, by mapping target."""
        m = self.model
        values: dict[str, float] = {
            "odometry.velocity_mps": m.velocity_mps,
            "odometry.front_wheel_angle_rad": m.steer_rad,
            "odometry.rear_wheel_angle_rad": 0.0,
            "state.gear": float(m.gear),
            "state.blinker": float(m.blinker),
            "state.headlight": float(m.headlight),
            "state.wiper": float(m.wiper),
            "state.horn": float(m.horn),
            "state.hand_brake": float(m.hand_brake),
            "state.fuel": round(m.fuel_pct),
            "state.mode": float(ReportedMode.AUTONOMOUS if m.dbw_engaged else ReportedMode.MANUAL),
            "dbw.engaged": float(m.dbw_engaged),
            "dbw.ready": 1.0,  # the simulated kit is always ready to be enabled
            "dbw.driver_override": float(m.driver_override),
        }
        for codec in self.mapping.rx:
            for target in codec.targets:
                if target.startswith("extra.wheel_speed"):
                    values[target] = m.wheel_speed_radps
                else:
                    values.setdefault(target, 0.0)
        values.update(self.faults.reported)
        return values

    def due_reports(self, now_ns: int) -> list[can.Message]:
        """The report frames due at ``now_ns``, each at its own cycle time."""
        frames = []
        values: dict[str, float] | None = None
        for codec in self.mapping.rx:
            due = self._next_due.setdefault(codec.name, now_ns)
            if now_ns < due:
                continue
            cycle_ns = round(codec.cycle_ms * NS_PER_MS)
            self._next_due[codec.name] = (
                due + cycle_ns if now_ns - due < cycle_ns else now_ns + cycle_ns
            )
            if codec.name in self.faults.silent:
                continue
            values = values if values is not None else self.report_values()
            frames.append(self._report(codec, values))
        return frames

    def _report(self, codec: MessageCodec, values: dict[str, float]) -> can.Message:
        name = codec.name
        if name in self.faults.frozen and name in self._last_bytes:
            data = self._last_bytes[name]
        else:
            counter = self._counters[name]
            if name in self.faults.skip_counter:
                counter.next()
            data = codec.encode(values, enable=False, counter=counter.next())
            if name in self.faults.bad_checksum:
                data = codec.corrupt_checksum(data)
            self._last_bytes[name] = data
        return can.Message(
            arbitration_id=codec.frame_id, is_extended_id=codec.is_extended, data=data
        )


async def serve(
    bus: can.BusABC,
    ecu: SimEcu,
    stop: asyncio.Event,
    *,
    tick_ms: float = 5.0,
    clock: Callable[[], int] = time.monotonic_ns,
) -> None:
    """Run the ECU on ``bus`` until ``stop`` is set, on absolute deadlines of ``clock``."""
    loop = asyncio.get_running_loop()
    inbox: list[can.Message] = []
    failed: list[Exception] = []
    reader = BusReader(bus, loop, inbox.append, failed.append)
    reader.start()
    try:
        deadline = loop.time()
        while not stop.is_set():
            if failed:
                msg = f"simulated vehicle: receive failed: {failed[0]}"
                raise BusError(msg) from failed[0]
            now_ns = clock()
            frames, inbox[:] = list(inbox), []
            for frame in frames:
                ecu.receive(frame, now_ns)
            ecu.step(now_ns)
            for frame in ecu.due_reports(now_ns):
                try:
                    bus.send(frame, timeout=0.01)
                except (can.CanError, OSError) as err:
                    msg = f"simulated vehicle: send failed: {err}"
                    raise BusError(msg) from err
            deadline += tick_ms / 1000
            delay = deadline - loop.time()
            if delay < 0:  # fell behind (a paused process): start again from now
                deadline, delay = loop.time(), 0.0
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), timeout=delay)
    finally:
        reader.stop(join=True)
