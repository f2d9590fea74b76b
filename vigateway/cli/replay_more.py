"""``vigateway replay play | vi | gateway`` (``decode`` is in :mod:`vigateway.cli.replay`)."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import math
import sys
import time
import uuid
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

import can
import msgspec

from vigateway.bus import BusSettings, ManagedBus, open_bus
from vigateway.config import Config, load_config
from vigateway.errors import BusError, ConfigError, OutputError
from vigateway.messages import VehicleOdometry, VehicleStateReport
from vigateway.replay.frames import FrameBatch

_FINE_S = 0.002  # the last bit before a deadline is spun, not slept (sleep wakes late)


def add_subparsers(
    sub: argparse._SubParsersAction[argparse.ArgumentParser],
    common: Callable[[argparse.ArgumentParser], None],
) -> None:
    """Register ``play``, ``vi`` and ``gateway``."""
    play = sub.add_parser("play", help="play a log onto a bus at its recorded timing")
    play.add_argument("logs", nargs="+", metavar="LOG")
    play.add_argument("-i", "--interface", default="socketcan", help="python-can interface")
    play.add_argument("-c", "--channel", default="vcan0", help="bus channel (default vcan0)")
    play.add_argument("--speed", type=float, default=1.0, help="faster (2) or slower (0.5)")
    play.add_argument("--loop", type=int, default=1, metavar="N", help="play N times (0: forever)")
    play.add_argument("--skip", type=float, default=0.0, metavar="S", help="skip the first S s")
    play.add_argument("--start", type=float, metavar="T", help="from log time T")
    play.add_argument("--stop", type=float, metavar="T", help="until log time T")
    common(play)
    play.set_defaults(func=_play)

    vi = sub.add_parser("vi", help="a log through a vehicle mapping: the vehicle-interface view")
    vi.add_argument("logs", nargs="+", metavar="LOG")
    vi.add_argument("--config", required=True, metavar="FILE")
    vi.add_argument("--dbc", metavar="PATH", help="use this DBC instead of the mapping's")
    vi.add_argument("--out", metavar="OUT", help="JSONL file, or a directory for Parquet")
    vi.add_argument("--format", choices=("jsonl", "parquet"), default=None)
    common(vi)
    vi.set_defaults(func=_vi)

    gw = sub.add_parser("gateway", help="the gateway against the vehicle side of a log")
    gw.add_argument("logs", nargs="+", metavar="LOG")
    gw.add_argument("--config", required=True, metavar="FILE")
    gw.add_argument("--dbc", metavar="PATH", help="use this DBC instead of the mapping's")
    gw.add_argument("--speed", type=float, default=1.0)
    gw.add_argument("--out", metavar="JSONL", help="what the gateway reported (default: stdout)")
    common(gw)
    gw.set_defaults(func=_gateway)


# --- play --------------------------------------------------------------------------------------


@dataclasses.dataclass
class PlayStats:
    """How a playback went: frames sent, and how late each was against its recorded time."""

    sent: int = 0
    skipped: int = 0
    lateness_s: list[float] = dataclasses.field(default_factory=list)

    def line(self) -> str:
        """A summary."""
        late = sorted(self.lateness_s)
        if not late:
            return f"{self.sent} frames sent"
        p50 = late[len(late) // 2] * 1e3
        p99 = late[min(len(late) - 1, int(len(late) * 0.99))] * 1e3
        return (
            f"{self.sent} frames sent, {self.skipped} skipped (error frames, out of range);"
            f" lateness p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {late[-1] * 1e3:.3f} ms"
        )


def frames_of(batches: Iterator[FrameBatch]) -> Iterator[tuple[float, can.Message | None]]:
    """Each frame of the batches as (log time, python-can message; None for an error frame)."""
    for b in batches:
        t = b.t.tolist()
        ids = b.arbitration_id.tolist()
        ext = b.is_extended.tolist()
        remote = b.is_remote.tolist()
        error = b.is_error.tolist()
        fd = b.is_fd.tolist()
        length = b.length.tolist()
        for i in range(len(b)):
            if error[i]:
                yield t[i], None
                continue
            yield (
                t[i],
                can.Message(
                    timestamp=t[i],
                    arbitration_id=ids[i],
                    is_extended_id=ext[i],
                    is_remote_frame=remote[i],
                    is_fd=fd[i],
                    dlc=length[i] if remote[i] else None,
                    data=b.data[i, : length[i]].tobytes() if not remote[i] else None,
                ),
            )


def play(  # noqa: PLR0913 (the playback's options, by keyword)
    frames: Callable[[], Iterator[tuple[float, can.Message | None]]],
    send: Callable[[can.Message], None],
    *,
    speed: float = 1.0,
    loops: int = 1,
    skip_s: float = 0.0,
    start: float | None = None,
    stop: float | None = None,
    clock: Callable[[], float] = time.monotonic,
    wait_until: Callable[[float], None] | None = None,
) -> PlayStats:
    """Send the frames at their recorded times (scaled by ``speed``), on absolute deadlines.

    Each frame's deadline is the playback's start plus its offset in the log, so a late frame
    does not delay the next (no drift, unlike a sleep per frame).
    """
    if not speed > 0:
        raise ConfigError(f"--speed must be > 0, got {speed}")
    stats = PlayStats()
    begin: float | None = None
    loop = 0
    offset = 0.0
    while loops == 0 or loop < loops:
        first: float | None = None
        last = 0.0
        for t, message in frames():
            if first is None:
                first = t
            rel = t - first
            if rel < skip_s or (start is not None and t < start) or (stop is not None and t > stop):
                stats.skipped += 1
                continue
            if message is None:
                stats.skipped += 1
                continue
            if begin is None:
                begin = clock()  # from the first frame in hand: reading it is not lateness
            deadline = begin + offset + (rel - skip_s) / speed
            (wait_until or _sleep_until)(deadline)
            send(message)
            stats.sent += 1
            stats.lateness_s.append(clock() - deadline)
            last = rel
        if first is None:
            break
        offset += (last - skip_s) / speed
        loop += 1
    return stats


def _sleep_until(deadline: float) -> None:
    """Sleep to just before ``deadline``, then spin (a sleep alone wakes up to a tick late)."""
    left = deadline - time.monotonic()
    if left > _FINE_S:
        time.sleep(left - _FINE_S)
    while time.monotonic() < deadline:
        pass


def _play(args: argparse.Namespace) -> int:
    from vigateway.cli.replay import Frames  # noqa: PLC0415

    bus = open_bus(BusSettings(interface=args.interface, channel=args.channel))
    try:

        def send(message: can.Message) -> None:
            try:
                bus.send(message, timeout=0.1)
            except (can.CanError, OSError) as err:
                raise BusError(f"send of 0x{message.arbitration_id:X} failed: {err}") from err

        def frames() -> Iterator[tuple[float, can.Message | None]]:
            return frames_of(iter(Frames(args.logs, strict=args.strict, progress=False)))

        stats = play(
            frames,
            send,
            speed=args.speed,
            loops=args.loop,
            skip_s=args.skip,
            start=args.start,
            stop=args.stop,
        )
    finally:
        bus.shutdown()
    print(stats.line(), file=sys.stderr)
    return 0


# --- vi ----------------------------------------------------------------------------------------


def vi_records(
    config: Config, batches: Iterator[FrameBatch], dbc: str | None = None
) -> Iterator[dict[str, Any]]:
    """The vehicle-interface timeline of a log, as records in log order.

    Each report the platform makes of the frames (``vehicle_odometry``, ``vehicle_state_report``,
    ``platform_report``), each frame it rejects (``rejected``: wrong length, checksum or counter,
    an id of ours from another node), each change of the stale reports (``stale``) and each
    reports-side finding of the safety core (``safety_report``: high-frequency velocity or steering
    reports, state changes the vehicle never makes, ...).
    """
    from vigateway.platforms.factory import build_platform, no_bus  # noqa: PLC0415
    from vigateway.safety import SafetyStateMachine  # noqa: PLC0415

    platform = build_platform(config, no_bus, dbc)
    sm = SafetyStateMachine(config.safety.state_machine)
    seen: dict[str, int] = {}
    stale: tuple[str, ...] = ()
    last_check = -math.inf
    rejections = ("wrong_length", "bad_checksum", "bad_counter", "foreign_tx_id")
    for b in batches:
        t_list = b.t.tolist()
        for i, (t, message) in enumerate(frames_of(iter([b]))):
            if message is None:
                continue
            now_ns = round(t * 1e9)
            # Stale as of this frame's time, before it counts: a silence shows at its end.
            if t - last_check >= 0.05:
                last_check = t
                now_stale = platform.stale_reports(now_ns)
                if now_stale != stale:
                    stale = now_stale
                    yield {"t": t, "type": "stale", "reports": list(stale)}
            before = {k: platform.counters.get(k, 0) for k in rejections}
            platform.update(message, now_ns)
            for k in rejections:
                if platform.counters.get(k, 0) > before[k]:
                    yield {
                        "t": t_list[i],
                        "type": "rejected",
                        "id": message.arbitration_id,
                        "reason": k,
                    }
            for kind, report in (
                ("vehicle_odometry", platform.odometry),
                ("vehicle_state_report", platform.state_report),
                ("platform_report", platform.extras),
            ):
                if report is not None and seen.get(kind) != report.received_ns:
                    seen[kind] = report.received_ns
                    yield {"t": t, "type": kind, **msgspec.to_builtins(report.value)}
                    value = report.value
                    if isinstance(value, VehicleOdometry):
                        sm.update(value, None)
                    elif isinstance(value, VehicleStateReport):
                        sm.update(None, value)
                    for f in sm.findings():
                        yield {
                            "t": t,
                            "type": "safety_report",
                            "report": str(f.report),
                            "field": f.field,
                            "requested": _plain(f.requested),
                            "applied": _plain(f.applied),
                        }


def _plain(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value if isinstance(value, int | float | str | bool) or value is None else str(value)


def _vi(args: argparse.Namespace) -> int:
    from vigateway.cli.replay import Frames, check_not_an_input  # noqa: PLC0415

    config = load_config(args.config)
    out = Path(args.out) if args.out else None
    check_not_an_input(out, args.logs)
    kind = args.format or ("parquet" if out is not None and not out.suffix else "jsonl")
    frames = Frames(args.logs, strict=args.strict, progress=not args.no_progress)
    counts: Counter[str] = Counter()
    sink = _RecordSink(kind, out)
    try:
        for record in vi_records(config, iter(frames), args.dbc):
            counts[str(record["type"])] += 1
            sink.write(record)
    finally:
        sink.close()
    summary = ", ".join(f"{n} {k}" for k, n in sorted(counts.items())) or "no reports"
    print(f"{summary}; {frames.bad} malformed lines skipped", file=sys.stderr)
    return 0


class _RecordSink:
    """Records as JSON lines, or one Parquet table per record type under a directory."""

    def __init__(self, kind: str, out: Path | None) -> None:
        self.kind = kind
        self.out = out
        self._pending: dict[str, list[dict[str, Any]]] = {}
        self._writers: dict[str, Any] = {}
        self._encoder = msgspec.json.Encoder()
        if kind == "jsonl":
            try:
                self._file: BinaryIO = open(out, "wb") if out else sys.stdout.buffer  # noqa: SIM115
            except OSError as err:
                raise OutputError(f"{out}: cannot write: {err.strerror or err}") from err
        elif out is None:
            raise OutputError("--format parquet writes a directory: give --out DIR")
        else:
            out.mkdir(parents=True, exist_ok=True)

    def write(self, record: dict[str, Any]) -> None:
        if self.kind == "jsonl":
            self._file.write(self._encoder.encode(record) + b"\n")
            return
        flat = _flatten(record)
        pending = self._pending.setdefault(str(record["type"]), [])
        pending.append(flat)
        if len(pending) >= 50_000:
            self._flush(str(record["type"]))

    def _flush(self, kind: str) -> None:
        import pyarrow as pa  # noqa: PLC0415
        import pyarrow.parquet as pq  # noqa: PLC0415

        rows = self._pending.pop(kind, [])
        if not rows:
            return
        table = pa.Table.from_pylist(rows)
        writer = self._writers.get(kind)
        if writer is None:
            assert self.out is not None  # noqa: S101 (parquet has a directory)
            writer = self._writers[kind] = pq.ParquetWriter(
                self.out / f"{kind}.parquet", table.schema
            )
        writer.write_table(table.cast(writer.schema))

    def close(self) -> None:
        if self.kind == "jsonl":
            self._file.flush()
            if self.out:
                self._file.close()
            return
        for kind in list(self._pending):
            self._flush(kind)
        for writer in self._writers.values():
            writer.close()


def _flatten(record: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in record.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        elif isinstance(v, list):
            out[f"{prefix}{k}"] = ",".join(map(str, v))
        else:
            out[f"{prefix}{k}"] = v
    return out


# --- gateway -----------------------------------------------------------------------------------


def _gateway(args: argparse.Namespace) -> int:
    from vigateway import log  # noqa: PLC0415

    config = load_config(args.config)
    log.configure(level=logging.WARNING, stderr=True)  # stdout may carry the reports
    return asyncio.run(run_against_log(config, args))


async def run_against_log(config: Config, args: argparse.Namespace) -> int:  # noqa: PLR0915
    """The gateway on a virtual bus; the log's vehicle side played onto it; its reports out."""
    from vigateway.cli.replay import Frames, check_not_an_input  # noqa: PLC0415
    from vigateway.link.client import GatewayClient  # noqa: PLC0415
    from vigateway.node.gateway import Gateway  # noqa: PLC0415
    from vigateway.platforms.factory import build_platform  # noqa: PLC0415

    check_not_an_input(Path(args.out) if args.out else None, args.logs)
    channel = f"replay-{uuid.uuid4().hex[:12]}"
    link = msgspec.structs.replace(config.link, udp_port=0, unix_path=None)
    config = dataclasses.replace(config, link=link)
    bus = ManagedBus(lambda: can.Bus(interface="virtual", channel=channel))
    platform = build_platform(config, bus, args.dbc)
    ours = {(c.frame_id, c.is_extended) for c in getattr(platform, "mapping").tx}  # noqa: B009
    gateway = Gateway(config, bus, platform)
    shutdown = asyncio.Event()
    task = asyncio.create_task(gateway.run(shutdown))
    vehicle = can.Bus(interface="virtual", channel=channel)
    out_file: BinaryIO = open(args.out, "wb") if args.out else sys.stdout.buffer  # noqa: SIM115
    counts: Counter[str] = Counter()
    try:
        while gateway.link.udp_address is None:
            if task.done():
                task.result()
            await asyncio.sleep(0.01)
        client = await GatewayClient.connect(*gateway.link.udp_address)
        await client.subscribe()
        frames = Frames(args.logs, strict=args.strict, progress=False)
        vehicle_side = (
            (t, m)
            for t, m in frames_of(iter(frames))
            if m is None or (m.arbitration_id, m.is_extended_id) not in ours
        )
        loop = asyncio.get_running_loop()

        def drain() -> None:
            for message in client.drain():
                counts[str(message.get("type"))] += 1
                out_file.write(msgspec.json.encode(message) + b"\n")

        # The vehicle side in a thread (its timing), the gateway on this loop.
        def send(message: can.Message) -> None:
            vehicle.send(message)

        stats = await loop.run_in_executor(
            None, lambda: play(lambda: vehicle_side, send, speed=args.speed)
        )
        drain()
        status = gateway.status()
        shutdown.set()
        await task
        drain()
        client.close()
    finally:
        if not task.done():
            shutdown.set()
            await task
        vehicle.shutdown()
        bus.shutdown()
        if args.out:
            out_file.close()
    summary = ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
    print(f"vehicle side: {stats.line()}", file=sys.stderr)
    print(f"gateway reported: {summary}", file=sys.stderr)
    print(
        f"gateway at the end: phase {status['phase']}, critical {status['critical']},"
        f" stale {status['stale_reports']}",
        file=sys.stderr,
    )
    return 0
