"""``vigateway demo``: the gateway, the simulated vehicle and a scripted stack, in one process.

On the in-process virtual bus and UDP loopback, in real time (about 25 s): engage, accelerate
with an out-of-range request (6 m/s^2), steer past the limit, ask for Park at speed, turn the
wipers on, then fall silent: the watchdog stops the car smoothly with hazards. Each stage is
narrated from what the gateway reported over the link and what the vehicle did; a summary ends
it. ``--record`` writes the bus as a candump -L log; ``--plot`` draws requested, sent and measured
speed, acceleration and steering with the safety events (needs the ``plot`` extra: matplotlib).
"""

from __future__ import annotations

import argparse
import asyncio
import importlib.util
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from vigateway import log
from vigateway.config import Config, load_config, parse_config
from vigateway.errors import ConfigError
from vigateway.files import check_output_path
from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    Blinker,
    Gear,
    LongitudinalCommand,
    VehicleStateCommand,
    Wiper,
)
from vigateway.node.local import LocalSystem, local_system
from vigateway.node.record import Recorder
from vigateway.safety.supervisor import Phase

DEMO_CONFIG = """
[platform]
name = "reference"
[node]
features = ["gear", "headlights", "wipers", "hazard_lights", "turn_indicators"]
"""


def add_subparser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
    parents: list[argparse.ArgumentParser],
) -> None:
    """Register ``demo``."""
    parser = subparsers.add_parser(
        "demo",
        help="the gateway, the simulated vehicle and a scripted stack, narrated",
        parents=parents,
    )
    parser.add_argument("--config", metavar="FILE", help="a reference-platform config to use")
    parser.add_argument("--record", metavar="PATH", help="write the bus as a candump -L log")
    parser.add_argument("--plot", metavar="PATH", help="write a PNG of the run (matplotlib)")
    parser.add_argument("--log", action="store_true", help="show the gateway's log lines too")
    parser.set_defaults(func=_run)


@dataclass
class _Sample:
    t: float
    requested: tuple[float, float, float]
    sent: tuple[float, float, float]
    measured: tuple[float, float, float]


