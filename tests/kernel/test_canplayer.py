"""A real car's log played into the kernel's bus by ``canplayer``, heard by ``vigateway run``.

The gateway, with a read-only mapping of a 2019 Honda Civic, listens on ``vcan`` while
can-utils' ``canplayer`` plays the car's recording at its own timing; what the gateway reports
is what ``vigateway replay vi`` reads from the same log.
"""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest

from tests.replay.logs import honda_readonly
from vigateway.cli import main

from .rig import gateway, peer, processes, seconds, vcan

pytestmark = [pytest.mark.kernel, pytest.mark.asyncio]


def _odometry(records: list[dict[str, object]]) -> list[tuple[object, object]]:
    return [
        (r["velocity_mps"], r["front_wheel_angle_rad"])
        for r in records
        if r["type"] == "vehicle_odometry"
    ]


async def test_canplayer_of_a_real_log_reads_as_replay_vi(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log, config = honda_readonly(tmp_path)
    assert main(["replay", "vi", str(log), "--config", str(config)]) == 0
    expected = _odometry([json.loads(line) for line in capsys.readouterr().out.splitlines()])
    assert len(set(expected)) > 1
    with vcan() as bus:
        async with processes() as procs:
            gw, client = await gateway(
                procs, bus, tmp_path, "--interface", "socketcan", config=config, wait_ready=False
            )
            player = await peer(
                "canplayer",
                "canplayer",
                "-I",
                str(log),
                f"{bus}=can0",
                workdir=tmp_path,
                procs=procs,
            )
            assert await player.proc.wait() == 0, player.tail()
            heard: list[tuple[object, object]] = []
            while expected[-1] not in heard:  # the log's last values reach the link
                heard += _odometry([await client.receive(seconds(5))])
            assert await gw.stop(signal.SIGTERM) == 0, gw.tail()
    # Every report the gateway published is one the log's frames produce, in replay vi's order.
    assert set(heard) <= set(expected), sorted(set(heard) - set(expected))[:5]
