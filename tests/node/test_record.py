"""The recorder: both directions as candump -L, rotating by size or age, never a full disk.

The rotated files are read back with the replay's own reader: the set holds every frame once,
in order. A write that fails (a file-size limit, as a full disk would) ends the recording with
one line; in the gateway process the TX cycle runs on.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import can
import pytest

from vigateway.node.record import Recorder, numbered
from vigateway.replay.log_set import Frames

ROOT = Path(__file__).resolve().parents[2]


def _frames(n: int) -> list[can.Message]:
    return [
        can.Message(arbitration_id=0x100 + i % 7, data=i.to_bytes(4, "big") + b"\x00" * 4)
        for i in range(n)
    ]


def _read(paths: list[str]) -> list[tuple[int, bytes]]:
    out = []
    for batch in Frames(paths, strict=True, progress=False):
        for k in range(len(batch)):
            data = bytes(batch.data[k][: int(batch.length[k])])
            out.append((int(batch.arbitration_id[k]), data))
    return out


def test_names_are_numbered_before_the_suffixes() -> None:
    assert numbered("/x/drive.log", 0) == "/x/drive.000.log"
    assert numbered("/x/drive.log.gz", 12) == "/x/drive.012.log.gz"
    assert numbered("/x/drive", 3) == "/x/drive.003"


def test_one_file_without_rotation(tmp_path: Path) -> None:
    path = str(tmp_path / "drive.log")
    recorder = Recorder(path, "vcan0")
    for frame in _frames(50):
        recorder.on_message_received(frame)
    recorder.stop()
    assert recorder.files == [path]
    assert len(_read([path])) == 50


def test_rotation_by_size_keeps_every_frame_once_in_order(tmp_path: Path) -> None:
    recorder = Recorder(str(tmp_path / "drive.log"), "vcan0", max_bytes=4000)
    sent = _frames(1000)
    for frame in sent:
        recorder.on_message_received(frame)
    recorder.stop()
    assert len(recorder.files) > 5
    assert recorder.files == sorted(recorder.files)  # in order by name
    assert sorted(p.name for p in tmp_path.iterdir()) == [Path(f).name for f in recorder.files]
    for name in recorder.files[:-1]:
        size = Path(name).stat().st_size
        assert 4000 <= size < 4000 + 100  # rotated at the first frame past the size
    assert _read(recorder.files) == [(f.arbitration_id, bytes(f.data)) for f in sent]
    assert recorder.frames == 1000


def test_rotation_by_age(tmp_path: Path) -> None:
    now = [0.0]
    recorder = Recorder(str(tmp_path / "d.log"), "vcan0", max_seconds=10, clock=lambda: now[0])
    for i, frame in enumerate(_frames(100)):
        now[0] = i * 0.5  # 50 s of frames: a file every 10 s
        recorder.on_message_received(frame)
    recorder.stop()
    assert len(recorder.files) == 5
    assert len(_read(recorder.files)) == 100


def test_a_failed_write_ends_the_recording_with_one_line(tmp_path: Path) -> None:
    """A file-size limit (RLIMIT_FSIZE) in a process of its own: the write fails, said once."""
    script = textwrap.dedent(
        f"""
        import resource, signal, can
        from vigateway.node.record import Recorder
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))
        r = Recorder({str(tmp_path / "full.log")!r}, "vcan0")
        for i in range(20000):
            r.on_message_received(can.Message(arbitration_id=0x100, data=bytes(8)))
        r.stop()
        print("frames", r.frames, "failed", bool(r.failed))
        """
    )
    run = subprocess.run(
        [sys.executable, "-B", "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=60,
        check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    [result] = [line for line in run.stdout.splitlines() if line.startswith("frames")]
    assert result.endswith("failed True")
    frames = int(result.split()[1])
    assert 0 < frames < 20000
    lines = (run.stdout + run.stderr).count("recording_stopped")
    assert lines == 1, run.stdout + run.stderr
    assert "File too large" in run.stdout + run.stderr


@pytest.mark.slow
def test_the_gateway_drives_on_when_the_recording_fails(tmp_path: Path) -> None:
    """``vigateway run --record`` with the simulated vehicle, under a 64 kB file-size limit."""
    config = tmp_path / "sim.toml"
    config.write_text(
        '[platform]\nname = "reference"\n[sim]\nenabled = true\n[link]\nudp_port = 0\n'
    )
    record = tmp_path / "drive.log"

    def limited() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (65536, 65536))

    proc = subprocess.Popen(
        [sys.executable, "-m", "vigateway", "run", "--config", str(config), "--record",
         str(record)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env=os.environ | {"PYTHONDONTWRITEBYTECODE": "1"},  # no .pyc past the limit at start
        preexec_fn=limited,  # noqa: PLW1509 (a resource limit, before exec)
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not (record.exists() and record.stat().st_size >= 65536):
            assert time.monotonic() < deadline, "the recording never reached the limit"
            time.sleep(0.2)
        time.sleep(2)
        assert proc.poll() is None  # running: the recording's failure ended only the recording
    finally:
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    assert out.count("recording_stopped") == 1, out
    assert record.stat().st_size == 65536
