"""Gateway figures, each beside a floor or a baseline measured in the same run.

1. link -> CAN latency: from a command datagram leaving the client to its frame on the bus,
   p50/p99/p99.9, beside a bare forwarder (UDP datagram -> ``bus.send``) on the same path;
2. TX cycle timing at 100 Hz: lateness against the absolute deadline and CPU (share of a core,
   and CPU time a cycle), beside a naive loop that sleeps one period per cycle;
3. watchdog: in every trial, the first stop frame is on the bus within command_timeout + one
   cycle of the last command;
4. peak RSS of ``vigateway run --config configs/sim.toml``.

    python bench/bench_gateway.py [--quick]
    python -m tests.kernel.vm --run .venv/bin/python bench/bench_gateway.py --socketcan --quick

With ``--socketcan`` figures 1 and 2 run on a ``vcan`` interface of the kernel (made for the run:
root and the ``vcan`` module, or the kernel tier's VM), the floors on the same interface, and
figures 3 and 4 are left out. In the VM (``VIGATEWAY_KERNEL_SLOW``, software emulation) every
period and timeout is that many times longer (100 Hz becomes 5 Hz), and only the ratios mean
anything.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import AsyncIterator
from pathlib import Path

import can
import cantools
import msgspec

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.kernel.rig import unavailable, vcan  # the kernel tier's machinery, from the source
from vigateway.bus import BusSettings
from vigateway.config import parse_config
from vigateway.link.client import GatewayClient
from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    Gear,
    LongitudinalCommand,
    VehicleStateCommand,
)
from vigateway.node.assembly import System, open_system
from vigateway.node.gateway import Gateway
from vigateway.node.in_process import local_system
from vigateway.platforms.interface import FrameSender
from vigateway.safety.supervisor import Phase

ROOT = Path(__file__).resolve().parents[1]
DB = cantools.database.load_file(str(ROOT / "dbc" / "vigateway_dbw.dbc"))
CONTROL = DB.get_message_by_name("VGW_ControlCmd")
CONFIG = """
[platform]
name = "reference"
[node]
features = ["gear"]
cycle_time_ms = {cycle}
tx_on_command = {prompt}
[watchdog]
command_timeout_ms = {timeout}
resume_cycles = 5
"""


SLOW = float(os.environ.get("VIGATEWAY_KERNEL_SLOW", "1"))
"""Under the kernel tier's emulation every period and deadline is this many times longer."""
BUS: dict[str, str] = {"interface": "virtual"}
"""The bus kind of figures 1 and 2 (``--socketcan``: ``socketcan`` and the run's interface)."""


def open_bus(channel: str) -> can.BusABC:
    """A bus of the run's kind: on the virtual bus, ``channel``; on SocketCAN, the interface."""
    return can.Bus(**{"channel": channel, **BUS})


def channel_of(name: str) -> str:
    """A fresh virtual channel, or the run's one interface."""
    return BUS.get("channel", f"{name}-{uuid.uuid4().hex}")


