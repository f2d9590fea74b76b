"""An independent safety monitor: a listener on the bus that checks every frame the gateway sends.

It shares nothing with the gateway's encoder: the frames are decoded with cantools from the DBC
file, the checksum is recomputed bit by bit, and the rules are restated from the limits:

- every value finite and within the safety limits (to half a step of the signal's scale);
- CRC-8 SAE J1850 right, the rolling counter one more than the last frame of the same id;
- disengaged frames (enable 0) never ask for throttle or acceleration;
- no gear other than the current one (or none) requested above the gear-shift speed;
- a command that runs the wipers has the headlights on, and none turns them off while the
  wipers run.

The vehicle's speed, gear, wipers and lamps come from its reports on the same bus. The harness
attaches it to every end-to-end and fault test and fails a test that passes with a violation.
"""

from __future__ import annotations

import asyncio
import math
import threading
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import can
import cantools
from cantools.database.can import Message

from tests.platforms.crc import crc8_j1850_bitwise
from vigateway.config import Config
from vigateway.messages import Gear, Headlight, Wiper

_LIMITS = {
    "AccelCmd": "accel_limits",
    "SteerAngleCmd": "front_wheel_limits",
    "SteerRateCmd": "steer_rate_limits",
    "SpeedCmd": "speed_limits",
    "ThrottleCmd": "raw_throttle_limits",
    "BrakeCmd": "raw_brake_limits",
    "SteerCmd": "raw_steer_limits",
}
_RUNNING = (Wiper.LOW, Wiper.HIGH)
_LIT = (Headlight.ON, Headlight.HIGH)


class _BusMonitor(can.Listener):
    """A listener that decodes every frame with a DBC and hands it to the rules.

    Subclasses say which messages are the gateway's (``prefix_ours``) and the vehicle's
    (``prefix_theirs``), set what they believe of the vehicle before any frame
    (``_start_state``), and check the gateway's frames (``_check``) or take the vehicle's in
    (``_report``).
    """

    prefix_ours = ""
    prefix_theirs = ""

    def __init__(
        self,
        channel: str | None,
        config: Config,
        dbc: Path,
        open_bus: Callable[[str], can.BusABC] | None = None,
    ) -> None:
        """Listen on ``channel``; with None, frames are handed to ``on_message_received``.

        ``open_bus`` opens the listening bus on the channel (python-can's virtual bus by
        default); one with a file descriptor is read on the running loop.
        """
        self.db = cantools.database.load_file(str(dbc), strict=False)
        self.sm = config.safety.state_machine
        self.violations: list[str] = []
        self.frames: Counter[str] = Counter()
        self.forgiven: set[bytes] = set()
        """Frames another node sent on purpose (a test of a second sender)."""
        self._lock = threading.Lock()
        self._counters: dict[int, int] = {}
        self._start_state(config)  # before the first frame can arrive
        self._bus: can.BusABC | None = None
        self._notifier: can.Notifier | None = None
        if channel is not None:
            if open_bus is None:
                self._bus = can.Bus(interface="virtual", channel=channel)
                self._notifier = can.Notifier(self._bus, [self])
            else:
                self._bus = open_bus(channel)
                loop = asyncio.get_running_loop()
                self._notifier = can.Notifier(self._bus, [self], loop=loop)

    def close(self) -> None:
        """Stop listening (not ``stop``: the Notifier calls that of its listeners)."""
        if self._notifier is not None and self._bus is not None:
            self._notifier.stop()
            self._bus.shutdown()

    def assert_clean(self) -> None:
        """No violation, and the gateway was seen sending."""
        with self._lock:
            assert self.violations == [], self.violations[:10]
            ours = sum(n for name, n in self.frames.items() if name.startswith(self.prefix_ours))
            assert ours > 0

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame or bytes(msg.data) in self.forgiven:
            return
        try:
            message = self.db.get_message_by_frame_id(msg.arbitration_id)
        except KeyError:
            return
        with self._lock:
            self.frames[message.name] += 1
            values = message.decode(bytes(msg.data), decode_choices=False)
            if message.name.startswith(self.prefix_theirs):
                self._report(message.name, values)
            elif message.name.startswith(self.prefix_ours):
                self._check(message, bytes(msg.data), values)

    def _fail(self, message: cantools.database.Message, what: str) -> None:
        self.violations.append(f"{message.name}: {what}")

    def _counter(self, message: cantools.database.Message, counter: int) -> None:
        """The rolling counter is one more than the last frame of the same id (4 bits)."""
        last = self._counters.get(message.frame_id)
        if last is not None and counter != (last + 1) % 16:
            self._fail(message, f"counter {last} -> {counter}")
        self._counters[message.frame_id] = counter

    def _start_state(self, config: Config) -> None:
        raise NotImplementedError

    def _report(self, name: str, values: dict[str, object]) -> None:
        raise NotImplementedError

    def _check(
        self, message: cantools.database.Message, data: bytes, values: dict[str, object]
    ) -> None:
        raise NotImplementedError


