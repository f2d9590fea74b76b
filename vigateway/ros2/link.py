"""The ROS 2 link: Autoware's vehicle-interface topics and service over Cyclone DDS.

The gateway joins the ROS 2 graph as ``rmw_cyclonedds`` would: topics ``rt/<name>``, the
service as the topics ``rq/<name>Request`` and ``rr/<name>Reply`` with the request header
first, readers reliable, volatile and keeping the last few samples (they match publishers that
are volatile or transient local), writers reliable, the status reports transient local.

Every sample goes through the gateway's intake exactly as a UDP datagram does
(:meth:`Gateway.admit`): the same checks, the same safety reports, the same watchdog. What the
intake refuses, and what has no vigateway meaning (an unknown gear code, NaN), is counted
(``ros2_refused_<code>``) and published on the gateway's safety-report topic, never acted on.
DDS wakes the link from its own thread; the link takes the samples in the loop's thread, at
most ``max_rate_hz`` times a second: samples that arrived meanwhile are superseded by the newest
(counted, ``ros2_superseded``), as Autoware means ("only the latest command is valid").
"""

from __future__ import annotations

import asyncio
import os
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import fields
from typing import Any

import msgspec
import structlog
from cyclonedds.builtin import (
    BuiltinDataReader,
    BuiltinTopicDcpsPublication,
    BuiltinTopicDcpsSubscription,
)
from cyclonedds.core import DDSException, Entity, Listener
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.internal import InvalidSample
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from vigateway.config import Ros2Section
from vigateway.diagnostics import diagnostics
from vigateway.errors import ConfigError
from vigateway.messages import (
    Blinker,
    Emergency,
    EmergencyClear,
    EmergencyHeartbeat,
    Mode,
    ModeChangeRequest,
    VehicleOdometry,
    VehicleStateCommand,
    VehicleStateReport,
)
from vigateway.ros2 import convert
from vigateway.ros2.msgs import types_of
from vigateway.safety.intake import Message, Rejected

_DEPTH = 16
"""Samples a reader keeps between two takes; older ones are overwritten (superseded)."""
_RELIABLE = Policy.Reliability.Reliable(duration(seconds=1))
READER_QOS = Qos(_RELIABLE, Policy.Durability.Volatile, Policy.History.KeepLast(_DEPTH))
STATUS_QOS = Qos(_RELIABLE, Policy.Durability.TransientLocal, Policy.History.KeepLast(1))
STREAM_QOS = Qos(_RELIABLE, Policy.Durability.Volatile, Policy.History.KeepLast(1))
SERVICE_QOS = Qos(_RELIABLE, Policy.Durability.Volatile, Policy.History.KeepLast(10))
"""ROS 2's default for services (a flood of requests keeps the last ten, not every one)."""


def cyclone_config(settings: Ros2Section) -> str:
    """Cyclone DDS's XML for the section: one interface, multicast as set, the peers."""
    peers = "".join(f'<Peer address="{p}"/>' for p in settings.peers)  # patterns: no markup
    multicast = "true" if settings.multicast else "false"
    return (
        '<CycloneDDS><Domain id="any"><General><Interfaces>'
        f'<NetworkInterface name="{settings.interface}"/></Interfaces>'
        f"<AllowMulticast>{multicast}</AllowMulticast></General>"
        "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
        "<MaxAutoParticipantIndex>100</MaxAutoParticipantIndex>"
        f"<Peers>{peers}</Peers></Discovery></Domain></CycloneDDS>"
    )


