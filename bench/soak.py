"""Soak: the gateway, the simulated vehicle and 5,000 frames/s of other traffic, for 10 minutes.

    .venv/bin/python bench/soak.py [SECONDS] [--json]

Commands at 100 Hz; afterwards every counter is checked against the others (tests/node/soak.py)
and the figures printed: RSS growth after a warm-up (goal: under 5 MB), the worst TX cycle
(goal: no cycle later than twice its period), frames lost on the link and on the bus (goal: 0).
CI runs the same for 30 s (tests/node/test_soak.py).
"""

from __future__ import annotations

import asyncio
import json
import logging
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.node.soak import soak  # the tests' machinery, from the source tree
from vigateway import log


def main() -> int:
    """Run the soak and print its figures; exit 1 if a goal is missed."""
    args = [a for a in sys.argv[1:] if a != "--json"]
    seconds = float(args[0]) if args else 600.0
    log.configure(level=logging.ERROR)
    result = asyncio.run(soak(seconds))
    print("\n".join(result.lines()))
    goals = {
        "no command lost on the link": result.accepted == result.commands_sent,
        "no frame lost on the bus": result.traffic_seen == result.traffic_sent
        and result.vehicle_received == result.tx_frames,
        "every received frame accounted for": result.rx_accounted == result.rx_frames,
        "RSS growth under 5 MB": result.rss_end - result.rss_start < 5_000_000,
        "no TX cycle later than twice its period": result.worst_tx_lateness_ms
        < 2 * result.cycle_ms,
        "never stopped (no spurious critical or stale)": not (
            result.phases.get("stopping") or result.phases.get("holding")
        ),
    }
    for goal, met in goals.items():
        print(f"{'met' if met else 'NOT MET'}: {goal}")
    if "--json" in sys.argv:
        print(json.dumps(result.as_dict()))  # the last line
    return 0 if all(goals.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