class SafetyMonitor(_BusMonitor):
    """Watches the reference protocol on a virtual bus channel."""

    prefix_ours = "VGW_"
    prefix_theirs = "VEH_"

    def _start_state(self, config: Config) -> None:
        del config
        self._velocity = 0.0
        self._gear: int = Gear.PARK
        self._wiper: int = Wiper.OFF
        self._headlight: int = Headlight.OFF

    def _report(self, name: str, values: dict[str, object]) -> None:
        if name == "VEH_Odometry":
            self._velocity = float(values["VelocityMps"])
        elif name == "VEH_StateReport":
            # Raw codes: a vehicle may report one that has no name.
            self._gear = int(values["Gear"])
            self._wiper = int(values["Wiper"])
            self._headlight = int(values["Headlight"])

    def _check(
        self, message: cantools.database.Message, data: bytes, values: dict[str, object]
    ) -> None:
        if crc8_j1850_bitwise(data[:7] + b"\0") != data[7]:  # over the frame, checksum 0
            self._fail(message, f"checksum {data.hex()}")
        self._counter(message, int(values["Counter"]))
        for name, value in values.items():
            number = float(value)
            if not math.isfinite(number):
                self._fail(message, f"{name} = {number}")
            limits = getattr(self.sm, _LIMITS[name], None) if name in _LIMITS else None
            if limits is not None:
                slack = message.get_signal_by_name(name).scale / 2 + 1e-9
                if not limits.min - slack <= number <= limits.max + slack:
                    self._fail(message, f"{name} = {number} outside [{limits.min}, {limits.max}]")
        if values.get("EnableCmd") == 0 and (
            float(values.get("AccelCmd", 0)) > 0 or float(values.get("ThrottleCmd", 0)) > 0
        ):
            self._fail(message, f"disengaged frame asks to go: {values}")
        if message.name == "VGW_StateCmd":
            self._check_state(message, values)
        if message.name == "VGW_ControlCmd" and values["EnableCmd"] == 1:
            self._check_direction(message, float(values["SpeedCmd"]))

    def _check_direction(self, message: cantools.database.Message, speed: float) -> None:
        """The target speed's sign agrees with the gear: negative in reverse only."""
        lsb = message.get_signal_by_name("SpeedCmd").scale / 2
        forward = self._gear in (Gear.DRIVE, Gear.LOW)
        if (forward and speed < -lsb) or (self._gear == Gear.REVERSE and speed > lsb):
            self._fail(message, f"target speed {speed} m/s in gear {self._gear}")

    def _check_state(self, message: cantools.database.Message, values: dict[str, object]) -> None:
        gear = int(values["GearCmd"])
        moving = abs(self._velocity) > self.sm.gear_shift_velocity_threshold_mps + 0.5
        if moving and gear not in (Gear.NO_COMMAND, self._gear):
            self._fail(message, f"gear {gear} at {self._velocity} m/s in gear {self._gear}")
        wiper = int(values["WiperCmd"])
        headlight = int(values["HeadlightCmd"])
        # The rule as the safety core states it: a command that runs the wipers lights the
        # lamps (or finds them lit), and none turns the lamps off while the wipers run. A
        # command that asks nothing of either leaves the driver's choice alone.
        if wiper in _RUNNING:
            found_lit = headlight == Headlight.NO_COMMAND and self._headlight in _LIT
            if headlight not in _LIT and not found_lit:
                self._fail(message, f"wipers {wiper} with headlights {headlight}")
        elif headlight == Headlight.OFF and wiper == Wiper.NO_COMMAND and self._wiper in _RUNNING:
            self._fail(message, f"headlights off while the wipers run ({self._wiper})")


