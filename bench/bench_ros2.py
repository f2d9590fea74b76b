"""ROS 2 command -> CAN frame latency, beside the UDP link's, in the same run and gateway.

One gateway (no vehicle in the process, the reference platform on a virtual bus) with both
links. The UDP figure: a command datagram sent -> its frame on the bus (as in
``bench_gateway.py``). The ROS 2 figure: a ``Control`` written by a Cyclone DDS participant in
another process (loopback, multicast off) -> its frame on the bus; both ends read
``CLOCK_MONOTONIC``, which is the machine's. Each command carries its own speed value, so each
frame is matched to the command that caused it. 100 Hz, ``--n`` commands each.

    python bench/bench_ros2.py [--quick]
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import os
import random
import subprocess
import sys
import time
import uuid
from pathlib import Path

import can
import msgspec
from bench_gateway import CONFIG, Arrivals, _latency, pct, row

from vigateway.bus import BusSettings
from vigateway.config import parse_config
from vigateway.node.assembly import open_system

ROOT = Path(__file__).resolve().parents[1]
XML = (
    '<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface name="lo"/>'
    "</Interfaces><AllowMulticast>false</AllowMulticast></General><Discovery>"
    "<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>100"
    '</MaxAutoParticipantIndex><Peers><Peer address="127.0.0.1"/></Peers></Discovery>'
    "</Domain></CycloneDDS>"
)


def writer(domain: int, n: int, rate_hz: float) -> None:
    """The other process: engage, warm up, then ``n`` keyed Controls; print the send times."""
    from cyclonedds.domain import DomainParticipant  # noqa: PLC0415 (this process only)
    from cyclonedds.pub import DataWriter  # noqa: PLC0415
    from cyclonedds.topic import Topic  # noqa: PLC0415

    from vigateway.ros2.link import READER_QOS  # noqa: PLC0415
    from vigateway.ros2.msgs import types_of  # noqa: PLC0415

    ty = types_of("universe")
    dp = DomainParticipant(domain)
    control = DataWriter(dp, Topic(dp, "rt/control/command/control_cmd", ty.Control), READER_QOS)
    engage = DataWriter(dp, Topic(dp, "rt/vehicle/engage", ty.Engage), READER_QOS)
    time.sleep(2.0)  # discovery

    def sample(speed: float) -> object:
        sec, ns = divmod(time.monotonic_ns(), 1_000_000_000)
        t = ty.Time(sec, ns)
        lon = ty.Longitudinal(t, t, speed, 0.5, 0.0, is_defined_acceleration=True)
        return ty.Control(t, t, ty.Lateral(t, t), lon)

    engage.write(ty.Engage(ty.Time(*divmod(time.monotonic_ns(), 1_000_000_000)), engage=True))
    for _ in range(50):
        control.write(sample(1.0))
        time.sleep(0.02)
    sent: dict[int, int] = {}
    for i in range(n):
        key = 100 + (i % 1500)
        message = sample(key * 0.02)
        sent[key] = time.monotonic_ns()
        control.write(message)
        time.sleep(1 / rate_hz)
    time.sleep(0.2)
    print(json.dumps(sent))


async def latency_ros2(channel: str, domain: int, n: int, rate_hz: float) -> list[float]:
    """A Control written in another process -> its frame on the bus (us)."""
    bus = can.Bus(interface="virtual", channel=channel)
    arrivals = Arrivals()
    notifier = can.Notifier(bus, [arrivals])
    env = os.environ | {"CYCLONEDDS_URI": XML}
    proc = await asyncio.create_subprocess_exec(
        sys.executable, __file__, "--writer", str(domain), "--n", str(n),
        env=env, stdout=asyncio.subprocess.PIPE,
    )  # fmt: skip
    out, _ = await proc.communicate()
    notifier.stop()
    bus.shutdown()
    sent = {int(k): v for k, v in json.loads(out).items()}
    return [(arrivals.seen[k] - t) / 1e3 for k, t in sent.items() if k in arrivals.seen]


async def main_async(n: int) -> None:
    """Both links, one gateway, the same rate."""
    domain = random.randint(1, 200)
    text = CONFIG.format(cycle=20, prompt="true") + "startup_timeout_ms = 600000\n"
    config = parse_config(text + f"[ros2]\nenabled = true\ndomain_id = {domain}\n")
    config = dataclasses.replace(config, link=msgspec.structs.replace(config.link, udp_port=0))
    settings = BusSettings(interface="virtual", channel=f"ros2-{uuid.uuid4().hex}")
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cores; {n} commands at 100 Hz each")
    async with open_system(config, bus=settings) as system:
        udp = await _latency(system.gateway, settings.channel, n, 100)
        ros2 = await latency_ros2(settings.channel, domain, n, 100)
        counts = system.gateway.counts
    print(row("UDP link -> CAN frame", udp))
    print(row("ROS 2 (DDS, other process) -> CAN", ros2))
    print(f"   ratio p50 ROS 2 / UDP: {pct(ros2, 0.5) / pct(udp, 0.5):.2f}x, "
          f"p99: {pct(ros2, 0.99) / pct(udp, 0.99):.2f}x")  # fmt: skip
    print(f"   ROS 2 samples taken {counts['ros2_samples']}, superseded "
          f"{counts['ros2_superseded']}; frames matched {len(ros2)}/{n}")  # fmt: skip


def main() -> None:
    """Parse the options and run."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="300 commands a link")
    parser.add_argument("--n", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--writer", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    n = args.n or (300 if args.quick else 1000)
    if args.writer is not None:
        writer(args.writer, n, 100)
        return
    subprocess.run([sys.executable, "-c", "import cyclonedds"], check=True)  # the extra is here
    asyncio.run(main_async(n))


if __name__ == "__main__":
    main()
