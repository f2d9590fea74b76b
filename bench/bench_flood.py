"""The gateway under a flood of link datagrams: the car keeps driving, memory stays bounded.

The gateway and the simulated vehicle run in this process on a virtual bus, a stand-in stack
sends Ackermann commands at 50 Hz; another process floods the link's UDP port from many source
ports. Runs of the same length: no flood (the baseline), 1-byte garbage from 4,096 source
ports, unsigned engage requests from as many, subscribe requests, valid state commands from 64
senders that stay (each under its own rate limit), and with the ros2 extra ``Engage(true)``
from a DDS participant as fast as it writes. Each run reports datagrams (or samples) sent and
seen, the largest gap between control frames on the bus and its ratio to the baseline's, the
gateway's own TX lateness p99, the senders and subscribers remembered, RSS growth, and whether
the gateway ever stopped the car.

    python bench/bench_flood.py [--seconds S] [--rate HZ]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import importlib.util
import multiprocessing
import os
import resource
import socket
import time
from dataclasses import dataclass

import can
import msgspec

from vigateway.config import parse_config
from vigateway.messages import (
    AckermannControlCommand,
    AckermannLateralCommand,
    Gear,
    LongitudinalCommand,
    VehicleStateCommand,
)
from vigateway.node.in_process import local_system
from vigateway.safety.supervisor import Phase

CONFIG = parse_config(
    '[platform]\nname = "reference"\n[node]\nfeatures = ["gear"]\n'
    "[watchdog]\ncommand_timeout_ms = 200\n"
)
PAYLOADS = {
    "none": b"",
    "garbage": b"x",
    "engage": b'{"type": "mode_change_request", "mode": 1}',
    "subscribe": b'{"type": "subscribe"}',
    "state": b'{"type": "vehicle_state_command", "gear": 1}',
}
DDS = "dds-engage"
"""Engage(true) over DDS from another participant, as fast as it writes (the ros2 extra)."""
STEADY = {"state"}
"""Floods from 64 senders that stay (each under its own rate limit), not ever-new ports."""


def _dds_flood(domain: int, seconds: float, sent: object) -> None:
    """In its own process: ``Engage(true)`` on the gateway's engage topic, as fast as it goes."""
    from cyclonedds.domain import DomainParticipant  # noqa: PLC0415 (the optional extra)
    from cyclonedds.pub import DataWriter  # noqa: PLC0415
    from cyclonedds.topic import Topic  # noqa: PLC0415

    from vigateway.ros2.link import READER_QOS, cyclone_config  # noqa: PLC0415
    from vigateway.ros2.msgs import types_of  # noqa: PLC0415

    ty = types_of("universe")
    os.environ["CYCLONEDDS_URI"] = cyclone_config(parse_config("").ros2)  # the gateway's
    dp = DomainParticipant(domain)
    writer = DataWriter(dp, Topic(dp, "rt/vehicle/engage", ty.Engage), READER_QOS)
    time.sleep(1.0)  # discovery
    sample = ty.Engage(engage=True)
    count = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        writer.write(sample)
        count += 1
    sent.value = count  # type: ignore[attr-defined]


def _flood(  # noqa: PLR0913 (the flood's parameters)
    port: int, payload: bytes, rate_hz: float, seconds: float, sent: object, *, steady: bool
) -> None:
    """In its own process: ``payload`` to the gateway at ``rate_hz``.

    From ever-new source ports (4,096 per socket), or ``steady``: from the same 64 all along.
    """
    socks = []
    for _ in range(64):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.2", 0))
        s.setblocking(False)  # noqa: FBT003 (the socket API)
        socks.append(s)
    count = 0
    start = time.monotonic()
    while (elapsed := time.monotonic() - start) < seconds:
        due = int(elapsed * rate_hz)
        while count < due:
            with_port = socks[count % len(socks)]
            with contextlib.suppress(BlockingIOError):  # the kernel's buffer is full: dropped
                with_port.sendto(payload, ("127.0.0.1", port))
            count += 1
            if (
                not steady and count % 4096 == 0
            ):  # new source ports: new senders, as many as an attacker likes
                idx = (count // 4096) % len(socks)
                socks[idx].close()
                socks[idx] = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks[idx].bind(("127.0.0.2", 0))
                socks[idx].setblocking(False)  # noqa: FBT003
        time.sleep(0.001)
    sent.value = count  # type: ignore[attr-defined]


class _Gaps(can.Listener):
    """The largest gap between two control frames on the bus."""

    def __init__(self) -> None:
        self.last: float | None = None
        self.max_gap_s = 0.0

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id != 0x100:
            return
        now = time.monotonic()
        if self.last is not None:
            self.max_gap_s = max(self.max_gap_s, now - self.last)
        self.last = now


@dataclass
class Result:
    """The figures of one run."""

    kind: str
    sent: int
    seen: int
    max_gap_ms: float
    senders: int
    subscribers: int
    rss_growth_mb: float
    stopped: bool
    late_p99_ms: float
    """The gateway's own TX lateness (its cycle's deadline to the frame's send), p99."""


def _p99(values: object) -> float:
    ordered = sorted(values)  # type: ignore[call-overload]
    return float(ordered[min(len(ordered) - 1, int(len(ordered) * 0.99))]) if ordered else 0.0


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) / 1024


