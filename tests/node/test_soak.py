"""A 30-second soak under load, in a process of its own (as the gateway runs: no coverage
tracing, no test runner in its memory). bench/soak.py runs the same for 10 minutes.

Timing is not asserted (the figures are in bench/ and README); what must hold on any machine
is: every datagram accounted for (accepted, or refused as too old when the machine cannot keep
up), no frame lost on the bus, every received frame accounted for, memory flat.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench" / "soak.py"


@pytest.mark.slow
def test_soak_accounts_for_every_frame_and_keeps_memory_flat() -> None:
    run = subprocess.run(
        [sys.executable, str(BENCH), "30", "--json"],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    print(run.stdout)
    assert run.returncode in (0, 1), run.stderr  # 1: a timing goal missed, not a failure here
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["commands_sent"] > 0
    assert result["accepted"] + result["rejected"] == result["commands_sent"]  # none lost
    assert set(result["rejections"]) <= {"rejected_old_data"}
    assert result["findings"] == {}  # the simulated vehicle obeys: no plausibility finding
    assert result["traffic_sent"] > 0
    assert result["traffic_seen"] == result["traffic_sent"]  # no frame lost on the bus
    assert result["rx_accounted"] == result["rx_frames"]
    assert result["vehicle_received"] == result["tx_frames"]
    assert result["rss_end"] - result["rss_start"] < 5_000_000
