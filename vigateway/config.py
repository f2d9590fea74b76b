"""Configuration files: TOML, validated with msgspec; a mistake names the file and the key.

One file per deployment, with the sections ``[platform]`` (name, mapping, dbc), ``[bus]``
(python-can interface, channel, bitrate, fd), ``[node]`` (features), ``[safety]`` and
``[envelope]`` (the dynamics envelope: each limit a number or ``[[speed, value], ...]``). File names
are relative to the config file. The ``[safety]`` section sets the safety state machine: every
key of :class:`~vigateway.safety.StateMachineConfig` (limits as inline tables
``{min = .., max = .., threshold = ..}``), plus ``on_violation`` and ``raise_on``. A key left out
keeps its default; ``configs/example.toml`` lists every key with its default. Unknown keys, wrong
types and out-of-range values are a :class:`~vigateway.errors.ConfigError` such as::

    configs/car.toml: safety.acel_limits: unknown key (did you mean 'accel_limits'?)
"""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from vigateway import settings_files
from vigateway.errors import ConfigError
from vigateway.messages import ControlKind, ViFeature
from vigateway.safety import (
    PROBLEMATIC_REPORTS,
    Limits,
    StateMachineConfig,
    StateMachineReport,
)
from vigateway.safety.envelope import EnvelopeConfig, Schedule
from vigateway.safety.plausibility import PlausibilityConfig
from vigateway.safety.stop import StopConfig
from vigateway.safety.supervisor import COMFORTABLE_STOP, EMERGENCY_STOP, StopProfile, StopReason
from vigateway.small_files import read_small_file

_Positive = Annotated[float, msgspec.Meta(gt=0)]


