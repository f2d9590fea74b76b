"""sd_notify without a dependency."""

from __future__ import annotations

import os
import socket
from pathlib import Path

from vigateway.node.sdnotify import SdNotify


def test_without_notify_socket_nothing_happens() -> None:
    notify = SdNotify({})
    assert not notify.enabled
    notify.ready("x")
    assert (notify.sent, notify.failed) == (0, 0)
    assert notify.watchdog_interval_s is None


def test_messages_reach_the_socket(tmp_path: Path) -> None:
    path = tmp_path / "n.sock"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(str(path))
        notify = SdNotify({"NOTIFY_SOCKET": str(path), "WATCHDOG_USEC": "2000000"})
        assert notify.watchdog_interval_s == 1.0
        notify.ready("active, engaged")
        notify.status("holding")
        notify.watchdog()
        notify.stopping()
        got = [sock.recv(100).decode() for _ in range(4)]
        notify.close()
    assert got == [
        "READY=1\nSTATUS=active, engaged",
        "STATUS=holding",
        "WATCHDOG=1",
        "STOPPING=1\nSTATUS=stopping",
    ]


def test_abstract_socket_and_watchdog_pid() -> None:
    name = f"vigateway-test-{os.getpid()}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind("\0" + name)
        notify = SdNotify(
            {"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "1000", "WATCHDOG_PID": "1"}
        )
        assert notify.watchdog_interval_s is None  # the watchdog is another process's
        notify.ready("up")
        assert sock.recv(100) == b"READY=1\nSTATUS=up"
        notify.close()


def test_a_full_or_missing_socket_never_blocks_or_raises(tmp_path: Path) -> None:
    notify = SdNotify({"NOTIFY_SOCKET": str(tmp_path / "gone.sock")})
    notify.watchdog()
    assert notify.failed == 1
    notify.close()
    path = tmp_path / "full.sock"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(str(path))
        notify = SdNotify({"NOTIFY_SOCKET": str(path)})
        for _ in range(2000):  # nobody reads: the queue fills, sends fail, nothing blocks
            notify.watchdog()
        assert notify.failed > 0
        notify.close()
