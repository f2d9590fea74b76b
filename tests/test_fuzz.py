"""Fuzzing with hypothesis: the link decoder and the gateway's receive path.

- Any datagram (random bytes, or JSON / msgpack objects built from the link's own field names
  with any values) decodes to a message or is refused with a known code; the link server
  never raises, and every datagram is accounted for: accepted, a subscription, or rejected
  with a reply.
- Any sequence of random frames on the mapped ids (right or wrong lengths, checksums and
  counters, our own command ids, unknown ids, error frames), commands with extreme values,
  state commands and mode changes, run through the gateway on a simulated clock: it never
  raises, every frame is accounted for, and every frame it sends passes the independent
  safety monitor (finite, within the limits, integrity right, the rules kept).

Inputs tried per run: 2 x 1,000 datagrams-or-batches for the link, 300 sequences of up to 60
steps (about 9,000 frames and commands) for the receive path.
"""

from __future__ import annotations

import asyncio
import json
import math
import uuid
from collections import Counter
from typing import Any

import can
import msgspec
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.node.harness import BASE
from tests.node.monitor import SafetyMonitor
from vigateway import messages as m
from vigateway.bus import ManagedBus
from vigateway.config import LinkSection, parse_config
from vigateway.errors import RefusalError
from vigateway.link import protocol
from vigateway.link.server import LinkServer, Received
from vigateway.node.gateway import Gateway
from vigateway.platforms.dbc import DbcPlatform
from vigateway.platforms.factory import build_platform

CODES = {
    "malformed",
    "unknown_type",
    "missing_type",
    "invalid",
    "oversize",
    "rate_limited",
    "busy",
    "too_many_senders",
    "too_many_subscribers",
}
TYPES = [
    "ackermann_control_command",
    "vehicle_control_command",
    "raw_control_command",
    "high_level_control_command",
    "vehicle_state_command",
    "mode_change_request",
    "subscribe",
    "teleport",
]
FIELDS = [
    "stamp_ns", "lateral", "longitudinal", "steering_tire_angle", "steering_tire_rotation_rate",
    "speed", "acceleration", "jerk", "long_accel_mps2", "velocity_mps", "front_wheel_angle_rad",
    "rear_wheel_angle_rad", "throttle", "brake", "front_steer", "rear_steer", "curvature",
    "blinker", "headlight", "wiper", "gear", "mode", "hand_brake", "horn", "type", "extra",
]  # fmt: skip

_scalars = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**63), max_value=2**64 - 1)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.sampled_from([0, 1, 2, 255, 256, -1, 1e308, -0.0, 2**63])
    | st.text(max_size=4)
)
_values = st.recursive(
    _scalars,
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.sampled_from(FIELDS), inner, max_size=4)
    ),
    max_leaves=12,
)
_objects = st.builds(
    lambda kind, body: {"type": kind, **body} if kind else body,
    st.sampled_from([*TYPES, None]),
    st.dictionaries(st.sampled_from(FIELDS), _values, max_size=6),
)


def _encode(obj: dict[str, Any], as_json: bool) -> bytes:
    if as_json:
        return json.dumps(obj).encode()
    return msgspec.msgpack.encode(obj)


_datagrams = st.binary(max_size=300) | st.builds(_encode, _objects, st.booleans())


@settings(max_examples=1000, suppress_health_check=[HealthCheck.too_slow])
@given(_datagrams)
def test_any_datagram_decodes_or_is_refused_with_a_code(data: bytes) -> None:
    try:
        message = protocol.decode(data)
    except RefusalError as err:
        refusal: RefusalError | None = err
    else:
        refusal = None
        # Every accepted datagram became a message-model value, the same on the wire again.
        assert type(message) in protocol.KINDS
        assert protocol.decode(protocol.encode_command(message)) == message
    if refusal is not None:
        assert refusal.code in CODES
        assert refusal.reason


class _Replies:
    """A transport that keeps what the server answers."""

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def sendto(self, data: bytes, addr: object = None, /) -> None:
        self.sent.append(data)

    def close(self) -> None:
        pass


@settings(max_examples=1000, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(_datagrams, st.integers(0, 3)), max_size=30))
def test_the_link_server_accounts_for_every_datagram(batch: list[tuple[bytes, int]]) -> None:
    queue: asyncio.Queue[Received | None] = asyncio.Queue(1_000)
    server = LinkServer(LinkSection(max_datagram_bytes=256), queue)
    replies = _Replies()
    for data, sender in batch:
        server.received(data, ("127.0.0.1", 40_000 + sender), replies)
    c = server.counts
    rejected = sum(n for k, n in c.items() if k.startswith("rejected_"))
    assert c["datagrams"] == len(batch)
    assert c["datagrams"] == c["accepted"] + c["subscribe"] + rejected
    assert queue.qsize() == c["accepted"]
    assert len(replies.sent) == rejected
    for reply in replies.sent:
        answer = protocol.decode_outbound(reply)
        assert answer["type"] == "error"
        assert answer["code"] in CODES | {"auth_required"}


# --- the receive path --------------------------------------------------------------------------

CONFIG = parse_config(BASE)
RX_IDS = [0x200, 0x201, 0x202, 0x203]
OTHER_IDS = [0x100, 0x101, 0x102, 0x7FF, 0x0]
MS = 1_000_000

