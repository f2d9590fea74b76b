"""Soak on the kernel's bus against python-can's virtual bus, in the same run, as processes.

    python -m tests.kernel.vm --run .venv/bin/python bench/soak_vcan.py [SECONDS]  # in a VM
    .venv/bin/python bench/soak_vcan.py [SECONDS [BUS...]]  # where vcan can be made (root)

Three runs of SECONDS (default 120) each, the stack in this process sending Ackermann commands
at 100 Hz over the UDP link after one engage, as ``bench/soak.py`` does:

- ``virtual``: ``vigateway run --config configs/sim.toml``, the gateway and the simulated
  vehicle in one process on python-can's virtual bus (a receive thread per bus);
- ``vcan``: ``vigateway run`` and ``vigateway sim`` as two processes on a ``vcan`` interface
  with ``configs/vcan0.toml``;
- ``vcan+flood``: the same, with ``cangen`` sending an id nobody maps (1,000 frames/s, 50
  under emulation).

For each: every status the gateway published counted by phase, the stops (entries into
``stopping``) and the first one's reason, and the gateway's own figures from its summary lines
(link -> CAN latency p50 and p99, commands accepted). Under emulation the absolute times mean
little: compare the rows.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import statistics
import sys
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.kernel.rig import (  # the kernel tier's machinery, from the source tree
    ROOT,
    SLOW,
    VCAN0,
    drive,
    engage,
    gateway,
    peer,
    processes,
    unavailable,
    vcan,
    vehicle,
)

SIM = ROOT / "configs" / "sim.toml"


async def _run(kind: str, seconds: float, workdir: Path) -> dict[str, Any]:
    with contextlib.ExitStack() as stack:
        async with processes() as procs:
            if kind == "virtual":
                gw, client = await gateway(procs, f"soak-{kind}", workdir, config=SIM)
            else:
                bus = stack.enter_context(vcan())
                await vehicle(procs, bus, workdir, config=VCAN0)  # its deadlines as they are
                gw, client = await gateway(procs, bus, workdir, config=VCAN0)
                if kind == "vcan+flood":
                    gap = str(max(1, round(SLOW)))
                    await peer(
                        "cangen",
                        "cangen",
                        bus,
                        "-I",
                        "3FF",
                        "-L",
                        "8",
                        "-g",
                        gap,
                        workdir=workdir,
                        procs=procs,
                    )
            engage(client)
            phases: Counter[str] = Counter()
            stops: list[str] = []
            loop = asyncio.get_running_loop()
            start = deadline = loop.time()
            sent = 0
            last_phase = "waiting"
            while loop.time() - start < seconds:
                client.send(drive(speed=8.0, accel=0.5))
                sent += 1
                for m in client.drain():
                    if m["type"] != "status":
                        continue
                    phases[m["phase"]] += 1
                    stopped = ("stopping", "holding")
                    if m["phase"] in stopped and last_phase not in stopped:
                        why = ", ".join([m["reason"], *m["critical"], *m["stale_reports"]])
                        stops.append(f"{why} at {loop.time() - start:.1f} s")
                    last_phase = m["phase"]
                deadline += 0.01
                await asyncio.sleep(max(0.0, deadline - loop.time()))
            await gw.stop(signal.SIGTERM)
    summaries = [e for e in gw.events if e.get("event") == "summary"]
    p50 = [e["latency_p50_us"] for e in summaries if e.get("latency_p50_us") is not None]
    p99 = [e["latency_p99_us"] for e in summaries if e.get("latency_p99_us") is not None]
    return {
        "bus": kind,
        "seconds": seconds,
        "commands_sent": sent,
        "accepted": summaries[-1].get("accepted", 0) if summaries else 0,  # a running total
        "phases": dict(phases),
        "stops": stops,
        "latency_p50_ms": round(statistics.median(p50) / 1000, 1) if p50 else None,
        "latency_p99_ms": round(max(p99) / 1000, 1) if p99 else None,
    }


KINDS = ("virtual", "vcan", "vcan+flood")


async def _main(seconds: float, kinds: list[str]) -> None:
    with tempfile.TemporaryDirectory(prefix="vigateway-soak-") as tmp:
        for kind in kinds:
            workdir = Path(tmp) / kind.replace("+", "-")
            workdir.mkdir()
            r = await _run(kind, seconds, workdir)
            print(
                f"{r['bus']:<11} {seconds:.0f} s: {len(r['stops'])} stops"
                f" ({', '.join(r['stops']) or 'none'}); statuses {r['phases']};"
                f" link->CAN p50 {r['latency_p50_ms']} ms, worst 10-s p99 {r['latency_p99_ms']} ms;"
                f" commands {r['commands_sent']} sent, {r['accepted']} accepted",
                flush=True,
            )


def main() -> int:
    """Run the three soaks and print one line each."""
    why = unavailable()
    if why is not None:
        print(
            f"error: {why}; run it in the VM: python -m tests.kernel.vm --run "
            ".venv/bin/python bench/soak_vcan.py",
            file=sys.stderr,
        )
        return 2
    kinds = [k for k in sys.argv[2:] if k in KINDS] or list(KINDS)
    asyncio.run(_main(float(sys.argv[1]) if len(sys.argv) > 1 else 120.0, kinds))
    return 0


if __name__ == "__main__":
    sys.exit(main())