class Ros2Link:
    """Autoware's topics for one gateway. ``start()``, then ``await run()``; ``close()``."""

    def __init__(  # noqa: PLR0913 (the gateway's parts it uses, by keyword)
        self,
        settings: Ros2Section,
        *,
        admit: Callable[[Message | Emergency, int], Rejected | None],
        set_emergency: Callable[[bool], None],
        clock: Callable[[], int],
        realtime_stamps: bool,
        counts: Counter[str],
    ) -> None:
        self.settings = settings
        self.types = types_of(settings.generation)
        self._admit = admit
        self._set_emergency = set_emergency
        self.clock = clock
        self._realtime = realtime_stamps
        self.counts = counts
        self.log = structlog.get_logger("vigateway")
        self._min_gap_ns = round(1e9 / settings.max_rate_hz)
        self._wake_pending = False
        self._wakeup: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._turn = 0
        self._hazard = 0
        self._domain: Domain | None = None
        self._participant: DomainParticipant | None = None
        self._readers: list[tuple[DataReader[Any], Callable[[Any, int], None], _Pick]] = []
        self._writers: dict[str, DataWriter[Any]] = {}
        self._services: list[tuple[DataReader[Any], Callable[[Any], None]]] = []
        self._discovery: list[tuple[BuiltinDataReader, frozenset[str]]] = []
        """Readers of DDS's own topics of endpoints, each with the topic names it looks for."""
        self.others: dict[str, set[str]] = {}
        """Other participants seen with what only one gateway may have (their topics)."""

    # --- names -----------------------------------------------------------------------------------

    def name(self, key: str) -> str:
        """The full ROS name of a topic (``ros2.namespace`` + ``ros2.topics.<key>``)."""
        topic = getattr(self.settings.topics, key).lstrip("/")
        return f"{self.settings.namespace}/{topic}"

    # --- start and stop -----------------------------------------------------------------------

    def start(self, loop: asyncio.AbstractEventLoop) -> None:
        """Join the domain and create every reader, writer and the service."""
        self._loop = loop
        self._wakeup = asyncio.Event()
        s, ty = self.settings, self.types
        try:
            self._domain = Domain(s.domain_id, cyclone_config(s))
            dp = DomainParticipant(s.domain_id)
        except DDSException as err:
            msg = f"cannot join DDS domain {s.domain_id} on {s.interface}: {err}"
            raise ConfigError(msg, key="ros2.interface") from err
        self._participant = dp
        listener = Listener(on_data_available=lambda _reader: self._wake())  # type: ignore[no-untyped-call]
        inputs: list[tuple[str, type, Callable[[Any, int], None], _Pick]] = [
            ("control_cmd", ty.Control, self._on_control, _newest),
            ("gear_cmd", ty.GearCommand, self._on_gear, _newest),
            ("turn_indicators_cmd", ty.TurnIndicatorsCommand, self._on_turn, _newest),
            ("hazard_lights_cmd", ty.HazardLightsCommand, self._on_hazard, _newest),
            ("emergency_cmd", ty.VehicleEmergencyStamped, self._on_emergency, _emergency_kept),
            ("engage", ty.Engage, self._on_engage, _newest),
            ("emergency_heartbeat", ty.Heartbeat, self._on_heartbeat, _newest),
        ]
        for key, kind, handler, pick in inputs:
            topic: Topic[Any] = Topic(dp, f"rt{self.name(key)}", kind)
            self._readers.append((DataReader(dp, topic, READER_QOS, listener), handler, pick))
        outputs: list[tuple[str, type, Qos]] = [
            ("velocity_status", ty.VelocityReport, STREAM_QOS),
            ("steering_status", ty.SteeringReport, STREAM_QOS),
            ("gear_status", ty.GearReport, STATUS_QOS),
            ("control_mode", ty.ControlModeReport, STATUS_QOS),
            ("turn_indicators_status", ty.TurnIndicatorsReport, STATUS_QOS),
            ("hazard_lights_status", ty.HazardLightsReport, STATUS_QOS),
            ("gateway_status", ty.String, STATUS_QOS),
            ("safety_report", ty.String, STREAM_QOS),
            ("diagnostics", ty.DiagnosticArray, STREAM_QOS),
        ]
        if s.generation == "auto":
            outputs += [
                ("odometry", ty.VehicleOdometry, STREAM_QOS),
                ("state_report", ty.VehicleStateReport, STREAM_QOS),
            ]
        for key, kind, qos in outputs:
            self._writers[kind.__name__ if key not in _STRINGS else key] = DataWriter(
                dp, Topic(dp, f"rt{self.name(key)}", kind), qos
            )
        # The services as rmw_cyclonedds makes them; the id in the user data pairs our reader
        # and writer for the clients' "is the service there" check.
        service = self.name("control_mode_request")
        ident = f"serviceid={os.getpid():x}.{id(self):x};".encode()
        tagged = Qos(*SERVICE_QOS, Policy.Userdata(ident))
        services: list[tuple[str, str, type, type, Callable[[Any], None]]] = [
            ("control_mode_request", "reply", ty.ControlModeCommandRequest,
             ty.ControlModeCommandResponse, self._on_mode_request),
            ("clear_emergency", "cleared", ty.TriggerRequest, ty.TriggerResponse,
             self._on_clear),
        ]  # fmt: skip
        for key, reply, request_type, reply_type, answer in services:
            name = self.name(key)
            topic = Topic(dp, f"rq{name}Request", request_type)
            self._services.append((DataReader(dp, topic, tagged, listener), answer))
            self._writers[reply] = DataWriter(dp, Topic(dp, f"rr{name}Reply", reply_type), tagged)
        # Only one vehicle interface writes the reports and serves the control-mode service:
        # another participant that does is another gateway, and one stack would drive both.
        shared = self._writers["DiagnosticArray"].topic.name  # every node writes diagnostics
        written = frozenset(w.topic.name for w in self._writers.values()) - {shared}
        self._discovery = [
            (BuiltinDataReader(dp, BuiltinTopicDcpsPublication), written),
            (
                BuiltinDataReader(dp, BuiltinTopicDcpsSubscription),
                frozenset({f"rq{service}Request"}),
            ),
        ]
        self.log.info(
            "ros2_listening",
            domain_id=s.domain_id,
            interface=s.interface,
            generation=s.generation,
            namespace=s.namespace or "/",
        )
        if s.interface != "lo":
            self.log.warning(
                "ros2_reachable",
                interface=s.interface,
                action="DDS carries no authentication: a trusted network only",
            )

    def other_gateways(self) -> list[str]:
        """Other participants with what only one gateway may have, each said once, loudly.

        DDS learns of other participants' endpoints as they are discovered (within the
        discovery's first exchanges on a quiet network); the gateway asks at start, after it
        listened to the bus, and every second while it runs.
        """
        ours = self._participant.guid if self._participant is not None else None
        found: dict[str, set[str]] = {}
        for reader, topics in self._discovery:
            for endpoint in reader.take(64):
                name = getattr(endpoint, "topic_name", None)  # a gone endpoint has none
                if name in topics and endpoint.participant_key != ours:
                    what = f"serves {name[2:-7]}" if name.startswith("rq") else f"writes {name[2:]}"
                    found.setdefault(str(endpoint.participant_key), set()).add(what)
        for participant, endpoints in found.items():
            known = self.others.setdefault(participant, set())
            if not known:
                self.counts["ros2_other_gateway"] += 1
            known |= endpoints
            self.log.error(
                "ros2_other_gateway",
                domain_id=self.settings.domain_id,
                participant=participant,
                has=sorted(endpoints),
                action="another vehicle interface on this domain: one stack drives both",
            )
        return [f"participant {p} {', '.join(sorted(e))}" for p, e in sorted(self.others.items())]

    def close(self) -> None:
        """Leave the domain: every reader, writer and the participant deleted now."""
        self._loop = None
        entities: list[Any] = [reader for reader, _, _ in self._readers]
        entities += [reader for reader, _ in self._discovery]
        self._discovery.clear()
        entities += [reader for reader, _ in self._services]
        entities += [*self._writers.values(), self._participant, self._domain]
        self._readers.clear()
        self._services.clear()
        self._writers.clear()
        self._participant = self._domain = None
        for entity in entities:
            if entity is not None:
                _delete(entity)

    async def run(self) -> None:
        """Take what arrives, at most ``max_rate_hz`` times a second, until cancelled.

        The takes run in this task: a failure in one ends the task, and the gateway stops the
        car as for any failed task.
        """
        assert self._wakeup is not None  # noqa: S101 (set by start)
        last_ns: int | None = None
        while True:
            if last_ns is not None:
                wait_ns = last_ns + self._min_gap_ns - self.clock()
                if wait_ns > 0:  # what comes sooner waits its turn (superseded, if more come)
                    await asyncio.sleep(wait_ns / 1e9)
            last_ns = self.clock()
            self.take()
            await self._wakeup.wait()
            self._wakeup.clear()
            self._wake_pending = False

    # --- intake ----------------------------------------------------------------------------------

    def _wake(self) -> None:
        """DDS has data (in DDS's thread): one wake-up, however many samples came."""
        if self._wake_pending or self._loop is None or self._wakeup is None:
            return
        self._wake_pending = True
        try:
            self._loop.call_soon_threadsafe(self._wakeup.set)
        except RuntimeError:  # the loop is closed: the gateway has ended
            self._wake_pending = False

    def take(self) -> None:
        """Take every reader's samples; act on those its pick keeps, answer each request."""
        for reader, handler, pick in self._readers:
            samples = self._take(reader)
            if not samples:
                continue
            acted = pick(samples)
            self.counts["ros2_samples"] += len(samples)
            self.counts["ros2_superseded"] += len(samples) - len(acted)
            try:
                for sample in acted:
                    handler(sample, self.clock())
            except convert.RefusedError as err:
                self._refused(err.code, err.reason)
        for service, answer in self._services:
            requests = self._take(service)
            self.counts["ros2_samples"] += len(requests)
            for request in requests:
                answer(request)

    def _take(self, reader: DataReader[Any]) -> list[Any]:
        """The valid samples a reader holds (a writer that left is an invalid one: skipped)."""
        try:
            samples = reader.take(_DEPTH)
        except Exception:  # a sample the binding cannot decode: the binding raises plain ones
            self.counts["ros2_malformed"] += 1
            return []
        return [x for x in samples if not isinstance(x, InvalidSample)]

    def _refused(self, code: str, reason: str) -> None:
        self.counts[f"ros2_refused_{code}"] += 1
        self.publish_report(
            {"type": "safety_report", "report": "refused", "code": code, "reason": reason}
        )

    def _pass(self, message: Message | Emergency, arrived_ns: int) -> bool:
        rejected = self._admit(message, arrived_ns)
        if rejected is None:
            return True
        self._refused(str(rejected.code), rejected.reason)
        return False

    def _on_control(self, msg: Any, arrived_ns: int) -> None:
        self._pass(convert.control(msg), arrived_ns)

    def _on_gear(self, msg: Any, arrived_ns: int) -> None:
        self._pass(convert.gear_command(msg), arrived_ns)

    def _on_turn(self, msg: Any, arrived_ns: int) -> None:
        self._blinker(int(msg.command), self._hazard, convert.stamp_ns(msg.stamp), arrived_ns)

    def _on_hazard(self, msg: Any, arrived_ns: int) -> None:
        self._blinker(self._turn, int(msg.command), convert.stamp_ns(msg.stamp), arrived_ns)

    def _blinker(self, turn: int, hazard: int, stamp: int, arrived_ns: int) -> None:
        chosen = convert.blinker(turn, hazard)  # raises before anything is kept
        self._turn, self._hazard = turn, hazard
        if chosen is not Blinker.NO_COMMAND:
            self._pass(VehicleStateCommand(stamp, blinker=chosen), arrived_ns)

    def _on_emergency(self, msg: Any, _arrived_ns: int) -> None:
        self._set_emergency(bool(msg.emergency))

    def _on_heartbeat(self, _msg: Any, arrived_ns: int) -> None:
        self._pass(EmergencyHeartbeat(), arrived_ns)

    def _on_clear(self, request: Any) -> None:
        rejected = self._admit(EmergencyClear(), self.clock())
        why = "" if rejected is None else rejected.reason
        reply = self.types.TriggerResponse(request.guid, request.seq, rejected is None, why)
        self._writers["cleared"].write(reply)
        self.counts["ros2_emergency_clears"] += 1

    def _on_engage(self, msg: Any, arrived_ns: int) -> None:
        self._pass(_mode(convert.engage(msg)), arrived_ns)

    def _on_mode_request(self, request: Any) -> None:
        try:
            mode = convert.mode_request(request.mode)
        except convert.RefusedError as err:
            self._refused(err.code, err.reason)
            success = False
        else:
            success = mode is Mode.NO_COMMAND or self._pass(_mode(mode), self.clock())
        reply = self.types.ControlModeCommandResponse(request.guid, request.seq, success)
        self._writers["reply"].write(reply)
        self.counts["ros2_mode_requests"] += 1

    # --- reports out -----------------------------------------------------------------------------

    def publish_report(self, obj: dict[str, object]) -> None:
        """One of the gateway's reports (the UDP link's dicts) as Autoware's messages."""
        kind = obj.get("type")
        if kind == "vehicle_odometry":
            odometry = VehicleOdometry(**_fields(VehicleOdometry, obj))
            auto = self.settings.generation == "auto"
            try:
                samples = convert.odometry_reports(
                    self.types, odometry, self._stamp(odometry.stamp_ns), auto=auto
                )
            except convert.RefusedError as err:
                self.counts[f"ros2_unpublished_{err.code}"] += 1
                return
            for sample in samples:
                self._write(sample)
        elif kind == "vehicle_state_report":
            report = VehicleStateReport(**_fields(VehicleStateReport, obj))
            stamp = self._stamp(report.stamp_ns)
            for sample in convert.state_reports(self.types, report, stamp):
                self._write(sample)
            if self.settings.generation == "auto":
                self._write(convert.vehicle_state_report(self.types, report, stamp))
        elif kind == "status":
            self._write_string("gateway_status", obj)
            self._write_diagnostics(obj)
        elif kind == "safety_report":
            self._write_string("safety_report", obj)

    def _write(self, sample: Any) -> None:
        writer = self._writers.get(type(sample).__name__)
        if writer is not None:
            writer.write(sample)

    def _write_string(self, key: str, obj: dict[str, object]) -> None:
        writer = self._writers.get(key)
        if writer is not None:
            writer.write(self.types.String(msgspec.json.encode(obj).decode()))

    def _write_diagnostics(self, status: dict[str, object]) -> None:
        writer = self._writers.get("DiagnosticArray")
        if writer is None:
            return
        ty = self.types
        now = time.time_ns()  # ROS time: every node of the graph writes its diagnostics on it
        stamp = ty.Time(now // 1_000_000_000, now % 1_000_000_000)
        statuses = [
            ty.DiagnosticStatus(
                int(d.level), d.name, d.message, "vigateway", [ty.KeyValue(*v) for v in d.values]
            )
            for d in diagnostics(status)
        ]
        array = ty.DiagnosticArray(ty.Header(stamp, ""), statuses)
        writer.write(array)

    def _stamp(self, monotonic_ns: int) -> int:
        if not self._realtime:
            return monotonic_ns
        return monotonic_ns + time.time_ns() - time.monotonic_ns()


_STRINGS = frozenset({"gateway_status", "safety_report"})
_Pick = Callable[[list[Any]], list[Any]]
"""Which samples of one take are acted on, in order."""


def _newest(samples: list[Any]) -> list[Any]:
    """Only the latest command is valid (Autoware's rule): the rest are superseded."""
    return samples[-1:]


def _emergency_kept(samples: list[Any]) -> list[Any]:
    """An emergency request is never superseded: the first in the take, then the newest.

    A later ``false`` in the same take ends the request after it has stopped the car.
    """
    first = [x for x in samples[:-1] if x.emergency][:1]
    return [*first, samples[-1]]


def _delete(entity: Any) -> None:
    """Delete one DDS entity now, as the binding's finalizer does (it offers no close)."""
    ref = entity._ref  # the binding's handle, and its registry of live entities
    if Entity._entities.pop(ref, None) is not None:
        entity._delete(ref)


def _mode(mode: Mode) -> Message:
    return ModeChangeRequest(mode)


def _fields(cls: type, obj: dict[str, object]) -> dict[str, Any]:
    """The fields of ``cls`` in one of the gateway's report dicts."""
    return {f.name: obj[f.name] for f in fields(cls) if f.name in obj}