_frame = st.tuples(
    st.just("frame"),
    st.sampled_from(RX_IDS * 3 + OTHER_IDS),
    st.binary(max_size=8),
    st.booleans(),  # sealed: 8 bytes, a right checksum
    st.booleans(),  # ... and the next counter
    st.booleans(),  # an error frame instead
)
# The wire refuses non-finite floats and huge stamps, the safety core must not need it to: the
# commands go to the gateway as decoded structs, with any value in any field.
_big = st.floats() | st.sampled_from([0.0, 1e308, -1e308, math.nan, math.inf, -math.inf])
_stamp = st.one_of(
    st.integers(-10, 600).map(lambda age_ms: ("age", age_ms)),
    st.integers().map(lambda stamp: ("at", stamp)),
    st.sampled_from([2**63 - 1, 2**64, 10**400, -(2**63), 0]).map(lambda stamp: ("at", stamp)),
)
_command = st.tuples(st.just("command"), _big, _big, _big, _stamp)
_state = st.tuples(
    st.just("state"),
    st.integers(0, 255),
    st.integers(0, 255),
    st.integers(0, 255),
    st.integers(0, 255),
)
_mode = st.tuples(st.just("mode"), st.sampled_from([1, 2]))
_wait = st.tuples(st.just("wait"), st.integers(0, 400))
_steps = st.lists(_frame | _command | _state | _mode | _wait, max_size=60)


class _Clock:
    def __init__(self) -> None:
        self.now_ns = 10_000 * MS

    def __call__(self) -> int:
        return self.now_ns


def _seal(platform: DbcPlatform, frame_id: int, data: bytes, counter: int | None) -> bytes:
    codec = next(c for c in platform.mapping.rx if c.frame_id == frame_id)
    frame = bytearray(data.ljust(8, b"\0"))
    if counter is not None:
        frame[6] = (frame[6] & 0x0F) | (counter << 4)  # Counter: bits 52..55
    frame[7] = 0
    frame[7] = codec.checksum(bytes(frame))
    return bytes(frame)


def _run(steps: list[tuple[Any, ...]]) -> None:  # noqa: PLR0915 (one loop over step kinds)
    clock = _Clock()
    channel = f"fuzz-{uuid.uuid4().hex}"
    bus = ManagedBus(lambda: can.Bus(interface="virtual", channel=channel))
    monitor = SafetyMonitor(None, CONFIG, platform_dbc())

    def send(frame: can.Message) -> None:
        bus(frame)
        monitor.on_message_received(frame)

    platform = build_platform(CONFIG, send)
    assert isinstance(platform, DbcPlatform)
    gateway = Gateway(CONFIG, bus, platform, clock=clock)
    replies = _Replies()
    last_counter: dict[int, int] = {}
    fed = Counter[str]()
    try:
        for step in steps:
            kind = step[0]
            if kind == "frame":
                _, frame_id, data, sealed, next_counter, error = step
                if error:
                    frame = can.Message(arbitration_id=frame_id, is_error_frame=True, data=data)
                    fed["error"] += 1
                else:
                    if sealed and frame_id in RX_IDS:
                        last = last_counter.get(frame_id)
                        counter = (last + 1) % 16 if next_counter and last is not None else None
                        data = _seal(platform, frame_id, data, counter)
                    frame = can.Message(arbitration_id=frame_id, is_extended_id=False, data=data)
                    frame.timestamp = clock.now_ns / 1e9
                before = platform.counters.get("rx_ok", 0)
                gateway.on_frame(frame)
                if platform.counters.get("rx_ok", 0) > before:
                    last_counter[frame_id] = frame.data[6] >> 4
                    monitor.on_message_received(frame)  # the monitor learns the vehicle's state
            elif kind == "command":
                _, speed, accel, steer, (how, value) = step
                msg = m.AckermannControlCommand(
                    stamp_ns=clock.now_ns - value * MS if how == "age" else value,
                    lateral=m.AckermannLateralCommand(steering_tire_angle=steer),
                    longitudinal=m.LongitudinalCommand(speed=speed, acceleration=accel),
                )
                gateway.handle(Received(msg, ("127.0.0.1", 1), True, clock.now_ns, replies))
            elif kind == "state":
                _, gear, blinker, headlight, wiper = step
                msg_state = m.VehicleStateCommand(
                    gear=gear, blinker=blinker, headlight=headlight, wiper=wiper
                )
                gateway.handle(Received(msg_state, ("127.0.0.1", 1), True, clock.now_ns, replies))
            elif kind == "mode":
                mode = m.ModeChangeRequest(m.Mode(step[1]))
                gateway.handle(Received(mode, ("127.0.0.1", 1), True, 0, replies))
            else:
                clock.now_ns += step[1] * MS
            clock.now_ns += 20 * MS
            gateway.tx_cycle()
        counts = platform.counters
        accounted = sum(
            counts.get(k, 0)
            for k in ("rx_ok", "wrong_length", "bad_checksum", "bad_counter", "unknown_id")
        )
        accounted += counts.get("foreign_tx_id", 0) + gateway.bus_health.counts["error_frames"]
        assert gateway.counts["rx_frames"] == accounted
        assert gateway.bus_health.counts["error_frames"] == fed["error"]
        assert monitor.violations == []
    finally:
        bus.shutdown()


def platform_dbc() -> Any:
    platform = build_platform(CONFIG, lambda frame: None)
    assert isinstance(platform, DbcPlatform)
    return platform.mapping.dbc_path


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_steps)
def test_random_frames_and_commands_never_make_an_unsafe_frame(
    steps: list[tuple[Any, ...]],
) -> None:
    asyncio.run(_async(steps))


async def _async(steps: list[tuple[Any, ...]]) -> None:
    _run(steps)  # handle() arms timers on the running loop