async def run(kind: str, seconds: float, rate_hz: float) -> Result:
    """One run: drive for ``seconds`` while the flood of ``kind`` goes on."""
    gaps = _Gaps()
    config = CONFIG
    if kind == DDS:
        domain = 150 + os.getpid() % 50
        ros2 = msgspec.structs.replace(config.ros2, enabled=True, domain_id=domain)
        config = dataclasses.replace(config, ros2=ros2)
    async with local_system(config) as system:
        g = system.gateway
        listener = can.Bus(interface="virtual", channel=system.channel)
        notifier = can.Notifier(listener, [gaps])
        system.client.engage()
        system.client.send(VehicleStateCommand(gear=Gear.DRIVE))
        stopped = False
        rss0 = _rss_mb()
        sent = multiprocessing.Value("q", 0)
        proc = None
        assert g.link.udp_address is not None
        if kind == DDS:  # spawned: a fork of a process with DDS's threads is not safe
            spawn = multiprocessing.get_context("spawn")
            sent = spawn.Value("q", 0)
            proc = spawn.Process(target=_dds_flood, args=(domain, seconds, sent))
            proc.start()
        elif PAYLOADS[kind]:
            proc = multiprocessing.Process(
                target=_flood,
                args=(g.link.udp_address[1], PAYLOADS[kind], rate_hz, seconds, sent),
                kwargs={"steady": kind in STEADY},
            )
            proc.start()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            now = time.monotonic_ns()
            system.client.send(
                AckermannControlCommand(
                    now,
                    AckermannLateralCommand(now, 0.0, 0.0),
                    LongitudinalCommand(now, 5.0, 1.0, 0.0),
                )
            )
            stopped = stopped or g.supervisor.phase in (Phase.STOPPING, Phase.HOLDING)
            await asyncio.sleep(0.02)
        if proc is not None:
            proc.join()
        counts = g.link.counts
        result = Result(
            kind,
            int(sent.value),
            g.counts["ros2_samples"]
            if kind == DDS
            else counts["datagrams"] + counts["kernel_drops"],
            gaps.max_gap_s * 1000,
            g.link.senders,
            g.link.subscribers,
            _rss_mb() - rss0,
            stopped,
            _p99(g.tx_lateness_ns) / 1e6,
        )
    # After the gateway ended: stopping the notifier joins its thread, which blocks the loop.
    notifier.stop()
    listener.shutdown()
    return result


def main() -> None:
    """Run the four floods and print a table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=8000.0, help="flood datagrams/s")
    args = parser.parse_args()
    print(f"{args.seconds:g} s per run, flood {args.rate:,.0f} datagrams/s from many ports")
    print(
        "kind       sent     seen+dropped  max TX gap  / none  late p99  senders  subscribers"
        "  RSS +MB  stopped"
    )
    baseline = None
    kinds = list(PAYLOADS)
    if importlib.util.find_spec("cyclonedds") is not None:
        kinds.append(DDS)
    for kind in kinds:
        r = asyncio.run(run(kind, args.seconds, args.rate))
        baseline = baseline or r.max_gap_ms
        ratio = r.max_gap_ms / baseline
        print(
            f"{r.kind:9s} {r.sent:8d} {r.seen:12d} {r.max_gap_ms:9.1f} ms {ratio:6.2f}x"
            f" {r.late_p99_ms:6.2f} ms {r.senders:7d} {r.subscribers:12d} {r.rss_growth_mb:8.1f}"
            f"  {r.stopped}"
        )


if __name__ == "__main__":
    main()
