"""A bounded soak: the whole system under load, then every counter checked against the others.

Commands at ``command_hz`` from the link client; ``traffic_fps`` frames/s of other traffic (ids
the vehicle mapping does not know) from another node on the bus; the simulated vehicle and the
safety monitor as in every end-to-end test. Afterwards:

- no frame lost on the link: every command sent was accepted, none rejected;
- every frame on the bus accounted for: the gateway saw exactly the traffic frames sent
  (``unknown_id``), every frame it received is a good report, a rejection or unknown;
- the vehicle received every command frame the gateway sent (no loss on the bus);
- memory: RSS after a warm-up and at the end (growth), TX lateness (the worst cycle).

Used by ``tests/node/test_soak.py`` (30 s) and ``bench/soak.py`` (10 minutes).
"""

from __future__ import annotations

import asyncio
import os
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import can

from vigateway.platforms.interface import FrameSender

from .harness import Rig, drive, running
from .loopbus import LoopBus

_PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_bytes() -> int:
    """The process's resident set now (not the peak)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * _PAGE


@dataclass
class SoakResult:
    seconds: float
    commands_sent: int
    accepted: int
    rejected: int
    traffic_sent: int
    traffic_seen: int
    rx_frames: int
    rx_accounted: int
    tx_frames: int
    vehicle_received: int
    rss_start: int
    rss_end: int
    worst_tx_lateness_ms: float
    cycle_ms: float
    phases: Counter[str]
    rss_trend: list[tuple[float, int]]
    rejections: dict[str, int]
    findings: dict[str, int]
    """The plausibility monitor's findings (none, on a vehicle that obeys)."""
    first_stop: dict[str, object] | None = None
    """When (seconds into the run) and why the gateway first stopped the car, if it did."""

    def as_dict(self) -> dict[str, object]:
        """The figures, for JSON."""
        return {k: (dict(v) if isinstance(v, Counter) else v) for k, v in vars(self).items()}

    def lines(self) -> list[str]:
        growth = (self.rss_end - self.rss_start) / 1e6
        return [
            f"{self.seconds:.0f} s: {self.commands_sent} commands sent, {self.accepted} accepted,"
            f" {self.rejected} rejected {self.rejections or ''}",
            f"other traffic: {self.traffic_sent} frames sent, {self.traffic_seen} seen by the"
            f" gateway ({self.traffic_sent / self.seconds:.0f}/s)",
            f"gateway RX: {self.rx_frames} frames, {self.rx_accounted} accounted for",
            f"gateway TX: {self.tx_frames} frames, {self.vehicle_received} received by the vehicle",
            f"RSS: {self.rss_start / 1e6:.1f} MB after warm-up, {self.rss_end / 1e6:.1f} MB at the"
            f" end ({growth:+.2f} MB)",
            f"worst TX cycle: {self.worst_tx_lateness_ms:.2f} ms late"
            f" ({self.worst_tx_lateness_ms / self.cycle_ms:.2f} periods of {self.cycle_ms:.0f} ms)",
            f"phases seen: {dict(self.phases)}; first stop: {self.first_stop or 'none'}",
            "RSS over time: " + ", ".join(f"{t:.0f} s {r / 1e6:.1f} MB" for t, r in self.rss_trend),
        ]


