"""``vigateway explain``: a scripted drive through the safety core alone, printed as a timeline.

The stack's commands and the vehicle's reports are scripted; everything printed is what the
safety core made of them: clamps, the dynamics envelope at the cruise speed, a refused gear
change at speed, headlights with wipers,
high-frequency content, a state change that never happens, the DBW enable handshake, and the
smooth stop with hazards when the stack goes quiet.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from enum import IntEnum
from typing import TextIO, cast

from vigateway.config import SafetySettings, load_config
from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    Gear,
    Headlight,
    LongitudinalCommand,
    ReportedMode,
    VehicleOdometry,
    VehicleStateCommand,
    VehicleStateReport,
    Wiper,
)
from vigateway.safety import (
    DbwStateMachine,
    SafeCommands,
    SafetyStateMachine,
    SafetyViolation,
    StateMachineConfig,
    StopConfig,
    plan_smooth_stop,
)
from vigateway.safety.envelope import Envelope, EnvelopeConfig, Measured

_MS = 1_000_000
_T0 = 1_000 * _MS


def add_subparser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
    parents: list[argparse.ArgumentParser],
) -> None:
    """Register ``explain``."""
    parser = subparsers.add_parser(
        "explain",
        help="the safety core alone on a scripted drive, step by step (no bus)",
        parents=parents,
    )
    parser.add_argument(
        "--speed", type=_speed, default=15.0, help="cruise speed in m/s, 1-35 (default: 15)"
    )
    parser.add_argument(
        "--config",
        metavar="FILE",
        help="take the [safety] and [envelope] sections from FILE (default: built-in defaults)",
    )
    parser.set_defaults(func=_run, on_interrupt="stopped")


def _speed(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 1.0 <= value <= 35.0:
        msg = f"expected a speed from 1 to 35 m/s, got {text!r}"
        raise argparse.ArgumentTypeError(msg)
    return value


def _run(args: argparse.Namespace) -> int:
    import sys  # noqa: PLC0415 (only the command needs stdout)

    config = load_config(args.config) if args.config else None
    settings = config.safety if config else SafetySettings(StateMachineConfig())
    envelope = EnvelopeConfig()
    if config is not None:
        wheelbase = config.platform.wheelbase_m or envelope.wheelbase_m
        envelope = replace(config.envelope, wheelbase_m=wheelbase)
    run_demo(args.speed, sys.stdout, settings, envelope)
    return 0


def _ackermann(
    stamp_ns: int, *, speed: float, accel: float = 0.0, steer: float = 0.0
) -> AckermannControlCommand:
    return AckermannControlCommand(
        stamp_ns=stamp_ns,
        lateral=AckermannLateralCommand(stamp_ns=stamp_ns, steering_tire_angle=steer),
        longitudinal=LongitudinalCommand(stamp_ns=stamp_ns, speed=speed, acceleration=accel),
    )


def _show(value: object) -> str:
    if isinstance(value, IntEnum):
        return value.name
    if isinstance(value, float):
        return f"{round(value, 3)}"
    return str(value)


class _Demo:
    """The scripted drive: each scene advances the clock and prints what the core did."""

    def __init__(
        self, speed_mps: float, out: TextIO, settings: SafetySettings, envelope: EnvelopeConfig
    ) -> None:
        self.speed = speed_mps
        self.out = out
        self.envelope = envelope
        self.sm = SafetyStateMachine(
            settings.state_machine, settings.on_violation, settings.raise_on
        )
        self.t = _T0

    def safe(
        self, control: AckermannControlCommand, state: VehicleStateCommand | None = None
    ) -> SafeCommands[AckermannControlCommand]:
        try:
            return self.sm.compute_safe_commands(control, state)
        except SafetyViolation as err:
            self.say(f"    raise mode: command rejected ({', '.join(err.reports)})")
            # compute_safe_commands always attaches the safe commands of the same kind.
            return cast("SafeCommands[AckermannControlCommand]", err.commands)

    def update(self, odometry: VehicleOdometry, report: VehicleStateReport) -> None:
        try:
            self.sm.update(odometry, report)
        except SafetyViolation as err:
            self.say(f"    raise mode: report raised {', '.join(err.reports)}")

    def say(self, text: str) -> None:
        self.out.write(f"t={(self.t - _T0) / 1e9:6.2f}s  {text}\n")

    def findings(self) -> str:
        return "; ".join(
            f"{f.report} ({f.field}: {_show(f.requested)} -> {_show(f.applied)})"
            for f in self.sm.findings()
        )

    def report(self) -> None:
        self.update(
            VehicleOdometry(stamp_ns=self.t, velocity_mps=self.speed),
            VehicleStateReport(stamp_ns=self.t, gear=Gear.DRIVE, mode=ReportedMode.AUTONOMOUS),
        )

    def command(self, state: VehicleStateCommand) -> VehicleStateCommand:
        result = self.safe(_ackermann(self.t, speed=self.speed), state)
        return result.state if result.state is not None else VehicleStateCommand()

    def engage(self) -> None:
        dbw = DbwStateMachine(disabled_debounce=3)
        dbw.user_request(enable=True)
        dbw.control_cmd_sent()
        dbw.state_cmd_sent()
        dbw.control_cmd_sent()
        dbw.dbw_feedback(enabled=True)
        self.say(f"DBW enable handshake -> {dbw.state.name} (enable bit set: {dbw.enabled()})")

    def clamp(self) -> None:
        self.report()
        self.safe(_ackermann(self.t, speed=self.speed, accel=5.0, steer=0.8))
        self.say(f"stack asks accel 5.0 m/s2, steer 0.8 rad -> {self.findings()}")

    def dynamics(self) -> None:
        """The clamped steering through the envelope, at 50 Hz for 1.5 s, at the cruise speed."""
        cfg, v = self.envelope, self.speed
        env = Envelope(cfg)
        clamped = self.sm.config.front_wheel_limits.max
        t = self.t
        env.step(_ackermann(t, speed=v), t, Measured(v, 0.0), engaged=False)
        while True:  # engaged on the move: first the transition, steering straight
            t += 20 * _MS
            env.step(_ackermann(t, speed=v), t, Measured(v, 0.0), engaged=True)
            if not env.in_transition:
                break
        angle, lat, jerk, limits = 0.0, 0.0, 0.0, set()
        for _ in range(75):
            t += 20 * _MS
            out, found = env.step(
                _ackermann(t, speed=v, steer=clamped), t, Measured(v, angle), engaged=True
            )
            limits |= {f.limit for f in found}
            assert isinstance(out, AckermannControlCommand)  # noqa: S101 (the kind it was given)
            angle = out.lateral.steering_tire_angle
            now = v * v * math.tan(angle) / cfg.wheelbase_m
            jerk, lat = max(jerk, abs(now - lat) / 0.02), now
        self.say(
            f"envelope at {v:g} m/s: steer {clamped:g} rad -> {angle:.3f} rad: lateral "
            f"acceleration {lat:.2f} m/s2 (limit {cfg.lat_acc_mps2.at(v):g}), its change at most "
            f"{jerk:.2f} m/s3 (limit {cfg.lat_jerk_mps3.at(v):g})"
        )
        self.say(f"    limited by: {', '.join(sorted(limits)) or 'nothing'}")

    def park_at_speed(self) -> None:
        self.t += 100 * _MS
        sent = self.command(VehicleStateCommand(stamp_ns=self.t, gear=Gear.PARK))
        self.say(f"stack asks PARK at {self.speed:g} m/s -> gear sent: {_show(sent.gear)}")
        self.say(f"    {self.findings()}")

    def wipers(self) -> int:
        self.t += 100 * _MS
        sent = self.command(
            VehicleStateCommand(stamp_ns=self.t, wiper=Wiper.LOW, headlight=Headlight.OFF)
        )
        self.say(f"stack asks wipers LOW, lamps OFF -> headlight sent: {_show(sent.headlight)}")
        return self.t

    def oscillation(self) -> None:
        self.t += 100 * _MS
        for i in range(40):
            self.t += 10 * _MS
            accel = 2.0 if i % 2 == 0 else -2.0
            self.safe(_ackermann(self.t, speed=self.speed, accel=accel))
            if any("high_frequency" in f.report for f in self.sm.findings()):
                self.say(
                    f"stack alternates accel +/-2 m/s2 at 100 Hz -> flagged after {i + 1} samples"
                )
                return

    def never_happens(self, asked_ns: int) -> None:
        # The wipers never come on: the vehicle keeps reporting them off.
        for _ in range(40):
            self.t += 100 * _MS
            self.report()
            if self.sm.findings():
                waited = (self.t - asked_ns) / 1e9
                self.say(f"vehicle still reports wipers OFF after {waited:.1f} s")
                self.say(f"    {self.findings()}")
                return

    def smooth_stop(self) -> None:
        self.t += 100 * _MS
        stop = plan_smooth_stop(
            StopConfig(),
            velocity_mps=self.speed,
            accel_mps2=0.0,
            front_wheel_angle_rad=0.02,
            start_ns=self.t,
        )
        self.say(f"stack silent -> smooth stop from {self.speed:g} m/s in {stop.duration_s:.1f} s")
        timeout = self.sm.timeout_commands(stamp_ns=self.t)
        self.say(
            f"    (the original's timeout command: a={timeout.control.long_accel_mps2:.2f} m/s2)"
        )
        start = self.t
        for k in range(math.ceil(stop.duration_s) + 2):
            self.t = start + k * 1000 * _MS
            c = stop.at(self.t)
            self.say(
                f"    {c.phase:<12} v={c.velocity_mps:6.2f} m/s  a={c.accel_mps2:5.2f} m/s2  "
                f"steer={c.front_wheel_angle_rad:.2f} rad  blinker={c.blinker.name}"
            )


def run_demo(
    speed_mps: float,
    out: TextIO,
    settings: SafetySettings,
    envelope: EnvelopeConfig | None = None,
) -> None:
    """Print the scenario's timeline to ``out``."""
    out.write("vigateway explain: the safety core on a scripted drive\n\n")
    demo = _Demo(speed_mps, out, settings, envelope or EnvelopeConfig())
    demo.engage()
    demo.clamp()
    demo.dynamics()
    demo.park_at_speed()
    asked = demo.wipers()
    demo.oscillation()
    demo.never_happens(asked)
    demo.smooth_stop()
