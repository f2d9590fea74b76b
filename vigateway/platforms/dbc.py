"""The generic DBC platform: a vehicle that is a DBC file plus a mapping file.

Sending: the fields of a (safe) command are clamped to each signal's range, encoded with
cantools ``strict=True``, decoded back and compared ("judge the bytes sent"), and only then
handed to the bus; only the mapped command messages can ever leave (a TX allowlist). While the
DBW system is not engaged, command messages go out as disengaged frames (enable 0, neutral
values) or not at all, per message. The enable handshake is the safety core's
:class:`~vigateway.safety.DbwStateMachine`.

Receiving: a frame of an unknown id is ignored and counted; a frame with a wrong length, checksum
or counter is rejected and counted. A report is stale when it is overdue (``stale_after_ms``,
default three cycles) or when ``max_rejections`` frames of it in a row were rejected.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Self, assert_never

import can

from vigateway.errors import BusError, ConfigError
from vigateway.messages import (
    NS_PER_MS,
    AckermannControlCommand,
    Blinker,
    ControlCommand,
    ControlKind,
    Gear,
    HighLevelControlCommand,
    Mode,
    RawControlCommand,
    ReportedMode,
    VehicleControlCommand,
    VehicleOdometry,
    VehicleStateCommand,
    VehicleStateReport,
    ViFeature,
)
from vigateway.platforms.integrity import CounterCheck, RollingCounter
from vigateway.platforms.interface import (
    FrameSender,
    PlatformExtras,
    PlatformInterface,
    PlatformStatus,
    Stamped,
)
from vigateway.platforms.mapping import (
    ENUMS,
    DecodedFrame,
    EncodeMismatchError,
    Geometry,
    MessageCodec,
    VehicleMapping,
    load_mapping,
)
from vigateway.safety import DbwState, DbwStateMachine
from vigateway.safety.intake import curvature_for_tire_angle, tire_angle_for_curvature
from vigateway.small_files import package_file

_FEATURE_FIELDS = {
    "gear": ViFeature.GEAR,
    "headlight": ViFeature.HEADLIGHTS,
    "horn": ViFeature.HORN,
    "wiper": ViFeature.WIPERS,
    "hand_brake": ViFeature.HAND_BRAKE,
    "blinker": ViFeature.TURN_INDICATORS,
}


def control_fields(command: ControlCommand, wheelbase_m: float) -> tuple[str, dict[str, float]]:
    """The command kind ("control" or "raw") and the mapping fields of a control command.

    A tire angle also gives the path curvature it drives (kinematic bicycle: tan / wheelbase),
    so that a kit that steers by curvature gets the safe command's: a high-level command
    reaches the platform as the tire angle of its curvature, after the safety core's limits.
    """
    match command:
        case VehicleControlCommand():
            return "control", {
                "accel_mps2": command.long_accel_mps2,
                "speed_mps": command.velocity_mps,
                "steer_rad": command.front_wheel_angle_rad,
                "rear_steer_rad": command.rear_wheel_angle_rad,
                "curvature": curvature_for_tire_angle(command.front_wheel_angle_rad, wheelbase_m),
            }
        case AckermannControlCommand():
            lat, lon = command.lateral, command.longitudinal
            return "control", {
                "accel_mps2": lon.acceleration,
                "speed_mps": lon.speed,
                "jerk_mps3": lon.jerk,
                "steer_rad": lat.steering_tire_angle,
                "steer_rate_radps": lat.steering_tire_rotation_rate,
                "curvature": curvature_for_tire_angle(lat.steering_tire_angle, wheelbase_m),
            }
        case HighLevelControlCommand():
            return "control", {
                "speed_mps": command.velocity_mps,
                "curvature": command.curvature,
                "steer_rad": tire_angle_for_curvature(command.curvature, wheelbase_m),
            }
        case RawControlCommand():
            return "raw", {
                "throttle": float(command.throttle),
                "brake": float(command.brake),
                "steer": float(command.front_steer),
                "rear_steer": float(command.rear_steer),
            }
        case _:  # pragma: no cover - the type checker proves this unreachable
            assert_never(command)


_STATE_FIELDS = ("gear", "blinker", "headlight", "wiper", "mode")


@dataclass
class _Rx:
    codec: MessageCodec
    counter: CounterCheck | None
    last_ok_ns: int | None = None
    rejections: int = 0
    window_start_ns: int | None = None
    window_frames: int = 0

    def too_fast(self, now_ns: int) -> bool:
        """Count a good frame; True when a window of 10 cycles held more than 15 of them.

        A window, not the gap between two frames: a stalled receiver sees frames late and close
        together, but no more of them; a second sender doubles the count.
        """
        start = self.window_start_ns
        if start is None:
            self.window_start_ns, self.window_frames = now_ns, 1
            return False
        self.window_frames += 1
        if now_ns - start < 10 * self.codec.cycle_ms * NS_PER_MS:
            return False
        frames = self.window_frames
        self.window_start_ns, self.window_frames = now_ns, 0
        return frames > 15


class DbcPlatform(PlatformInterface):
    """A vehicle described by a mapping file and its DBC.

    Subclasses that stand for a known vehicle set ``default_mapping`` (a path in the
    package) and may declare ``supported_features``, which the mapping must then provide. The
    generic platform derives its features from what the mapping carries.
    """

    default_mapping: ClassVar[str | None] = None

    def __init__(self, mapping: VehicleMapping, send: FrameSender) -> None:
        self.mapping = mapping
        self._send = send
        self._dbw = DbwStateMachine(mapping.platform.dbw_debounce)
        self._counts: Counter[str] = Counter()
        self._tx_counters = {c.name: RollingCounter(c.counter_bits or 8) for c in mapping.tx}
        self._by_kind: dict[str | None, list[MessageCodec]] = {}
        self._state_codes = {name: mapping.tx_codes(name) for name in _STATE_FIELDS}
        for c in mapping.tx:
            self._by_kind.setdefault(c.spec.command, []).append(c)
        self._allowlist = frozenset((c.frame_id, c.is_extended) for c in mapping.tx)
        self._rx = {
            (c.frame_id, c.is_extended): _Rx(
                c, CounterCheck(c.counter_bits) if c.counter_bits else None
            )
            for c in mapping.rx
        }
        self._fields: dict[str, float] = {}
        self._disengaging = tuple(b.target for c in mapping.rx for b in c.bindings if b.disengage)
        self._targets = frozenset(b.target for c in mapping.rx for b in c.bindings)
        self._faults: tuple[str, ...] = ()
        self._speed_binding = next(
            (b for c in mapping.rx for b in c.bindings if b.target == "odometry.velocity_mps"),
            None,
        )
        self._odometry: Stamped[VehicleOdometry] | None = None
        self._state: Stamped[VehicleStateReport] | None = None
        self._extras: Stamped[PlatformExtras] | None = None
        self._features = self._derive_features()
        declared = type(self).supported_features
        missing = declared - self._features
        if declared and missing:
            names = ", ".join(sorted(missing))
            msg = f"the {type(self).name} platform needs {names}, which the mapping does not carry"
            raise ConfigError(msg, path=str(mapping.path))

    @classmethod
    def create(
        cls,
        send: FrameSender,
        *,
        mapping: str | Path | None = None,
        dbc: str | Path | None = None,
        geometry: Geometry | None = None,
        control_kind: ControlKind = "ackermann",
    ) -> Self:
        """Build from a mapping file (default: the platform's own) and an optional DBC path.

        ``control_kind`` is the gateway's control command kind: it picks the control messages
        the mapping has for it (a kit's steering request type for curvature, say).
        """
        path = mapping if mapping is not None else cls.default_mapping
        if path is None:
            msg = f"the {cls.name or cls.__name__} platform needs a mapping file"
            raise ConfigError(msg)
        if mapping is None:
            path = package_file(str(path))
        return cls(load_mapping(path, dbc, geometry=geometry, control_kind=control_kind), send)

    # --- features and state ------------------------------------------------------------------

    def _derive_features(self) -> frozenset[ViFeature]:
        state = self.mapping.tx_fields("state")
        features = {feature for name, feature in _FEATURE_FIELDS.items() if name in state}
        if "blinker" in state and Blinker.HAZARD in self.mapping.tx_codes("blinker"):
            features.add(ViFeature.HAZARD_LIGHTS)
        return frozenset(features)

    def features(self) -> frozenset[ViFeature]:
        """The features this vehicle supports through its mapping."""
        return type(self).supported_features or self._features

    @property
    def wheelbase_m(self) -> float:
        """The wheelbase the mapping gives."""
        return self.mapping.platform.wheelbase_m

    @property
    def wheel_radius_m(self) -> float | None:
        """The rolling radius the mapping gives (None: not given)."""
        return self.mapping.platform.wheel_radius_m

    def measures(self, target: str) -> bool:
        """Whether the mapping reads ``target`` from a report."""
        return target in self._targets

    @property
    def state_cycle_ms(self) -> float | None:
        """The shortest cycle of the state messages (None: there are none)."""
        cycles = [c.cycle_ms for c in self._codecs("state")]
        return min(cycles) if cycles else None

    @property
    def engaged(self) -> bool:
        """Whether command frames carry the enable bit and the commanded values."""
        return self._dbw.enabled()

    @property
    def dbw_state(self) -> DbwState:
        """Where the enable handshake is."""
        return self._dbw.state

    @property
    def odometry(self) -> Stamped[VehicleOdometry] | None:
        """The latest odometry."""
        return self._odometry

    @property
    def state_report(self) -> Stamped[VehicleStateReport] | None:
        """The latest state report."""
        return self._state

    @property
    def extras(self) -> Stamped[PlatformExtras] | None:
        """The latest DBW status, faults and further readings."""
        return self._extras

    @property
    def counters(self) -> dict[str, int]:
        """Counts of rejected, ignored and refused frames, by reason."""
        return dict(self._counts)

    def stale_reports(self, now_ns: int) -> tuple[str, ...]:
        """Reports that are overdue, never arrived, or keep failing their checks."""
        stale = []
        limit = self.mapping.platform.max_rejections
        for rx in self._rx.values():
            after_ms = rx.codec.spec.stale_after_ms or 3 * rx.codec.cycle_ms
            if (
                rx.last_ok_ns is None
                or now_ns - rx.last_ok_ns > after_ms * NS_PER_MS
                or rx.rejections >= limit
            ):
                stale.append(rx.codec.name)
        return tuple(stale)

    # --- sending -------------------------------------------------------------------------------

    def _codecs(self, kind: str) -> list[MessageCodec]:
        return self._by_kind.get(kind, [])

    def send_control_command(self, command: ControlCommand) -> PlatformStatus:
        """Send a control command, with the heartbeat messages of the mapping."""
        kind, values = control_fields(command, self.mapping.platform.wheelbase_m)
        codecs = self._codecs(kind)
        if not codecs:
            self._counts[f"unsupported_{kind}"] += 1
            return PlatformStatus.UNSUPPORTED
        status = self._emit([*codecs, *self._codecs("heartbeat")], values)
        self._dbw.control_cmd_sent()
        return status

    def send_state_command(self, command: VehicleStateCommand) -> PlatformStatus:
        """Send a state command.

        A NO_COMMAND field that the vehicle has no code for is sent as the reported state.
        """
        codecs = self._codecs("state")
        if not codecs:
            self._dbw.state_cmd_sent()
            return PlatformStatus.UNSUPPORTED
        values: dict[str, float] = {}
        for name in _STATE_FIELDS:
            value = int(getattr(command, name))
            if value == 0 and 0 not in self._state_codes[name]:
                reported = self._fields.get(f"state.{name}")
                if reported is None or name == "mode":
                    continue
                value = round(reported)
            values[name] = float(value)
        values["horn"] = 1.0 if command.horn else 0.0
        values["hand_brake"] = 1.0 if command.hand_brake else 0.0
        status = self._emit(codecs, values)
        self._dbw.state_cmd_sent()
        return status

    def send_disengaged(self) -> PlatformStatus:
        """Send one round of disengaged frames (the last attempt when the gateway stops)."""
        self._dbw.user_request(enable=False)
        return self._emit(list(self.mapping.tx), {})

    def _emit(self, codecs: list[MessageCodec], values: dict[str, float]) -> PlatformStatus:
        engaged = self._dbw.enabled()
        status = PlatformStatus.OK
        for codec in codecs:
            if not engaged and codec.spec.when_disengaged == "silent":
                continue
            counter = self._tx_counters[codec.name]
            try:
                data = codec.encode(
                    values if engaged else {}, enable=engaged, counter=counter.peek()
                )
            except EncodeMismatchError:
                self._counts["tx_mismatch"] += 1
                status = PlatformStatus.INVALID
                continue
            frame = can.Message(
                arbitration_id=codec.frame_id,
                is_extended_id=codec.is_extended,
                data=data,
                check=True,
            )
            if not self._transmit(frame):
                return PlatformStatus.BUS_ERROR
            # Only a frame that went out uses up a counter value: the receiver expects +1.
            counter.advance()
        if status is PlatformStatus.OK and not engaged:
            return PlatformStatus.NOT_ENGAGED
        return status

    def _transmit(self, frame: can.Message) -> bool:
        if (frame.arbitration_id, frame.is_extended_id) not in self._allowlist:  # pragma: no cover
            # Unreachable through the codecs; kept so that nothing else can ever be sent.
            self._counts["tx_refused"] += 1
            return False
        try:
            self._send(frame)
        except BusError:
            self._counts["tx_bus_error"] += 1
            return False
        return True

    def handle_mode_change_request(self, mode: Mode) -> PlatformStatus:
        """AUTONOMOUS starts the enable handshake; MANUAL disengages at once."""
        if mode == Mode.AUTONOMOUS:
            self._dbw.user_request(enable=True)
            return PlatformStatus.OK
        if mode == Mode.MANUAL:
            self._dbw.user_request(enable=False)
            return PlatformStatus.OK
        return PlatformStatus.OK if mode == Mode.NO_COMMAND else PlatformStatus.INVALID

    # --- receiving -----------------------------------------------------------------------------

    def update(self, frame: can.Message, now_ns: int) -> PlatformStatus:
        """Decode one received frame into the latest reports."""
        if frame.is_error_frame:
            self._counts["error_frame"] += 1
            return PlatformStatus.UNSUPPORTED
        key = (frame.arbitration_id, frame.is_extended_id)
        rx = self._rx.get(key)
        if rx is None:
            if key in self._allowlist:
                self._counts["foreign_tx_id"] += 1
                return PlatformStatus.FOREIGN
            self._counts["unknown_id"] += 1
            return PlatformStatus.UNSUPPORTED
        decoded = self._check(rx, frame)
        if decoded is None:
            return PlatformStatus.INVALID
        rx.rejections = 0
        self._counts["rx_ok"] += 1
        if rx.too_fast(now_ns):
            self._counts[f"rate_high_{rx.codec.name}"] += 1  # a second sender, or a faulty ECU
        rx.last_ok_ns = now_ns
        values = self._known(decoded.values)
        self._fields.update(values)
        self._publish(rx.codec, values, now_ns)
        return PlatformStatus.OK

    def _known(self, values: dict[str, float]) -> dict[str, float]:
        """The values of a frame that are known.

        A code, flag, fuel level, DBW or fault bit that is not a number (an unnamed on/off
        code, a float signal's NaN or infinity) keeps its last value, counted as
        ``unknown_<field>``. Measurements (odometry, extras) pass as they are.
        """
        out = {}
        for target, value in values.items():
            if not math.isfinite(value) and not target.startswith(("odometry.", "extra.")):
                self._counts[f"unknown_{target}"] += 1
                continue
            out[target] = value
        return out

    def _check(self, rx: _Rx, frame: can.Message) -> DecodedFrame | None:
        """The decoded frame, or None (counted) when its length, checksum or counter is wrong."""
        if frame.is_remote_frame or len(frame.data) != rx.codec.length:
            self._reject(rx, "wrong_length")
            return None
        decoded = rx.codec.decode(bytes(frame.data))
        if not decoded.checksum_ok:
            self._reject(rx, "bad_checksum")
            return None
        counter = decoded.counter
        if rx.counter is not None and counter is not None and not rx.counter.check(counter):
            self._reject(rx, "bad_counter")
            return None
        return decoded

    def _reject(self, rx: _Rx, reason: str) -> None:
        self._counts[reason] += 1
        rx.rejections += 1

    def _publish(self, codec: MessageCodec, values: dict[str, float], now_ns: int) -> None:
        f = self._fields
        targets = codec.targets
        if any(t.startswith("state.") for t in targets):
            self._state = Stamped(
                VehicleStateReport(
                    stamp_ns=now_ns,
                    fuel=round(f.get("state.fuel", 0.0)),
                    blinker=self._enum("state.blinker", 1),
                    headlight=self._enum("state.headlight", 1),
                    wiper=self._enum("state.wiper", 1),
                    gear=self._enum("state.gear", int(Gear.PARK)),
                    mode=self._mode(),
                    hand_brake=self._flag("state.hand_brake"),
                    horn=self._flag("state.horn"),
                ),
                now_ns,
            )
        if any(t.startswith("odometry.") for t in targets):
            velocity = self._velocity()
            self._odometry = Stamped(
                VehicleOdometry(
                    stamp_ns=now_ns,
                    velocity_mps=velocity,
                    front_wheel_angle_rad=f.get("odometry.front_wheel_angle_rad", 0.0),
                    rear_wheel_angle_rad=f.get("odometry.rear_wheel_angle_rad", 0.0),
                ),
                now_ns,
            )
        if any(t.split(".")[0] in ("dbw", "fault", "extra") for t in targets):
            self._publish_extras(values, now_ns)

    def _velocity(self) -> float:
        """The measured speed, its sign from the wheels or the gear where the signal has none.

        Whichever report brought new odometry (the speed's, or the steering's), the sign rule
        is the speed signal's.
        """
        f = self._fields
        velocity = f.get("odometry.velocity_mps", 0.0)
        speed = self._speed_binding
        if speed is None or not (speed.sign_from or speed.sign_from_gear):
            return velocity
        wheels = [f.get(t) for t in speed.sign_from]
        if wheels and all(w is not None and w >= 0 for w in wheels) and any(wheels):
            return abs(velocity)
        if wheels and all(w is not None and w <= 0 for w in wheels) and any(wheels):
            return -abs(velocity)
        if speed.sign_from_gear and round(f.get("state.gear", 0)) == Gear.REVERSE:
            return -abs(velocity)
        return abs(velocity)

    def _mode(self) -> int:
        """The reported mode, or one that follows the DBW engaged bit when none is mapped."""
        if "state.mode" in self._fields or "dbw.engaged" not in self._fields:
            return self._enum("state.mode", ReportedMode.NOT_READY)
        engaged = round(self._fields["dbw.engaged"])
        return ReportedMode.AUTONOMOUS if engaged else ReportedMode.MANUAL

    def _flag(self, target: str) -> bool:
        """An on/off state (an unknown code kept the last: :meth:`_known`)."""
        return bool(round(self._fields.get(target, 0.0)))

    def _enum(self, target: str, default: int) -> int:
        value = self._fields.get(target)
        if value is None:
            return default
        code = round(value)
        enum = ENUMS[target]
        try:
            return enum(code)
        except ValueError:
            return code  # an unknown value: the safety core reports it (BAD_STATE)

    def _publish_extras(self, values: dict[str, float], now_ns: int) -> None:
        f = self._fields
        extras = PlatformExtras(
            dbw_engaged=bool(round(f.get("dbw.engaged", 0.0))),
            driver_override=bool(round(f.get("dbw.driver_override", 0.0))),
            faults={k[6:]: bool(round(v)) for k, v in f.items() if k.startswith("fault.")},
            values={k[6:]: v for k, v in f.items() if k.startswith("extra.")},
        )
        self._extras = Stamped(extras, now_ns)
        faults = tuple(t[6:] for t in self._disengaging if round(f.get(t, 0.0)))
        if extras.driver_override:
            faults += ("driver_override",)
        for name in set(faults) - set(self._faults):
            # The driver took over, or the kit faulted: disengaged until the stack engages again.
            self._counts[name if name == "driver_override" else f"fault_{name}"] += 1
            self._dbw.user_request(enable=False)
        self._faults = faults
        if "dbw.ready" in self._fields:
            # The kit's own rule: ready to be enabled, and no driver taking over.
            if "dbw.ready" in values or "dbw.driver_override" in values:
                self._dbw.dbw_feedback(
                    enabled=bool(round(f["dbw.ready"])) and not extras.driver_override
                )
        elif "dbw.engaged" in values:
            self._dbw.dbw_feedback(enabled=extras.dbw_engaged)

    def vehicle_faults(self) -> tuple[str, ...]:
        """The faults with ``disengage`` set, and a driver override, reported now."""
        return self._faults


class GenericDbcPlatform(DbcPlatform):
    """Any vehicle given as a mapping file and its DBC (``mapping`` is required)."""

    name: ClassVar[str] = "dbc"
