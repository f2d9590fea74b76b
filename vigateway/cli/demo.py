"""``vigateway demo``: the gateway, the simulated vehicle and a scripted stack, in one process.

On the in-process virtual bus and UDP loopback, in real time (about 17 s): engage, accelerate
with an out-of-range request (6 m/s^2), steer past the limit, ask for Park at speed, turn the
wipers on, then fall silent: the watchdog stops the car smoothly with hazards. Each stage is
narrated from what the gateway reported over the link and what the vehicle did; a summary ends
it. ``--record`` writes the bus as a candump -L log; ``--plot`` draws requested, sent and measured
speed, acceleration and steering, the phases, the stack's last command, the watchdog's stop and
the safety events (needs the ``plot`` extra: matplotlib). Ctrl-C: the stack stops, the gateway
stops the car in order, exit status 130.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import importlib.util
import math
import signal
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TextIO

from vigateway import log
from vigateway.cli.interrupt import after_stop
from vigateway.config import Config, load_config, parse_config
from vigateway.errors import ConfigError
from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    Blinker,
    Gear,
    LongitudinalCommand,
    VehicleStateCommand,
    Wiper,
)
from vigateway.node.in_process import LocalSystem, local_system
from vigateway.node.record import recorder_for
from vigateway.safety.supervisor import Phase
from vigateway.small_files import check_output_path

if TYPE_CHECKING:
    from matplotlib.figure import Figure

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


_NAN = float("nan")
_PHASE_COLOURS = {"active": "tab:green", "stopping": "tab:orange", "holding": "tab:red"}


@dataclass
class _Sample:
    t: float
    requested: tuple[float, float, float]
    sent: tuple[float, float, float]
    measured: tuple[float, float, float]
    phase: str


@dataclass
class _Run:
    system: LocalSystem
    out: TextIO
    t0: float = field(default_factory=time.monotonic)
    requested: tuple[float, float, float] = (0.0, 0.0, 0.0)
    samples: list[_Sample] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)
    reports: Counter[str] = field(default_factory=Counter)
    stage_reports: Counter[str] = field(default_factory=Counter)
    """The safety reports since the stage began (one stage of the script)."""
    sending: bool = True
    last_command_t: float | None = None
    """When the stack sent its last command (run time, s)."""
    stop_t: float | None = None
    """When the watchdog's stop began: its first stop frame goes out at once."""

    def now(self) -> float:
        return time.monotonic() - self.t0

    def say(self, text: str) -> None:
        self.out.write(f"[{self.now():5.1f} s] {text}\n")
        self.out.flush()

    def stage(self, text: str) -> None:
        """A new stage of the script: narrated, and its safety reports counted afresh."""
        self.stage_reports.clear()
        self.say(text)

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
                self.last_command_t = self.now()
            await asyncio.sleep(0.02)

    async def observe(self) -> None:
        """Samples for the plot, and the safety reports as they come."""
        while True:
            for message in self.system.client.drain():
                if message.get("type") == "safety_report":
                    kind = str(message["report"])
                    self.reports[kind] += 1
                    self.stage_reports[kind] += 1
                    if self.reports[kind] == 1:  # the first of each kind is marked
                        self.events.append((self.now(), f"{kind} ({message['field']})"))
            model = self.system.ecu.model
            decoded = self.system.ecu.last_decoded.get("VGW_ControlCmd")
            values = decoded.values if decoded is not None and decoded.enable else {}
            self.samples.append(
                _Sample(
                    self.now(),
                    self.requested if self.sending else (_NAN, _NAN, _NAN),
                    (
                        values.get("speed_mps", 0.0),
                        values.get("accel_mps2", 0.0),
                        values.get("steer_rad", 0.0),
                    ),
                    (model.velocity_mps, model.accel_mps2, model.steer_rad),
                    str(self.system.gateway.supervisor.phase),
                )
            )
            await asyncio.sleep(0.05)

    async def wait(self, seconds: float) -> None:
        await asyncio.sleep(seconds)

    async def until(
        self, condition: Callable[[], bool], timeout: float, poll_s: float = 0.01
    ) -> bool:
        end = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > end:
                return False
            await asyncio.sleep(poll_s)
        return True