class LimitsSection(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A ``{min, max, threshold}`` table."""

    min: float
    max: float
    threshold: Annotated[float, msgspec.Meta(ge=0)]


def _safety_fields() -> list[tuple[str, Any, Any]]:
    out: list[tuple[str, Any, Any]] = [
        ("on_violation", Literal["warn", "raise"], "warn"),
        ("raise_on", list[StateMachineReport] | msgspec.UnsetType, msgspec.UNSET),
    ]
    for f in fields(StateMachineConfig):
        kind = LimitsSection if f.name.endswith("_limits") else _Positive
        out.append((f.name, kind | msgspec.UnsetType, msgspec.UNSET))
    return out


# Built from StateMachineConfig itself, so that the file accepts exactly its fields and the
# defaults live in one place.
SafetySection = msgspec.defstruct(
    "SafetySection", _safety_fields(), forbid_unknown_fields=True, frozen=True, kw_only=True
)


_SCHEDULE = float | list[tuple[float, float]]
"""A number, or ``[[speed_mps, value], ...]`` breakpoints over the measured speed."""
_ENVELOPE_SCALARS = ("transition_ms", "transition_above_mps", "raw_steer_rate_per_s")
_NOT_IN_FILE = ("wheelbase_m",)  # the platform's ([platform] wheelbase_m or the mapping's)


def _envelope_fields() -> list[tuple[str, Any, Any]]:
    out: list[tuple[str, Any, Any]] = []
    for f in fields(EnvelopeConfig):
        if f.name in _NOT_IN_FILE:
            continue
        kind = float if f.name in _ENVELOPE_SCALARS else _SCHEDULE
        out.append((f.name, kind | msgspec.UnsetType, msgspec.UNSET))
    return out


# Built from EnvelopeConfig, as SafetySection is from StateMachineConfig.
EnvelopeSection = msgspec.defstruct(
    "EnvelopeSection", _envelope_fields(), forbid_unknown_fields=True, frozen=True, kw_only=True
)


# Built from PlausibilityConfig: each threshold above 0 and at most 100,000 (ms or SI units).
PlausibilitySection = msgspec.defstruct(
    "PlausibilitySection",
    [
        (f.name, Annotated[float, msgspec.Meta(gt=0, le=100_000)], f.default)
        for f in fields(PlausibilityConfig)
    ],
    forbid_unknown_fields=True,
    frozen=True,
    kw_only=True,
)


class PlatformSection(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``[platform]``: which vehicle, and the files that describe it."""

    name: str = "reference"
    mapping: str | None = None
    """Mapping file, relative to this file (default: the platform's own)."""
    dbc: str | None = None
    """DBC file, relative to this file (default: the one the mapping names)."""
    wheelbase_m: Annotated[float, msgspec.Meta(gt=0, le=20)] | None = None
    """This vehicle's wheelbase (default: the mapping's; ``vigateway check`` says which)."""
    steering_ratio: Annotated[float, msgspec.Meta(gt=0, le=100)] | None = None
    """Steering-wheel angle per tire angle (default: the mapping's)."""
    wheel_radius_m: Annotated[float, msgspec.Meta(ge=0.05, le=5)] | None = None
    """The tyres' rolling radius (default: the mapping's): wheel speeds become a second speed."""


def _range(lo: float, hi: float) -> msgspec.Meta:
    """A number's bounds, inclusive."""
    return msgspec.Meta(ge=lo, le=hi)


class BusSection(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``[bus]``: the python-can bus to open."""

    interface: str = "virtual"
    channel: str = "vigateway"
    bitrate: Annotated[int, msgspec.Meta(gt=0)] | None = None
    fd: bool = False
    data_bitrate: Annotated[int, msgspec.Meta(gt=0)] | None = None
    """CAN FD's data-phase bitrate."""
    kwargs: dict[str, str | int | float | bool] = msgspec.field(default_factory=dict)
    """More keyword arguments for the interface's bus class (python-can's ``--bus-kwargs``)."""
    send_retries: Annotated[int, _range(0, 20)] = 3
    """A refused send (TX queue full, ENOBUFS) is retried this many times within the cycle ..."""
    send_retry_ms: Annotated[float, _range(0, 5)] = 0.25
    """... this long apart (about one frame at 500 kbit/s)."""
    failed_cycles_critical: Annotated[int, _range(1, 1000)] = 3
    """This many TX cycles in a row that failed to send: critical."""
    reopen_backoff_ms: Annotated[float, _range(1, 60_000)] = 100
    """The interface went away: reopen after this long, doubling up to ..."""
    reopen_backoff_max_ms: Annotated[float, _range(1, 600_000)] = 5000
    error_passive_limit_ms: Annotated[float, _range(0, 600_000)] = 1000
    """Error-passive for longer than this: critical (bus-off is at once)."""
    error_frames_per_s: Annotated[int, _range(1, 100_000)] = 100
    """More error frames than this within a second: critical."""


class NodeSection(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``[node]``: the gateway node."""

    cycle_time_ms: Annotated[float, _range(5, 1000)] = 20
    """TX cycle: the latest safe command is sent every cycle."""
    tx_on_command: bool = True
    """Send a fresh command at once (after a cycle frame, or half a cycle after another fresh
    one), then the cycle from there; false: only on the cycle."""
    control_command: ControlKind = "ackermann"
    """The one control command kind accepted (basic = VehicleControlCommand)."""
    features: list[ViFeature] = msgspec.field(default_factory=list)
    """Optional features to use; each must be supported by the platform."""
    stamp_clock: Literal["monotonic", "realtime"] = "monotonic"
    """The clock of the stack's stamps (CLOCK_MONOTONIC or CLOCK_REALTIME, in ns)."""
    max_command_age_ms: Annotated[float, _range(1, 60_000)] = 500
    """Commands stamped longer ago than this are dropped ("old data is ignored")."""
    max_command_future_ms: Annotated[float, _range(1, 10_000)] = 100
    """Commands stamped further ahead of the gateway's clock than this are refused."""
    startup_listen_ms: Annotated[float, _range(0, 10_000)] = 100
    """Before its first frame the gateway listens this long (at least three cycles) and refuses
    to start if another node already sends its command ids."""
    accel_filter_hz: Annotated[float, _range(0.01, 1000)] | None = None
    """Low-pass corner for the commanded acceleration (none: no filter)."""
    steer_filter_hz: Annotated[float, _range(0.01, 1000)] | None = None
    """Low-pass corner for the commanded steering angle (none: no filter)."""
    high_level_gain_per_s: Annotated[float, _range(0.01, 100)] = 1.0
    """high_level: acceleration = gain * (target - measured speed), within the accel limits."""
    disengage_at_speed: Literal["stop", "hand_over"] = "stop"
    """The stack asks to disengage a moving car: stop it first (the stop profile, hazards on),
    then disengage at standstill; ``hand_over``: disengage at once, for kits whose safety driver
    takes over when the stack lets go (the kit's own driver override always wins)."""
    max_intake_hz: Annotated[float, _range(10, 100_000)] = 1000
    """Control commands the intake takes a second from every sender and link together (a
    fiftieth of a second's worth at once, 10 at least), and as many requests (state commands,
    mode changes); more are refused ``busy``. A mode request that changes nothing is free."""
    on_violation_action: Literal["reject", "stop"] = "reject"
    """In raise mode: keep the last safe command (reject) or start the safe stop."""
    summary_interval_s: Annotated[float, _range(0.1, 3600)] = 10.0


class WatchdogSection(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``[watchdog]``: stale commands and stale vehicle reports."""

    command_timeout_ms: Annotated[float, _range(1, 60_000)] = 200
    """No fresh command for this long: smooth stop with hazards."""
    resume_cycles: Annotated[int, _range(1, 10_000)] = 10
    """After a stop, control returns after this many cycles of fresh commands ..."""
    resume_requires_engage: bool = True
    """... and an explicit engage (mode_change_request AUTONOMOUS) after the stop began."""
    startup_timeout_ms: Annotated[float, _range(1, 600_000)] = 5000
    """The first vehicle reports may take this long before they count as stale."""
    foreign_sender_hold_ms: Annotated[float, _range(1, 600_000)] = 1000
    """A frame with one of our command ids that we did not send: critical for this long."""
    disengage_after_ms: Annotated[float, _range(1, 600_000)] = 5000
    """Shutdown or a failed task: disengage at measured standstill, or this long after the
    planned stop should have ended (the car is still moving: reported as an error)."""


class StopSection(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``[stop]``: the two stop profiles, and which one each cause stops with."""

    comfortable_decel_mps2: Annotated[float, _range(0.1, 10)] = COMFORTABLE_STOP.decel_mps2
    comfortable_jerk_mps3: Annotated[float, _range(0.1, 50)] = COMFORTABLE_STOP.jerk_mps3
    emergency_decel_mps2: Annotated[float, _range(0.1, 10)] = EMERGENCY_STOP.decel_mps2
    emergency_jerk_mps3: Annotated[float, _range(0.1, 50)] = EMERGENCY_STOP.jerk_mps3
    hold_accel_mps2: Annotated[float, _range(0.1, 10)] = EMERGENCY_STOP.hold_accel_mps2
    """Brake hold at standstill after either stop."""
    causes: dict[StopReason, StopProfile] = msgspec.field(default_factory=dict)
    """A cause's profile where it differs from the default (``{stale_commands = ...}``)."""

    def profiles(self) -> dict[StopProfile, StopConfig]:
        """The two profiles as the supervisor takes them."""
        hold = self.hold_accel_mps2
        return {
            StopProfile.COMFORTABLE: StopConfig(
                self.comfortable_decel_mps2, self.comfortable_jerk_mps3, hold
            ),
            StopProfile.EMERGENCY: StopConfig(
                self.emergency_decel_mps2, self.emergency_jerk_mps3, hold
            ),
        }


class EmergencySection(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``[emergency]``: the emergency stop that holds until an explicit clear."""

    heartbeat_timeout_ms: Annotated[float, _range(1, 600_000)] | None = None
    """Silence on the external emergency heartbeat this long is an emergency, from the start
    on (none: no heartbeat is watched)."""
    state_file: str | None = None
    """Where a held emergency stop is kept across restarts (default: ``emergency.json`` in
    systemd's ``$STATE_DIRECTORY``; elsewhere none)."""


_MOVED = {
    "watchdog.stop_decel_mps2": "stop.emergency_decel_mps2",
    "watchdog.stop_jerk_mps3": "stop.emergency_jerk_mps3",
    "watchdog.hold_accel_mps2": "stop.hold_accel_mps2",
}
"""Keys of earlier releases and where they went."""


class LinkSection(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``[link]``: the command link to the stack."""

    udp_host: str = "127.0.0.1"
    udp_port: Annotated[int, _range(0, 65535)] = 47800
    """0 picks a free port."""
    unix_path: str | None = None
    """Also listen on this Unix datagram socket (mode 0660)."""
    unix_allowed_uids: list[Annotated[int, msgspec.Meta(ge=0)]] | None = None
    """Set: only these users may send on the Unix socket (the kernel's SCM_CREDENTIALS)."""
    max_datagram_bytes: Annotated[int, _range(64, 65507)] = 4096
    max_rate_hz: Annotated[float, _range(1, 100_000)] = 1000
    """Per sender; datagrams beyond it are rejected."""
    queue_size: Annotated[int, _range(1, 100_000)] = 64
    subscription_ttl_s: Annotated[float, _range(0.1, 3600)] = 10.0
    """A subscriber is dropped this long after its last datagram."""
    max_senders: Annotated[int, _range(1, 100_000)] = 64
    """Senders remembered at once (rate limits, reply encodings); more are refused."""
    max_subscribers: Annotated[int, _range(1, 10_000)] = 16
    """Subscribers at once; more subscriptions are refused."""
    max_datagrams_per_turn: Annotated[int, _range(1, 10_000)] = 32
    """Datagrams read per wake-up of a socket: a flood cannot hold the loop from the TX cycle."""
    key_file: str | None = None
    """Accept only datagrams signed with this key (HMAC-SHA256; the file mode must be 0600)."""
    auth_max_age_ms: Annotated[float, _range(1, 60_000)] = 1000
    """Signed datagrams stamped further than this from the gateway's clock are refused."""


_ROS_NAME = r"^/?[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$"
_RosName = Annotated[str, msgspec.Meta(pattern=_ROS_NAME, max_length=200)]


class Ros2Topics(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``[ros2.topics]``: the ROS 2 names (Autoware's by default); relative to the namespace."""

    control_cmd: _RosName = "/control/command/control_cmd"
    gear_cmd: _RosName = "/control/command/gear_cmd"
    turn_indicators_cmd: _RosName = "/control/command/turn_indicators_cmd"
    hazard_lights_cmd: _RosName = "/control/command/hazard_lights_cmd"
    emergency_cmd: _RosName = "/control/command/emergency_cmd"
    engage: _RosName = "/vehicle/engage"
    control_mode_request: _RosName = "/control/control_mode_request"
    """The service."""
    velocity_status: _RosName = "/vehicle/status/velocity_status"
    steering_status: _RosName = "/vehicle/status/steering_status"
    gear_status: _RosName = "/vehicle/status/gear_status"
    control_mode: _RosName = "/vehicle/status/control_mode"
    turn_indicators_status: _RosName = "/vehicle/status/turn_indicators_status"
    hazard_lights_status: _RosName = "/vehicle/status/hazard_lights_status"
    odometry: _RosName = "/vehicle/odometry"
    """The "auto" generation's ``VehicleOdometry``."""
    state_report: _RosName = "/vehicle/state_report"
    """The "auto" generation's ``VehicleStateReport``."""
    gateway_status: _RosName = "/vehicle/vigateway/status"
    """The gateway's status as JSON (``std_msgs/String``), as the UDP link sends it."""
    safety_report: _RosName = "/vehicle/vigateway/safety_report"
    """Each safety report as JSON (``std_msgs/String``): why a command was clamped."""
    emergency_heartbeat: _RosName = "/external/selected/heartbeat"
    """The external emergency heartbeat (``tier4_external_api_msgs/Heartbeat``), watched when
    ``[emergency] heartbeat_timeout_ms`` is set."""
    clear_emergency: _RosName = "/vehicle/vigateway/clear_emergency"
    """The service (``std_srvs/Trigger``) that clears a held emergency stop."""
    diagnostics: _RosName = "/diagnostics"
    """``diagnostic_msgs/DiagnosticArray``: one status per concern, each second and on change."""


class Ros2Section(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``[ros2]``: Autoware's vehicle-interface topics over DDS (the ``ros2`` extra)."""

    enabled: bool = False
    domain_id: Annotated[int, _range(0, 232)] = 0
    """``ROS_DOMAIN_ID`` of the stack."""
    namespace: Annotated[str, msgspec.Meta(pattern=r"^(/[A-Za-z][A-Za-z0-9_]*)*$")] = ""
    """Put before every topic and service name (``/vehicle1``)."""
    generation: Literal["universe", "auto"] = "universe"
    """``universe``: autoware_msgs 1.1-1.12; ``auto``: autoware_auto_msgs."""
    interface: Annotated[str, msgspec.Meta(pattern=r"^[A-Za-z0-9_.:-]{1,64}$")] = "lo"
    """The network interface DDS binds to; another than loopback must be named."""
    multicast: bool = False
    """Multicast discovery; off, the participants find each other through ``peers``."""
    peers: Annotated[
        list[Annotated[str, msgspec.Meta(pattern=r"^[A-Za-z0-9_.:-]{1,255}$")]],
        msgspec.Meta(max_length=64),
    ] = msgspec.field(default_factory=lambda: ["127.0.0.1"])
    """Addresses (or host names) of the stack's hosts for unicast discovery."""
    max_rate_hz: Annotated[float, _range(1, 10_000)] = 500
    """Intake passes per second at most; samples that arrive faster are superseded (counted)."""
    topics: Ros2Topics = msgspec.field(default_factory=Ros2Topics)


class SimSection(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """``[sim]``: run the simulated vehicle in the same process, on the same bus."""

    enabled: bool = False
    unresponsive: bool = False
    """Fault injection: the vehicle engages and reports, but ignores drive, brake and steering."""
    steering_unresponsive: bool = False
    """Fault injection: the steering alone ignores its commands."""
    speed_mismatch: bool = False
    """Fault injection: the wheel speeds read twice the vehicle's speed."""


class _File(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    platform: PlatformSection = msgspec.field(default_factory=PlatformSection)
    bus: BusSection = msgspec.field(default_factory=BusSection)
    node: NodeSection = msgspec.field(default_factory=NodeSection)
    watchdog: WatchdogSection = msgspec.field(default_factory=WatchdogSection)
    stop: StopSection = msgspec.field(default_factory=StopSection)
    emergency: EmergencySection = msgspec.field(default_factory=EmergencySection)
    link: LinkSection = msgspec.field(default_factory=LinkSection)
    sim: SimSection = msgspec.field(default_factory=SimSection)
    ros2: Ros2Section = msgspec.field(default_factory=Ros2Section)
    safety: SafetySection = msgspec.field(default_factory=SafetySection)  # type: ignore[valid-type]
    envelope: EnvelopeSection = msgspec.field(default_factory=EnvelopeSection)  # type: ignore[valid-type]
    plausibility: PlausibilitySection = msgspec.field(default_factory=PlausibilitySection)  # type: ignore[valid-type]


@dataclass(frozen=True, slots=True)
class SafetySettings:
    """The safety state machine's configuration and violation policy."""

    state_machine: StateMachineConfig
    on_violation: Literal["warn", "raise"] = "warn"
    raise_on: frozenset[StateMachineReport] = PROBLEMATIC_REPORTS


@dataclass(frozen=True, slots=True)
class PlatformSettings:
    """Which platform, with its files resolved against the config file's folder."""

    name: str = "reference"
    mapping: Path | None = None
    dbc: Path | None = None
    wheelbase_m: float | None = None
    steering_ratio: float | None = None
    wheel_radius_m: float | None = None


@dataclass(frozen=True, slots=True)
class Config:
    """A validated configuration file."""

    safety: SafetySettings
    platform: PlatformSettings = field(default_factory=PlatformSettings)
    bus: BusSection = field(default_factory=BusSection)
    node: NodeSection = field(default_factory=NodeSection)
    watchdog: WatchdogSection = field(default_factory=WatchdogSection)
    stop: StopSection = field(default_factory=StopSection)
    emergency: EmergencySection = field(default_factory=EmergencySection)
    link: LinkSection = field(default_factory=LinkSection)
    sim: SimSection = field(default_factory=SimSection)
    ros2: Ros2Section = field(default_factory=Ros2Section)
    envelope: EnvelopeConfig = field(default_factory=EnvelopeConfig)
    """The dynamics envelope (its wheelbase is the platform's, set when the gateway is built)."""
    envelope_keys: frozenset[str] = frozenset()
    """The envelope's keys the file sets (the others are the defaults)."""
    plausibility: PlausibilityConfig = field(default_factory=PlausibilityConfig)
    """The plausibility monitor's thresholds (``[plausibility]``)."""
    path: Path | None = None

    @property
    def features(self) -> frozenset[ViFeature]:
        """The optional features the config asks for."""
        return frozenset(self.node.features)


_FIELD = re.compile(r"^(?:StateMachineConfig|Limits)\.(?P<name>\w+)")


def _limits(section: LimitsSection, path: str, key: str) -> Limits:
    try:
        return Limits(section.min, section.max, section.threshold)
    except ValueError as err:
        raise ConfigError(str(err).replace("Limits.", ""), path=path, key=key) from err


def _safety(section: msgspec.Struct, path: str) -> SafetySettings:
    values: dict[str, Any] = {}
    for f in fields(StateMachineConfig):
        value = getattr(section, f.name)
        if value is msgspec.UNSET:
            continue
        key = f"safety.{f.name}"
        values[f.name] = _limits(value, path, key) if isinstance(value, LimitsSection) else value
    try:
        machine = StateMachineConfig(**values)
    except ValueError as err:
        text = str(err)
        named = _FIELD.match(text)
        key = f"safety.{named['name']}" if named else "safety"
        raise ConfigError(_FIELD.sub(r"\g<name>", text), path=path, key=key) from err
    chosen = getattr(section, "raise_on")  # noqa: B009 (a field of a generated struct)
    raise_on = PROBLEMATIC_REPORTS if chosen is msgspec.UNSET else frozenset(chosen)
    return SafetySettings(machine, getattr(section, "on_violation"), raise_on)  # noqa: B009


def _schedule(value: float | list[tuple[float, float]], path: str, key: str) -> Schedule:
    try:
        if isinstance(value, list):
            return Schedule(tuple((float(a), float(b)) for a, b in value))
        return Schedule.of(float(value))
    except ValueError as err:
        raise ConfigError(str(err), path=path, key=key) from err


def _envelope(section: msgspec.Struct, path: str) -> tuple[EnvelopeConfig, frozenset[str]]:
    values: dict[str, Any] = {}
    for f in fields(EnvelopeConfig):
        value = getattr(section, f.name, msgspec.UNSET)
        if value is msgspec.UNSET:
            continue
        key = f"envelope.{f.name}"
        values[f.name] = value if f.name in _ENVELOPE_SCALARS else _schedule(value, path, key)
    try:
        config = EnvelopeConfig(**values)
    except ValueError as err:
        text = str(err)
        named = re.match(r"^EnvelopeConfig\.(?P<name>\w+)", text)
        key = f"envelope.{named['name']}" if named else "envelope"
        raise ConfigError(text.removeprefix("EnvelopeConfig."), path=path, key=key) from err
    return config, frozenset(values)


def _resolve(base: Path | None, name: str | None) -> Path | None:
    if name is None:
        return None
    path = Path(name)
    return path if path.is_absolute() or base is None else base / path


def parse_config(text: str | bytes, path: str = "<config>", base: Path | None = None) -> Config:
    """Validate a configuration document.

    ``path`` names it in errors; ``base`` is the folder its relative file names start from.
    """
    try:
        raw = settings_files.decode(text, _File, path)
    except ConfigError as err:
        if err.key in _MOVED:
            msg = f"moved to {_MOVED[err.key]!r}"
            raise ConfigError(msg, path=path, key=err.key) from None
        raise
    platform = PlatformSettings(
        raw.platform.name,
        _resolve(base, raw.platform.mapping),
        _resolve(base, raw.platform.dbc),
        raw.platform.wheelbase_m,
        raw.platform.steering_ratio,
        raw.platform.wheel_radius_m,
    )
    safety = _safety(raw.safety, path)
    envelope, envelope_keys = _envelope(raw.envelope, path)
    _check_watchdog(raw, safety.state_machine, path)
    link = raw.link
    if link.key_file is not None:
        link = msgspec.structs.replace(link, key_file=str(_resolve(base, link.key_file)))
    _check_link(link, path)
    return Config(
        safety=safety,
        platform=platform,
        bus=raw.bus,
        node=raw.node,
        watchdog=raw.watchdog,
        stop=raw.stop,
        emergency=raw.emergency,
        link=link,
        sim=raw.sim,
        ros2=_check_ros2(raw.ros2, path),
        envelope=envelope,
        envelope_keys=envelope_keys,
        plausibility=PlausibilityConfig(**msgspec.structs.asdict(raw.plausibility)),
        path=Path(path) if base is not None else None,
    )


def _check_link(link: LinkSection, path: str) -> None:
    """A link that other hosts can reach must be authenticated."""
    host = link.udp_host
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback and link.key_file is None:
        msg = f"{host!r} is reachable from other hosts: set link.key_file, or bind 127.0.0.1"
        raise ConfigError(msg, path=path, key="link.udp_host")


def _check_ros2(ros2: Ros2Section, path: str) -> Ros2Section:
    """DDS has no authentication here: it reaches other hosts only on an interface named for it."""
    if ros2.interface.lower() in ("any", "auto", "all", "0.0.0.0", "::"):  # noqa: S104
        msg = f"{ros2.interface!r} is not one interface: name it (lo, eth0) or leave the default lo"
        raise ConfigError(msg, path=path, key="ros2.interface")
    if not ros2.multicast and not ros2.peers:
        msg = "with multicast off, DDS finds the stack only through peers: list one"
        raise ConfigError(msg, path=path, key="ros2.peers")
    return ros2


def _check_watchdog(raw: _File, machine: StateMachineConfig, path: str) -> None:
    """Rules between sections: the safe stop must be within the safety limits."""
    brake = -machine.accel_limits.min
    for key in ("comfortable_decel_mps2", "emergency_decel_mps2", "hold_accel_mps2"):
        value = getattr(raw.stop, key)
        if value > brake:
            msg = f"{value} is beyond the braking limit of safety.accel_limits ({brake})"
            raise ConfigError(msg, path=path, key=f"stop.{key}")
    if raw.watchdog.command_timeout_ms < raw.node.cycle_time_ms:
        msg = (
            f"{raw.watchdog.command_timeout_ms} ms is shorter than node.cycle_time_ms "
            f"({raw.node.cycle_time_ms} ms)"
        )
        raise ConfigError(msg, path=path, key="watchdog.command_timeout_ms")


def load_config(path: str | Path) -> Config:
    """Read and validate a configuration file."""
    name = str(path)
    return parse_config(read_small_file(path), name, base=Path(path).parent)