class _Traffic(threading.Thread):
    """Another node: ``fps`` frames/s of ids nobody maps, in batches on absolute deadlines."""

    def __init__(self, channel: str, fps: int) -> None:
        super().__init__(name="traffic", daemon=True)
        self.bus = LoopBus(channel)
        self.fps = fps
        self.sent = 0
        self.stop_event = threading.Event()

    def run(self) -> None:
        batch, period = max(1, self.fps // 200), 0.005
        deadline = time.monotonic()
        i = 0
        while not self.stop_event.is_set():
            for _ in range(batch):
                frame = can.Message(
                    arbitration_id=0x300 + i % 0x100,
                    is_extended_id=False,
                    data=i.to_bytes(8, "little"),
                )
                self.bus.send(frame)
                self.sent += 1
                i += 1
            # A virtual bus queues every other node's frames for us: read them, or they pile up.
            while self.bus.recv(0) is not None:
                pass
            deadline += period
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def close(self) -> None:
        self.stop_event.set()
        self.join()
        self.bus.shutdown()


async def soak(  # noqa: PLR0915 (one run, start to end)
    seconds: float, traffic_fps: int = 5000, command_hz: float = 100
) -> SoakResult:
    """Run the system under load for ``seconds`` and account for everything."""
    tx_frames = Counter[str]()

    def count(send: FrameSender) -> FrameSender:
        def counted(frame: can.Message) -> None:
            send(frame)
            tx_frames[f"0x{frame.arbitration_id:X}"] += 1

        return counted

    async with running(wrap_send=count) as rig:
        g = rig.gateway
        traffic = _Traffic(rig.channel, traffic_fps)
        phases = Counter[str]()
        rig.engage()
        sent = 2  # the engage: a mode change and a state command
        period = 1 / command_hz
        loop = asyncio.get_running_loop()
        start = loop.time()
        warm_until = start + min(10.0, seconds / 3)
        rss_start = None
        first_stop: dict[str, object] | None = None
        trend: list[tuple[float, int]] = []
        next_sample = start
        traffic.start()
        try:
            deadline = start
            while loop.time() - start < seconds:
                rig.client.send(drive(speed=8.0, accel=0.5))
                sent += 1
                rig.client.drain()  # a stack reads its reports (the inbox holds 10,000)
                phase = g.supervisor.phase
                phases[str(phase)] += 1
                if first_stop is None and str(phase) in ("stopping", "holding"):
                    first_stop = {
                        "at_s": round(loop.time() - start, 2),
                        "reason": str(g.supervisor.reason),
                        "critical": sorted(str(c) for c in g.supervisor.critical),
                        "stale": list(g.platform.stale_reports(g.clock())),
                        "counters": {
                            k: v
                            for k, v in g.platform.counters.items()
                            if k not in ("rx_ok", "unknown_id")
                        },
                    }
                now = loop.time()
                if rss_start is None and now >= warm_until:
                    rss_start = rss_bytes()
                if now >= next_sample:
                    trend.append((now - start, rss_bytes()))
                    next_sample += max(1.0, seconds / 20)
                deadline += period
                await asyncio.sleep(max(0.0, deadline - loop.time()))
        finally:
            traffic.close()
        rss_end = rss_bytes()
        await _until(rig, lambda: g.link.counts["datagrams"] >= sent)
        await _until(rig, lambda: g.platform.counters.get("unknown_id", 0) >= traffic.sent)
        await _until(rig, lambda: _vehicle_received(rig, tx_frames) >= sum(tx_frames.values()))
        result = _result(rig, seconds, sent, traffic.sent, tx_frames, phases)
        result.rss_trend = trend
        result.first_stop = first_stop
        result.rss_start = rss_start or rss_end
        result.rss_end = rss_end
    return result


async def _until(rig: Rig, condition: Callable[[], bool], timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while not condition() and time.monotonic() < end:
        await asyncio.sleep(0.05)


def _vehicle_received(rig: Rig, tx_frames: Counter[str]) -> int:
    """Command frames the vehicle decoded, of the ids the gateway sent."""
    mapping = rig.gateway.platform.mapping  # type: ignore[attr-defined]
    names = {f"0x{c.frame_id:X}": c.name for c in mapping.tx}
    return sum(rig.ecu.counts[names[i]] for i in tx_frames)


def _result(
    rig: Rig,
    seconds: float,
    sent: int,
    traffic_sent: int,
    tx_frames: Counter[str],
    phases: Counter[str],
) -> SoakResult:
    g = rig.gateway
    counts = g.platform.counters
    accounted = sum(
        counts.get(k, 0)
        for k in (
            "rx_ok",
            "wrong_length",
            "bad_checksum",
            "bad_counter",
            "unknown_id",
            "foreign_tx_id",
        )
    )
    accounted += g.bus_health.counts["error_frames"]
    vehicle = _vehicle_received(rig, tx_frames)
    lateness = max(g.tx_lateness_ns, default=0) / 1e6
    return SoakResult(
        seconds=seconds,
        commands_sent=sent,
        accepted=g.link.counts["accepted"],
        rejected=sum(n for k, n in g.link.counts.items() if k.startswith("rejected_")),
        traffic_sent=traffic_sent,
        traffic_seen=counts.get("unknown_id", 0),
        rx_frames=g.counts["rx_frames"],
        rx_accounted=accounted,
        tx_frames=sum(tx_frames.values()),
        vehicle_received=vehicle,
        rss_start=0,
        rss_end=0,
        worst_tx_lateness_ms=lateness,
        cycle_ms=g.config.node.cycle_time_ms,
        phases=phases,
        rss_trend=[],
        rejections={k: n for k, n in g.link.counts.items() if k.startswith("rejected_")},
        findings={k: n for k, n in g.counts.items() if k.startswith("implausible_")},
    )