async def _steer_at_once(run: _Run) -> None:
    """The stage where the stack steers 0.6 rad in one command at 10 m/s."""
    gw, model = run.system.gateway, run.system.ecu.model
    limits = gw.config.safety.state_machine
    run.requested = (10.0, 0.5, 0.6)
    clamp = limits.front_wheel_limits.max
    run.stage(f"stack steers 0.6 rad at once: the safety state machine clamps it to {clamp:g} rad,")
    await run.wait(1.5)
    envelope = gw.core.envelope.config
    v = model.velocity_mps
    lat = envelope.lat_acc_mps2.at(v)
    allowed = min(envelope.steer_rad.at(v), math.atan(lat * envelope.wheelbase_m / v**2))
    run.say(
        f"    the envelope lets {allowed:.3f} rad through at {v:.1f} m/s ({lat:g} m/s2 of lateral "
        f"acceleration), reached at {envelope.steer_rate_rps.at(v):g} rad/s and "
        f"{envelope.lat_jerk_mps3.at(v):g} m/s3 at most"
    )
    high = run.stage_reports["high_frequency_steer_command"]
    run.say(f"    tire angle {model.steer_rad:.3f} rad")
    run.say(
        f"    a step is content above {limits.hf_cutoff_hz:g} Hz: high_frequency_steer_command "
        f"for {high} commands,"
    )
    run.say(
        f"    while its high-pass part over the last {limits.hf_window_ms:g} ms is above "
        f"{limits.hf_steer_command_rms_rad:g} rad rms"
    )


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
    run.stage("stack asks 6 m/s2 up to 10 m/s: the gateway clamps it to 3 m/s2")
    await run.until(lambda: model.velocity_mps > 9.5, 10)
    clamps = run.stage_reports["clamp_past_threshold"]
    run.say(f"    speed {model.velocity_mps:.1f} m/s; {clamps} clamp reports in this stage:")
    run.say("    one per command (50 a second) while the stack asks for more than the limit")
    await _steer_at_once(run)
    run.requested = (10.0, 0.5, 0.0)
    await run.wait(1.0)
    client.send(VehicleStateCommand(gear=Gear.PARK))
    await run.wait(0.5)
    gear = Gear(model.gear).name
    run.stage(f"stack asks Park at {model.velocity_mps:.1f} m/s: removed, the gear stays {gear}")
    client.send(VehicleStateCommand(wiper=Wiper.LOW))
    await run.until(lambda: model.wiper == Wiper.LOW, 2)
    run.stage(
        f"stack turns the wipers on: headlights {'ON' if model.headlight == 2 else 'off'} with them"
    )
    await run.wait(1.0)
    run.sending = False
    speed_at_silence = model.velocity_mps
    run.stage(f"stack falls silent at {speed_at_silence:.1f} m/s")
    await run.until(lambda: gw.supervisor.phase is Phase.STOPPING, 2, poll_s=0.002)
    run.stop_t = run.now()
    last = run.last_command_t if run.last_command_t is not None else run.stop_t
    detect_ms = (run.stop_t - last) * 1000
    run.say(f"    watchdog: {detect_ms:.0f} ms after the last command -> smooth stop, hazards on")
    min_accel = 0.0
    start = time.monotonic()
    while model.velocity_mps > 0 and time.monotonic() - start < 20:
        min_accel = min(min_accel, model.accel_mps2)
        await asyncio.sleep(0.02)
    standstill_s = run.now() - last
    await run.until(lambda: gw.supervisor.phase is Phase.HOLDING, 5)
    run.say(
        f"    standstill {standstill_s:.1f} s after the last command, blinker "
        f"{Blinker(model.blinker).name}, brake held ({gw.supervisor.phase})"
    )
    await run.wait(0.5)  # a little of the hold, for the plot
    return {
        "detect_ms": detect_ms,
        "standstill_s": standstill_s,
        "max_decel_mps2": -min_accel,
        "speed_at_silence": speed_at_silence,
    }