@dataclass
class _Run:
    system: LocalSystem
    out: TextIO
    t0: float = field(default_factory=time.monotonic)
    requested: tuple[float, float, float] = (0.0, 0.0, 0.0)
    samples: list[_Sample] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)
    reports: Counter[str] = field(default_factory=Counter)
    sending: bool = True

    def now(self) -> float:
        return time.monotonic() - self.t0

    def say(self, text: str) -> None:
        self.out.write(f"[{self.now():5.1f} s] {text}\n")
        self.out.flush()

    def command(self) -> AckermannControlCommand:
        speed, accel, steer = self.requested
        return AckermannControlCommand(
            stamp_ns=time.monotonic_ns(),
            lateral=AckermannLateralCommand(steering_tire_angle=steer),
            longitudinal=LongitudinalCommand(speed=speed, acceleration=accel),
        )

    async def stack(self) -> None:
        """The scripted stack: a command every 20 ms while it is not silent."""
        while True:
            if self.sending:
                self.system.client.send(self.command())
            await asyncio.sleep(0.02)

    async def observe(self) -> None:
        """Samples for the plot, and the safety reports as they come."""
        while True:
            for message in self.system.client.drain():
                if message.get("type") == "safety_report":
                    kind = str(message["report"])
                    self.reports[kind] += 1
                    if self.reports[kind] == 1:  # the first of each kind is marked
                        self.events.append((self.now(), f"{kind} ({message['field']})"))
            model = self.system.ecu.model
            decoded = self.system.ecu.last_decoded.get("VGW_ControlCmd")
            values = decoded.values if decoded is not None and decoded.enable else {}
            self.samples.append(
                _Sample(
                    self.now(),
                    self.requested,
                    (
                        values.get("speed_mps", 0.0),
                        values.get("accel_mps2", 0.0),
                        values.get("steer_rad", 0.0),
                    ),
                    (model.velocity_mps, model.accel_mps2, model.steer_rad),
                )
            )
            await asyncio.sleep(0.05)

    async def wait(self, seconds: float) -> None:
        await asyncio.sleep(seconds)

    async def until(self, condition: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > end:
                return False
            await asyncio.sleep(0.01)
        return True


async def _script(run: _Run) -> dict[str, float]:
    system = run.system
    gw, model, client = system.gateway, system.ecu.model, system.client
    host, port = gw.link.udp_address or ("?", 0)
    run.say(f"gateway up: reference platform, link udp {host}:{port}, simulated vehicle on a bus")
    client.engage()
    client.send(VehicleStateCommand(gear=Gear.DRIVE))
    engaged = await run.until(lambda: gw.platform.engaged and model.dbw_engaged, 2)
    run.say(f"engage: DBW {'engaged' if engaged else 'NOT engaged'}, gear DRIVE requested")
    await run.until(lambda: model.gear == Gear.DRIVE, 2)
    run.requested = (10.0, 6.0, 0.0)
    run.say("stack asks 6 m/s2 up to 10 m/s: the gateway clamps it to 3 m/s2")
    await run.until(lambda: model.velocity_mps > 9.5, 10)
    clamps = run.reports["clamp_past_threshold"]
    run.say(f"    speed {model.velocity_mps:.1f} m/s, clamp reports so far: {clamps}")
    run.requested = (10.0, 0.5, 0.6)
    run.say("stack steers 0.6 rad: the gateway sends 0.331 rad, the limit")
    await run.wait(1.5)
    run.say(f"    tire angle {model.steer_rad:.3f} rad")
    run.requested = (10.0, 0.5, 0.0)
    await run.wait(1.0)
    client.send(VehicleStateCommand(gear=Gear.PARK))
    await run.wait(0.5)
    gear = Gear(model.gear).name
    run.say(f"stack asks Park at {model.velocity_mps:.1f} m/s: removed, the gear stays {gear}")
    client.send(VehicleStateCommand(wiper=Wiper.LOW))
    await run.until(lambda: model.wiper == Wiper.LOW, 2)
    run.say(
        f"stack turns the wipers on: headlights {'ON' if model.headlight == 2 else 'off'} with them"
    )
    await run.wait(1.0)
    run.sending = False
    silent_at = time.monotonic()
    speed_at_silence = model.velocity_mps
    run.say(f"stack falls silent at {speed_at_silence:.1f} m/s")
    await run.until(lambda: gw.supervisor.phase is Phase.STOPPING, 2)
    detect_ms = (time.monotonic() - silent_at) * 1000
    run.say(f"    watchdog: no command for {detect_ms:.0f} ms -> smooth stop, hazards on")
    min_accel = 0.0
    start = time.monotonic()
    while model.velocity_mps > 0 and time.monotonic() - start < 20:
        min_accel = min(min_accel, model.accel_mps2)
        await asyncio.sleep(0.02)
    standstill_s = time.monotonic() - silent_at
    await run.until(lambda: gw.supervisor.phase is Phase.HOLDING, 5)
    run.say(
        f"    standstill {standstill_s:.1f} s after the last command, blinker "
        f"{Blinker(model.blinker).name}, brake held ({gw.supervisor.phase})"
    )
    return {
        "detect_ms": detect_ms,
        "standstill_s": standstill_s,
        "max_decel_mps2": -min_accel,
        "speed_at_silence": speed_at_silence,
    }


async def run_demo(config: Config, out: TextIO, record: str | None, plot: str | None) -> int:
    """Run the scripted demo; return the exit status."""
    recorder = Recorder(record, config.bus.channel) if record else None  # the bus it is on
    try:
        async with local_system(config, recorder=recorder) as system:
            run = _Run(system, out)
            tasks = [asyncio.create_task(run.stack()), asyncio.create_task(run.observe())]
            try:
                figures = await _script(run)
            finally:
                for task in tasks:
                    task.cancel()
            gateway = system.gateway
            counts = gateway.link.counts
    finally:
        if recorder is not None:
            recorder.stop()
    out.write("\nsummary\n")
    for kind, n in sorted(run.reports.items()):
        out.write(f"  {kind}: {n}\n")
    out.write(
        f"  commands accepted: {counts['accepted']}, rejected: "
        f"{sum(v for k, v in counts.items() if k.startswith('rejected_'))}\n"
    )
    out.write(
        f"  stale command detected after {figures['detect_ms']:.0f} ms; standstill from "
        f"{figures['speed_at_silence']:.1f} m/s in {figures['standstill_s']:.1f} s, "
        f"peak deceleration {figures['max_decel_mps2']:.2f} m/s2\n"
    )
    if recorder is not None:
        out.write(f"  recorded {recorder.frames} frames to {record}\n")
    if plot:
        _plot(run, Path(plot))
        out.write(f"  plot written to {plot}\n")
    return 0


def _plot(run: _Run, path: Path) -> None:
    try:
        import matplotlib  # noqa: PLC0415 (an optional extra)

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415
    except ImportError as err:
        msg = "--plot needs matplotlib: pip install 'vigateway[plot]'"
        raise ConfigError(msg) from err
    t = [s.t for s in run.samples]
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(10, 8))
    labels = [("speed [m/s]", 0), ("acceleration [m/s2]", 1), ("tire angle [rad]", 2)]
    for ax, (label, i) in zip(axes, labels, strict=True):
        ax.plot(t, [s.requested[i] for s in run.samples], "--", label="requested")
        ax.plot(t, [s.sent[i] for s in run.samples], label="sent")
        ax.plot(t, [s.measured[i] for s in run.samples], label="measured")
        ax.set_ylabel(label)
        for when, _ in run.events:
            ax.axvline(when, color="grey", alpha=0.3)
    for when, text in run.events:
        axes[0].annotate(text, (when, 0), rotation=90, fontsize=7, va="bottom")
    axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _run(args: argparse.Namespace) -> int:
    config = load_config(args.config) if args.config else parse_config(DEMO_CONFIG)
    if config.platform.name != "reference":
        msg = "the demo drives the simulated reference vehicle"
        raise ConfigError(msg, path=args.config, key="platform.name")
    # Outputs are checked before the demo runs, not after it.
    if args.record:
        check_output_path(args.record, "--record")
    if args.plot:
        check_output_path(args.plot, "--plot")
        if importlib.util.find_spec("matplotlib") is None:
            raise ConfigError("--plot needs matplotlib: pip install 'vigateway[plot]'")
    log.configure(level=20 if args.log else 40)
    return asyncio.run(run_demo(config, sys.stdout, args.record, args.plot))
