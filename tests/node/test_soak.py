"""A 30-second soak under load (bench/soak.py runs it for 10 minutes, with the figures)."""

from __future__ import annotations

import pytest

from .soak import soak


@pytest.mark.asyncio
async def test_soak_accounts_for_every_frame_and_keeps_memory_flat() -> None:
    result = await soak(30.0, traffic_fps=5000, command_hz=100)
    print("\n".join(result.lines()))
    assert result.commands_sent > 0
    assert result.accepted == result.commands_sent  # no frame lost on the link
    assert result.rejected == 0
    assert result.traffic_seen == result.traffic_sent  # no frame lost on the bus
    assert result.traffic_sent > 0
    assert result.rx_accounted == result.rx_frames
    assert result.vehicle_received == result.tx_frames
    assert result.rss_end - result.rss_start < 5_000_000