async def run_demo(config: Config, out: TextIO, record: str | None, plot: str | None) -> int:
    """Run the scripted demo; return the exit status (130 after Ctrl-C, once the car stopped)."""
    recorder = recorder_for(record, config.bus.channel) if record else None  # the bus it is on
    loop = asyncio.get_running_loop()
    interrupted = False
    try:
        async with local_system(config, recorder=recorder) as system:
            run = _Run(system, out)
            tasks = [asyncio.create_task(run.stack()), asyncio.create_task(run.observe())]
            script = asyncio.create_task(_script(run))

            def on_interrupt() -> None:
                nonlocal interrupted
                if not interrupted:
                    interrupted = True
                    run.sending = False
                    out.write("\nCtrl-C: the stack stops; the gateway stops the car in order\n")
                    script.cancel()

            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(signal.SIGINT, on_interrupt)
            try:
                figures = await script
            except asyncio.CancelledError:
                if not interrupted:
                    raise
            finally:
                for task in tasks:
                    task.cancel()
            gateway = system.gateway
            counts = gateway.link.counts
            findings = sorted(k[12:] for k in gateway.counts if k.startswith("implausible_"))
    finally:
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.remove_signal_handler(signal.SIGINT)
        if recorder is not None:
            recorder.stop()
    if interrupted:
        return after_stop([signal.SIGINT], gateway.handed_back)
    out.write("\nsummary\n")
    for kind, n in sorted(run.reports.items()):
        out.write(f"  {kind}: {n}\n")
    out.write(
        f"  commands accepted: {counts['accepted']}, rejected: "
        f"{sum(v for k, v in counts.items() if k.startswith('rejected_'))}\n"
    )
    out.write(f"  plausibility findings: {', '.join(findings) or 'none: the car did as asked'}\n")
    out.write(
        f"  stop began {figures['detect_ms']:.0f} ms after the last command; standstill from "
        f"{figures['speed_at_silence']:.1f} m/s in {figures['standstill_s']:.1f} s, "
        f"peak deceleration {figures['max_decel_mps2']:.2f} m/s2\n"
    )
    if recorder is not None:
        out.write(f"  recorded {recorder.frames} frames to {record}\n")
    if plot:
        figure(run).savefig(plot, dpi=100)
        out.write(f"  plot written to {plot}\n")
    return 0


def _phase_spans(samples: list[_Sample]) -> list[tuple[str, float, float]]:
    """The runs of one phase: (phase, from, to)."""
    spans: list[tuple[str, float, float]] = []
    for s in samples:
        if spans and spans[-1][0] == s.phase:
            spans[-1] = (s.phase, spans[-1][1], s.t)
        else:
            spans.append((s.phase, spans[-1][2] if spans else s.t, s.t))
    return spans


def figure(run: _Run) -> Figure:
    """The run as a figure.

    Requested (until the stack fell silent), sent and measured; the phases shaded, the stack's
    last command and the watchdog's stop marked, the first safety report of each kind too.
    """
    import matplotlib  # noqa: PLC0415 (an optional extra, checked before the run)

    matplotlib.use("Agg")
    from matplotlib.figure import Figure  # noqa: PLC0415

    fig = Figure(figsize=(11, 8.5))
    axes = fig.subplots(3, 1, sharex=True)
    t = [s.t for s in run.samples]
    labels = ["speed [m/s]", "acceleration [m/s²]", "tire angle [rad]"]
    spans = _phase_spans(run.samples)
    for i, (ax, label) in enumerate(zip(axes, labels, strict=True)):
        labelled: set[str] = set()
        for phase, begin, end in spans:
            if phase in _PHASE_COLOURS:
                first = i == 0 and phase not in labelled
                labelled.add(phase)
                colour = _PHASE_COLOURS[phase]
                name = f"phase: {phase}" if first else None
                ax.axvspan(begin, end, color=colour, alpha=0.12, lw=0, label=name)
        lines = (
            ("--", "requested by the stack", [s.requested[i] for s in run.samples]),
            ("-", "sent on the bus", [s.sent[i] for s in run.samples]),
            ("-", "measured by the vehicle", [s.measured[i] for s in run.samples]),
        )
        for style, name, values in lines:
            ax.plot(t, values, style, label=name if i == 0 else None)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        for when, _ in run.events:
            ax.axvline(when, color="grey", alpha=0.3, lw=0.8)
        if run.last_command_t is not None:
            name = "the stack's last command" if i == 0 else None
            ax.axvline(run.last_command_t, color="black", ls=":", lw=1.2, label=name)
        if run.stop_t is not None:
            name = "watchdog stop: first stop frame" if i == 0 else None
            ax.axvline(run.stop_t, color="tab:red", lw=1.2, label=name)
    for when, text in run.events:
        axes[0].annotate(
            text,
            (when, 0),
            rotation=90,
            fontsize=7,
            va="bottom",
            xytext=(2, 2),
            textcoords="offset points",
        )
    axes[-1].set_xlabel("time since the gateway came up [s]")
    fig.suptitle(
        "vigateway demo: the stack drives, falls silent; the watchdog stops the car, hazards on"
    )
    fig.legend(loc="upper center", bbox_to_anchor=(0.5, 0.955), ncol=4, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.91))
    return fig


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
