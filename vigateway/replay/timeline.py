"""The vehicle-interface timeline of a log (``replay vi``) and its record sink (JSONL, Parquet)."""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

import msgspec

from vigateway.config import Config
from vigateway.errors import OutputError
from vigateway.messages import VehicleOdometry, VehicleStateReport
from vigateway.replay.columns import FrameBatch
from vigateway.replay.player import frames_of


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


class RecordSink:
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

    def _failed(self, err: OSError) -> OutputError:
        """A write that failed (a full disk, /dev/full, a closed pipe), as one line."""
        name = self.out if self.out is not None else "stdout"
        return OutputError(f"{name}: cannot write: {err.strerror or err}")

    def write(self, record: dict[str, Any]) -> None:
        """Write one record (buffered per type for Parquet)."""
        if self.kind == "jsonl":
            try:
                self._file.write(self._encoder.encode(record) + b"\n")
            except OSError as err:
                raise self._failed(err) from err
            return
        flat = _flatten(record)
        pending = self._pending.setdefault(str(record["type"]), [])
        pending.append(flat)
        if len(pending) >= 50_000:
            try:
                self._flush(str(record["type"]))
            except OSError as err:
                raise self._failed(err) from err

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
        """Flush and close everything written; a failure is an OutputError, after closing."""
        try:
            if self.kind == "jsonl":
                try:
                    self._file.flush()
                finally:
                    if self.out:
                        self._file.close()
                return
            for kind in list(self._pending):
                self._flush(kind)
        except OSError as err:
            raise self._failed(err) from err
        finally:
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