def pct(values: list[float], q: float) -> float:
    """The q-quantile (0..1) of values."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


class Arrivals(can.Listener):
    """Monotonic arrival time of each VGW_ControlCmd frame, by its SpeedCmd value."""

    def __init__(self) -> None:
        self.seen: dict[int, int] = {}
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        """Note the first arrival of each speed value."""
        if msg.arbitration_id != CONTROL.frame_id:
            return
        now = time.monotonic_ns()
        speed = CONTROL.decode(msg.data, decode_choices=False)["SpeedCmd"]
        key = round(float(speed) / 0.02)  # type: ignore[arg-type]
        with self.lock:
            self.seen.setdefault(key, now)


def command(speed: float) -> AckermannControlCommand:
    """An Ackermann command stamped now."""
    return AckermannControlCommand(
        stamp_ns=time.monotonic_ns(),
        lateral=AckermannLateralCommand(),
        longitudinal=LongitudinalCommand(speed=speed, acceleration=0.5),
    )


@contextlib.asynccontextmanager
async def _gateway_alone(cycle_ms: float, *, prompt: bool) -> AsyncIterator[System]:
    """The gateway with no vehicle in the process (reports never come: no startup timeout)."""
    config = parse_config(
        CONFIG.format(cycle=cycle_ms * SLOW, prompt=str(prompt).lower(), timeout=200 * SLOW)
        + "startup_timeout_ms = 600000\n"
    )
    config = dataclasses.replace(config, link=msgspec.structs.replace(config.link, udp_port=0))
    settings = BusSettings(interface=BUS["interface"], channel=channel_of("alone"))
    async with open_system(config, bus=settings) as system:
        yield system


async def latency_gateway(n: int, rate_hz: float) -> list[float]:
    """Datagram sent -> its frame on the bus, through the gateway alone (us)."""
    async with _gateway_alone(20, prompt=True) as system:
        return await _latency(system.gateway, system.settings.channel, n, rate_hz)


async def _latency(gateway: Gateway, channel: str, n: int, rate_hz: float) -> list[float]:
    listener_bus = open_bus(channel)
    arrivals = Arrivals()
    notifier = can.Notifier(listener_bus, [arrivals])
    host, port = gateway.link.udp_address or ("", 0)
    client = await GatewayClient.connect(host, port)
    client.engage()  # no vehicle answers: the handshake rests in ENABLE_SENT, which sends
    for _ in range(50):
        client.send(command(1.0))
        await asyncio.sleep(0.02 * SLOW)
    sent: dict[int, int] = {}
    for i in range(n):
        key = 100 + (i % 1500)  # distinct SpeedCmd values, 2.0 .. 32.0 m/s
        message = command(key * 0.02)
        sent[key] = time.monotonic_ns()
        client.send(message)
        await asyncio.sleep(1 / rate_hz)
    await asyncio.sleep(0.1)
    client.close()
    notifier.stop()
    listener_bus.shutdown()
    return [(arrivals.seen[k] - t) / 1e3 for k, t in sent.items() if k in arrivals.seen]


async def latency_floor(n: int, rate_hz: float) -> list[float]:
    """A bare forwarder: datagram -> can.Message -> bus.send, on the same loop and bus kind."""
    channel = channel_of("floor")
    bus = open_bus(channel)
    listener_bus = open_bus(channel)
    arrivals = Arrivals()
    notifier = can.Notifier(listener_bus, [arrivals])

    class Forward(asyncio.DatagramProtocol):
        def datagram_received(self, data: bytes, addr: object) -> None:
            speed = float(data)
            frame = CONTROL.encode(
                {
                    "AccelCmd": 0.5,
                    "SteerAngleCmd": 0,
                    "SpeedCmd": speed,
                    "SteerRateCmd": 0,
                    "EnableCmd": 1,
                    "Counter": 0,
                    "Checksum": 0,
                }
            )
            bus.send(can.Message(arbitration_id=CONTROL.frame_id, is_extended_id=False, data=frame))

    loop = asyncio.get_running_loop()
    server, _ = await loop.create_datagram_endpoint(Forward, local_addr=("127.0.0.1", 0))
    port = server.get_extra_info("sockname")[1]
    client, _ = await loop.create_datagram_endpoint(
        asyncio.DatagramProtocol, remote_addr=("127.0.0.1", port)
    )
    sent: dict[int, int] = {}
    for i in range(n):
        key = 100 + (i % 1500)
        sent[key] = time.monotonic_ns()
        client.sendto(f"{key * 0.02:.2f}".encode())
        await asyncio.sleep(1 / rate_hz)
    await asyncio.sleep(0.1)
    notifier.stop()
    server.close()
    client.close()
    bus.shutdown()
    listener_bus.shutdown()
    return [(arrivals.seen[k] - t) / 1e3 for k, t in sent.items() if k in arrivals.seen]


async def tx_timing_gateway(seconds: float) -> tuple[list[float], float]:
    """The gateway alone, cycling at 100 Hz."""
    async with _gateway_alone(10, prompt=False) as system:
        gateway = system.gateway
        sink = open_bus(system.settings.channel)
        try:
            await asyncio.sleep(0.5)
            gateway.tx_lateness_ns.clear()
            cpu0, wall0 = time.process_time(), time.monotonic()
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                while sink.recv(0) is not None:
                    pass
                await asyncio.sleep(0.05)
            cpu = (time.process_time() - cpu0) / (time.monotonic() - wall0)
            late = [x / 1e3 for x in gateway.tx_lateness_ns]
        finally:
            sink.shutdown()
    return late, cpu


async def tx_timing_naive(seconds: float) -> tuple[list[float], list[float], float]:
    """One send and one ``asyncio.sleep(period)`` per cycle.

    Returns the lateness of each wake against one period after the previous wake, the drift
    against the absolute schedule ``start + i * period``, and the CPU share.
    """
    channel = channel_of("naive")
    bus = open_bus(channel)
    sink = open_bus(channel)
    frame = can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes(8))
    period = 0.01 * SLOW
    loop = asyncio.get_running_loop()
    start = previous = loop.time()
    lateness, drift = [], []
    cpu0, wall0 = time.process_time(), time.monotonic()
    i = 0
    while loop.time() - start < seconds:
        bus.send(frame)
        while sink.recv(0) is not None:
            pass
        await asyncio.sleep(period)
        i += 1
        now = loop.time()
        lateness.append((now - previous - period) * 1e6)
        drift.append((now - (start + i * period)) * 1e6)
        previous = now
    cpu = (time.process_time() - cpu0) / (time.monotonic() - wall0)
    bus.shutdown()
    sink.shutdown()
    return lateness, drift, cpu


async def watchdog_trials(trials: int) -> list[float]:
    """Milliseconds from the last command to the first frame of the stop, in each trial.

    A frame is a stop frame when the gateway sends it while stopping (the sender is wrapped to
    note the phase at each control frame).
    """
    config = parse_config(CONFIG.format(cycle=20, prompt="true", timeout=200))
    holder: dict[str, Gateway] = {}
    frames: list[tuple[int, Phase]] = []

    def wrap(send: FrameSender) -> FrameSender:
        def noting(frame: can.Message) -> None:
            send(frame)
            if frame.arbitration_id == CONTROL.frame_id and "gw" in holder:
                frames.append((time.monotonic_ns(), holder["gw"].supervisor.phase))

        return noting

    out = []
    async with local_system(config, wrap_send=wrap) as system:
        gw, client = system.gateway, system.client
        holder["gw"] = gw
        client.engage()
        client.send(VehicleStateCommand(gear=Gear.DRIVE))
        await asyncio.sleep(1.0)
        for _ in range(trials):
            client.engage()
            for _ in range(15):
                await asyncio.sleep(0.02)
                client.send(command(3.0))
                last = time.monotonic_ns()
            frames.clear()
            while gw.supervisor.phase is Phase.ACTIVE:
                await asyncio.sleep(0.005)
            await asyncio.sleep(0.05)
            first_stop = next(t for t, phase in frames if t > last and phase is not Phase.ACTIVE)
            out.append((first_stop - last) / 1e6)
    return out


def peak_rss_mb(seconds: float) -> float:
    """VmHWM of the daemon on the sim config after ``seconds``."""
    proc = subprocess.Popen(  # noqa: S603 (our own interpreter and module)
        [
            sys.executable,
            "-m",
            "vigateway",
            "run",
            "--config",
            str(ROOT / "configs" / "sim.toml"),
            "--port",
            "0",
        ],
        stdout=subprocess.DEVNULL,
    )
    peak = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            for line in Path(f"/proc/{proc.pid}/status").read_text().splitlines():
                if line.startswith("VmHWM:"):
                    peak = max(peak, int(line.split()[1]))
        except FileNotFoundError:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    proc.wait(30)
    return peak / 1024


def row(name: str, values: list[float], unit: str = "us") -> str:
    """One line of figures."""
    return (
        f"{name:<34} n={len(values):5d}  p50 {pct(values, 0.5):9.1f}  p99 {pct(values, 0.99):9.1f}"
        f"  p99.9 {pct(values, 0.999):9.1f}  max {max(values):9.1f} {unit}"
    )


async def main_async(*, quick: bool) -> None:
    """Run and print every figure."""
    n = 300 if quick else 1000
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cores, figures 1-2 on {BUS}")
    print("\n1. link -> CAN latency (command datagram sent -> its frame on the bus)")
    floor = await latency_floor(n, 100 / SLOW)
    gw = await latency_gateway(n, 100 / SLOW)
    print(row("bare UDP -> bus.send forwarder", floor))
    print(row("vigateway, gateway alone", gw))
    print(f"   ratio p99 gateway / floor: {pct(gw, 0.99) / pct(floor, 0.99):.1f}x")
    seconds = 3.0 if quick else 10.0
    seconds *= SLOW
    hz = 100 / SLOW
    print(f"\n2. TX cycle at {hz:g} Hz, {seconds:.0f} s (lateness against the absolute deadline)")
    naive, drift, naive_cpu = await tx_timing_naive(seconds)
    late, cpu = await tx_timing_gateway(seconds)
    period_us = 10_000 * SLOW
    naive_row = row("naive sleep: per-cycle lateness", naive)
    print(f"{naive_row}  cpu {naive_cpu * 100:.1f}%, {naive_cpu * period_us:.0f} us a cycle")
    print(row("naive sleep: drift from schedule", drift))
    gateway_row = row("vigateway TX: lateness vs deadline", late)
    print(f"{gateway_row}  cpu {cpu * 100:.1f}%, {cpu * period_us:.0f} us a cycle (process)")
    ratio = pct(late, 0.99) / pct(naive, 0.99)
    print(f"   ratio p99 lateness gateway / naive per cycle: {ratio:.2f}x")
    print(f"   ratio cpu gateway / naive: {cpu / naive_cpu:.2f}x")
    if BUS["interface"] != "virtual":
        return  # the watchdog and the daemon's memory are the virtual bus's figures
    trials = 20 if quick else 100
    print(f"\n3. watchdog, {trials} trials (last command -> first stop frame; limit 220 ms)")
    stops = await watchdog_trials(trials)
    print(row("time to the first stop frame", stops, "ms"))
    print(f"   within command_timeout + one cycle in {sum(s <= 220 for s in stops)}/{trials}")
    print("\n4. peak RSS of vigateway run --config configs/sim.toml")
    print(f"   {peak_rss_mb(3.0 if quick else 6.0):.1f} MB (VmHWM)")


def main() -> None:
    """Parse the options and run."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer samples, shorter runs")
    parser.add_argument("--socketcan", action="store_true", help="figures 1-2 on a vcan interface")
    args = parser.parse_args()
    if not args.socketcan:
        asyncio.run(main_async(quick=args.quick))
        return
    why = unavailable()
    if why is not None:
        sys.exit(f"error: no vcan interface here ({why}): python -m tests.kernel.vm --run ...")
    with vcan() as name:
        BUS.update(interface="socketcan", channel=name)
        asyncio.run(main_async(quick=args.quick))


if __name__ == "__main__":
    main()
