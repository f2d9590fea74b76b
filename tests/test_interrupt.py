"""Ctrl-C, one rule for every subcommand: exit status 130 and a line saying what was done,
after the safe stop where there is one; never a traceback. SIGTERM (systemd's stop) is 0;
in replay decode, which would leave unfinished work behind, it unwinds as Ctrl-C does: 143.

Real processes and real signals: each test waits for the process to be under way (a line it
prints), then signals it. No timing is asserted.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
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


def _silent_after_400_000_lines(path: Path) -> int:
    """A FIFO log whose writer goes silent after 400,000 lines (a task's output begun): its
    task cannot end by itself. The writer's descriptor, for the test to close."""
    os.mkfifo(path)
    writer = os.open(path, os.O_RDWR)
    lines = b"".join(b"(%d.000000) vcan0 200#%016X\n" % (1733000000 + k, k) for k in range(400_000))
    threading.Thread(target=os.write, args=(writer, lines), daemon=True).start()
    return writer


@pytest.mark.parametrize("kind", ["jsonl", "parquet"])
@pytest.mark.parametrize(
    ("sig", "group", "status", "said"),
    [
        (signal.SIGINT, True, 130, "interrupted"),  # Ctrl-C: the whole process group
        (signal.SIGTERM, False, 143, "terminated"),  # kill, timeout: the main process only
    ],
)
def test_a_stopped_decode_in_processes_leaves_no_part_and_no_worker(
    tmp_path: Path, kind: str, sig: signal.Signals, group: bool, status: int, said: str
) -> None:
    from tests.replay.logs import vehicle_log  # noqa: PLC0415

    first, silent = tmp_path / "first.log", tmp_path / "silent.log"
    vehicle_log(first, 0.5)
    writer = _silent_after_400_000_lines(silent)
    out = tmp_path / ("out.jsonl" if kind == "jsonl" else "out")
    begun = "message=*/part-00001.parquet" if kind == "parquet" else ".vigateway-*/part-00001.*"
    dbc = str(ROOT / "dbc" / "vigateway_dbw.dbc")
    argv = ["replay", "decode", str(first), str(silent), "--dbc", dbc, "--no-progress"]
    try:
        process = subprocess.Popen(
            [sys.executable, "-m", "vigateway", *argv, "--jobs", "2", "--out", str(out)],
            cwd=ROOT,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        _until(_lines(process.stderr), f"{first}: ")  # the first log is decoded
        deadline = time.monotonic() + 300
        while not list((out if kind == "parquet" else tmp_path).glob(begun)):
            assert time.monotonic() < deadline, "the silent log's output never began"
            time.sleep(0.05)
        if group:
            os.killpg(process.pid, sig)
        else:
            process.send_signal(sig)
        _, err = process.communicate(timeout=300)
    finally:
        os.close(writer)
    assert process.returncode == status, err
    assert err.strip().splitlines()[-1].startswith(f"{said}: stopped decoding"), err
    assert "Traceback" not in err
    with pytest.raises(ProcessLookupError):
        os.killpg(process.pid, 0)  # no worker is left
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".vigateway")]
    alone = tmp_path / ("alone.jsonl" if kind == "jsonl" else "alone")
    whole = [sys.executable, "-m", "vigateway", *argv[:3], *argv[4:], "--out", str(alone)]
    subprocess.run(whole, cwd=ROOT, check=True, capture_output=True)  # the first log alone
    if kind == "jsonl":
        assert out.read_bytes() == alone.read_bytes()  # the finished log's rows, nothing else
    else:
        parts = sorted(p.name for p in out.glob("message=*/*.parquet"))
        assert parts
        assert set(parts) == {"part-00000.parquet"}  # the silent log's parts are removed


def test_replay_decode_puts_the_sigterm_handler_back(tmp_path: Path) -> None:
    from tests.replay.logs import vehicle_log  # noqa: PLC0415
    from vigateway.cli import main  # noqa: PLC0415

    log = tmp_path / "a.log"
    vehicle_log(log, 0.2)
    before = signal.getsignal(signal.SIGTERM)
    dbc = str(ROOT / "dbc" / "vigateway_dbw.dbc")
    out = tmp_path / "out.jsonl"
    assert main(["replay", "decode", str(log), "--dbc", dbc, "--out", str(out)]) == 0
    assert signal.getsignal(signal.SIGTERM) is before  # a caller's handler is its own again


def test_workers_end_with_a_parent_that_was_killed(tmp_path: Path) -> None:
    # SIGKILL leaves the parent no say: its workers, blocked on a FIFO log, used to wait forever.
    from tests.replay.logs import vehicle_log  # noqa: PLC0415

    first, silent = tmp_path / "first.log", tmp_path / "silent.log"
    vehicle_log(first, 0.5)
    writer = _silent_after_400_000_lines(silent)
    out = tmp_path / "out"
    dbc = str(ROOT / "dbc" / "vigateway_dbw.dbc")
    argv = ["replay", "decode", str(first), str(silent), "--dbc", dbc, "--no-progress"]
    process = subprocess.Popen(
        [sys.executable, "-m", "vigateway", *argv, "--jobs", "2", "--out", str(out)],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        _until(_lines(process.stderr), f"{first}: ")  # the first log is decoded
        deadline = time.monotonic() + 300
        while not list(out.glob("message=*/part-00001.parquet")):
            assert time.monotonic() < deadline, "the silent log's output never began"
            time.sleep(0.05)
        workers = psutil.Process(process.pid).children()
        assert workers
        process.kill()
        process.wait(timeout=60)
        _, alive = psutil.wait_procs(workers, timeout=30)
        assert not alive, [p.pid for p in alive]
    finally:
        os.close(writer)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.communicate(timeout=60)  # and its stderr pipe closed