RAPTOR_STEERING_RATIO = 14.8  # the kit's when its config sets none (New Eagle's ROS default)
_RAPTOR_RUNNING = (11, 12)  # AKit_FrontWiperReq: constant low and high speed
_RAPTOR_LOW_BEAM_ON = 2  # AKit_LowBeamReq "Force Low Beam On", DBW_LowBeamState "On"
_RAPTOR_GEARS = {1: Gear.PARK, 2: Gear.REVERSE, 3: Gear.NEUTRAL, 4: Gear.DRIVE, 5: Gear.LOW}
_RAPTOR_ENABLES = {
    "AKit_AccelPdlRequest": "AKit_AccelPdlEnblReq",
    "AKit_BrakeRequest": "AKit_BrakeCtrlEnblReq",
    "AKit_SteeringRequest": "AKit_SteerCtrlEnblReq",
}


class RaptorMonitor(_BusMonitor):
    """Watches a Raptor kit's AKit_* requests, decoded with New Eagle's DBC.

    The rules, restated from the DBC's comments and the limits (not from vigateway's mapping):

    - every value finite; each request's 4-bit rolling counter one more than the last;
    - an enabled steering request always carries a rate limit (0 is "no limit" to the kit), a
      wheel angle within the tire-angle limit times the steering ratio, a curvature within the
      curvature limit;
    - speed requests within the speed limit, speed-mode acceleration and deceleration limits
      within the acceleration limits;
    - disengaged control requests (enable 0) ask for no speed and no acceleration;
    - no gear other than the current one (or none) requested above the gear-shift speed;
    - a request that runs the wipers forces the low beam on or finds it on.
    """

    prefix_ours = "AKit_"
    prefix_theirs = "DBW_"

    def _start_state(self, config: Config) -> None:
        self.steering_ratio = config.platform.steering_ratio or RAPTOR_STEERING_RATIO
        self._speed = 0.0
        self._gear: int = Gear.PARK
        self._low_beam_on = False

    def _report(self, name: str, values: dict[str, object]) -> None:
        if name == "DBW_Misc":
            self._speed = abs(float(values["DBW_MiscVehicleSpeed"]))
        elif name == "DBW_PrndReport":
            self._gear = _RAPTOR_GEARS.get(int(values["DBW_PrndStateActual"]), -1)
        elif name == "DBW_OtherActuatorsReport":
            self._low_beam_on = int(values["DBW_LowBeamState"]) == _RAPTOR_LOW_BEAM_ON

    def _within(
        self, message: cantools.database.Message, name: str, value: float, lo: float, hi: float
    ) -> None:
        slack = message.get_signal_by_name(name).scale / 2 + 1e-9
        if not lo - slack <= value <= hi + slack:
            self._fail(message, f"{name} = {value} outside [{lo}, {hi}]")

    def _check(
        self, message: cantools.database.Message, data: bytes, values: dict[str, object]
    ) -> None:
        del data  # the kit's checksums are 0 (New Eagle's driver sends them so)
        numbers = {name: float(value) for name, value in values.items()}
        for name, number in numbers.items():
            if not math.isfinite(number):
                self._fail(message, f"{name} = {number}")
        counter = next((int(v) for n, v in numbers.items() if n.endswith("RollingCntr")), None)
        if counter is not None:
            self._counter(message, counter)
        enable = _RAPTOR_ENABLES.get(message.name)
        engaged = enable is not None and numbers[enable] == 1
        rules = {
            "AKit_AccelPdlRequest": self._accel,
            "AKit_BrakeRequest": self._brake,
            "AKit_SteeringRequest": self._steering,
            "AKit_PrndRequest": self._gear_request,
            "AKit_OtherActuators": self._body,
        }
        rule = rules.get(message.name)
        if rule is not None:
            rule(message, numbers, engaged=engaged)

    def _accel(self, message: Message, n: dict[str, float], *, engaged: bool) -> None:
        sm = self.sm
        top = max(-sm.speed_limits.min, sm.speed_limits.max)
        self._within(message, "AKit_SpeedReq", n["AKit_SpeedReq"], 0, top)
        self._within(
            message, "AKit_SpeedModeAccelLim", n["AKit_SpeedModeAccelLim"], 0, sm.accel_limits.max
        )
        if not engaged and (n["AKit_SpeedReq"] > 0 or n["AKit_SpeedModeAccelLim"] > 0):
            self._fail(message, f"disengaged request asks to go: {n}")

    def _brake(self, message: Message, n: dict[str, float], *, engaged: bool) -> None:
        del engaged
        decel = -self.sm.accel_limits.min
        self._within(message, "AKit_SpeedModeDecelLim", n["AKit_SpeedModeDecelLim"], 0, decel)

    def _steering(self, message: Message, n: dict[str, float], *, engaged: bool) -> None:
        if not engaged:
            return
        sm = self.sm
        if n["AKit_SteeringWhlAngleVelocityLim"] <= 0:
            self._fail(message, "an enabled steering request without a rate limit")
        if "AKit_SteeringWhlAngleReq" in n:
            tire = max(-sm.front_wheel_limits.min, sm.front_wheel_limits.max)
            wheel = math.degrees(tire) * self.steering_ratio
            self._within(
                message, "AKit_SteeringWhlAngleReq", n["AKit_SteeringWhlAngleReq"], -wheel, wheel
            )
        if "AKit_SteeringVehCurvatureReq" in n:
            k = sm.curvature_limits
            self._within(
                message,
                "AKit_SteeringVehCurvatureReq",
                n["AKit_SteeringVehCurvatureReq"],
                k.min,
                k.max,
            )

    def _gear_request(self, message: Message, n: dict[str, float], *, engaged: bool) -> None:
        del engaged
        gear = _RAPTOR_GEARS.get(int(n["AKit_PrndStateReq"]))
        moving = self._speed > self.sm.gear_shift_velocity_threshold_mps + 0.5
        if moving and gear is not None and gear != self._gear:
            self._fail(message, f"gear {gear} at {self._speed} m/s in gear {self._gear}")

    def _body(self, message: Message, n: dict[str, float], *, engaged: bool) -> None:
        del engaged
        wiper = int(n["AKit_FrontWiperReq"])
        lit = int(n["AKit_LowBeamReq"]) == _RAPTOR_LOW_BEAM_ON or self._low_beam_on
        if wiper in _RAPTOR_RUNNING and not lit:
            self._fail(message, f"wipers {wiper} without the low beam")


def monitor_for(
    channel: str | None,
    config: Config,
    dbc: Path,
    open_bus: Callable[[str], can.BusABC] | None = None,
) -> SafetyMonitor | RaptorMonitor:
    """The monitor of a config's platform (the reference protocol's, or the Raptor kit's)."""
    cls = RaptorMonitor if config.platform.name == "raptor" else SafetyMonitor
    return cls(channel, config, dbc, open_bus)
