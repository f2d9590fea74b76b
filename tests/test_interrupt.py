"""Ctrl-C, one rule for every subcommand: exit status 130 and a line saying what was done,
after the safe stop where there is one; never a traceback. SIGTERM (systemd's stop) is 0.

Real processes and real signals: each test waits for the process to be under way (a line it
prints), then signals it. No timing is asserted.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _start(*argv: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "vigateway", *argv],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def _lines(stream: object) -> Iterator[str]:
    yield from iter(stream.readline, "")  # type: ignore[attr-defined]


def _signal_after(
    process: subprocess.Popen[str], marker: str, sig: signal.Signals, *, stderr: bool = False
) -> tuple[int, str, str]:
    """Wait for ``marker`` in its output, send ``sig``; its status, stdout and stderr."""
    seen = []
    for line in _lines(process.stderr if stderr else process.stdout):
        seen.append(line)
        if marker in line:
            break
    else:
        process.kill()
        pytest.fail(f"{marker!r} never came: {''.join(seen)[-2000:]}")
    process.send_signal(sig)
    out, err = process.communicate(timeout=300)
    before = "".join(seen)
    return process.returncode, (out if stderr else before + out), (before + err if stderr else err)


def _until(lines: Iterator[str], marker: str) -> str:
    seen = []
    for line in lines:
        seen.append(line)
        if marker in line:
            return "".join(seen)
    pytest.fail(f"{marker!r} never came: {''.join(seen)[-2000:]}")


def test_ctrl_c_in_the_demo_stops_the_car_first() -> None:
    process = _start("demo")
    lines = _lines(process.stdout)
    out = _until(lines, "clamp reports in this stage")  # at 9.5 m/s
    process.send_signal(signal.SIGINT)
    out += _until(lines, "Ctrl-C: the stack stops; the gateway stops the car in order")
    process.send_signal(signal.SIGINT)  # a second one does not cut the stop short
    rest, err = process.communicate(timeout=300)
    out += rest
    assert process.returncode == 130, err
    assert "summary" not in out
    last = err.strip().splitlines()[-1]
    assert last.startswith("interrupted: stopped the car from "), err
    assert last.endswith(" m/s, then disengaged at standstill"), err
    assert "Traceback" not in err


def test_ctrl_c_in_run_is_130_and_sigterm_is_0() -> None:
    config = str(ROOT / "configs" / "sim.toml")
    status, _, err = _signal_after(_start("run", "--config", config), '"ready"', signal.SIGINT)
    assert status == 130, err
    assert err.strip().splitlines()[-1] == "interrupted: it was not engaged"
    status, _, err = _signal_after(_start("run", "--config", config), '"ready"', signal.SIGTERM)
    assert status == 0, err
    assert "interrupted" not in err


def test_ctrl_c_in_sim() -> None:
    config = str(ROOT / "configs" / "sim.toml")
    process = _start("sim", "--config", config, "-c", f"sim-{os.getpid()}")
    status, _, err = _signal_after(
        process, "simulated reference vehicle", signal.SIGINT, stderr=True
    )
    assert status == 130, err
    assert err.strip().splitlines()[-1] == "interrupted: the simulated vehicle left the bus"


def test_ctrl_c_in_send() -> None:
    # A silent "gateway": send is under way once its first datagram arrives.
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))
        port = str(silent.getsockname()[1])
        process = _start("send", "--port", port, "--timeout", "600", "--duration", "600")
        silent.settimeout(120)
        silent.recv(65536)
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("interrupted: stopped sending")
    assert "Traceback" not in err
