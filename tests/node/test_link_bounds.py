"""The link under floods and replays: every table bounded, a captured datagram accepted once.

Covers the hostile-input list's items 5 (replay from other addresses), 6 (floods from many
addresses, kernel drops), 7 (subscription amplification) and 9 (the Unix socket's path).
"""

from __future__ import annotations

import array
import asyncio
import os
import socket
from pathlib import Path

import msgspec
import pytest

from vigateway.config import LinkSection
from vigateway.errors import LinkError
from vigateway.link import protocol
from vigateway.link.auth import Signer, Verifier
from vigateway.link.server import LinkServer, Received

KEY = b"k" * 32
ENGAGE = b'{"type": "mode_change_request", "mode": 1}'


class _Replies:
    """A transport that keeps what the server answers, by address."""

    def __init__(self) -> None:
        self.sent: list[tuple[bytes, object]] = []

    def sendto(self, data: bytes, addr: object = None, /) -> None:
        self.sent.append((data, addr))

    def close(self) -> None:
        pass

    def codes(self) -> list[str]:
        return [str(protocol.decode_outbound(d).get("code")) for d, _ in self.sent]


def _server(**settings: object) -> tuple[LinkServer, asyncio.Queue[Received | None]]:
    queue: asyncio.Queue[Received | None] = asyncio.Queue(100_000)
    return LinkServer(msgspec.convert(settings, LinkSection), queue), queue


def test_a_captured_signed_datagram_is_accepted_once_from_anywhere() -> None:
    server, queue = _server()
    server.verifier = Verifier(KEY)
    replies = _Replies()
    captured = Signer(KEY)(ENGAGE)
    for port in range(50):
        server.received(captured, (f"127.0.0.{1 + port % 5}", 40_000 + port), replies)
    assert queue.qsize() == 1
    assert server.counts["rejected_replay"] == 49


def test_garbage_from_many_addresses_leaves_no_sender_state() -> None:
    server, queue = _server(max_rate_hz=100_000)
    replies = _Replies()
    for i in range(65_536):
        server.received(b"x", (f"127.{i >> 16}.{(i >> 8) & 255}.{i & 255}", 9), replies)
    assert server.senders == 0
    assert queue.qsize() == 0
    assert server.counts["datagrams"] == 65_536
    rejected = sum(n for k, n in server.counts.items() if k.startswith("rejected_"))
    assert rejected == 65_536


def test_unsigned_floods_on_a_keyed_link_leave_no_sender_state() -> None:
    server, _ = _server(max_rate_hz=100_000)
    server.verifier = Verifier(KEY)
    replies = _Replies()
    for i in range(5_000):
        server.received(ENGAGE, ("127.0.0.1", 1024 + i), replies)
    assert server.senders == 0
    assert server.counts["rejected_auth_required"] == 5_000


def test_newcomers_share_one_rate_limit() -> None:
    server, queue = _server(max_rate_hz=100)
    replies = _Replies()
    for i in range(1_000):  # all at once: far beyond one sender's burst
        server.received(b"{}", ("127.0.0.1", 1024 + i), replies)
    assert server.counts["rejected_rate_limited"] >= 900
    assert queue.qsize() == 0


def test_the_sender_table_is_bounded() -> None:
    server, queue = _server(max_senders=8, max_rate_hz=100_000)
    replies = _Replies()
    for i in range(100):
        server.received(ENGAGE, ("127.0.0.1", 1024 + i), replies)
    assert server.senders == 8
    assert queue.qsize() == 8
    assert server.counts["rejected_too_many_senders"] == 92
    # A known sender is still served.
    server.received(ENGAGE, ("127.0.0.1", 1024), replies)
    assert queue.qsize() == 9


def test_subscribers_are_bounded_and_reports_reach_only_them() -> None:
    server, _ = _server(max_subscribers=4, max_senders=1_000, max_rate_hz=100_000)
    replies = _Replies()
    for i in range(500):
        server.received(b'{"type": "subscribe"}', ("127.0.0.1", 1024 + i), replies)
    assert server.subscribers == 4
    assert server.counts["rejected_too_many_subscribers"] == 496
    replies.sent.clear()
    server.publish({"type": "status"})
    assert len(replies.sent) == 4


@pytest.mark.asyncio
async def test_one_wake_up_reads_a_bounded_number_of_datagrams() -> None:
    server, _ = _server(udp_port=0, max_datagrams_per_turn=32, max_rate_hz=100_000)
    await server.start()
    try:
        assert server.udp_address is not None
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            for _ in range(100):
                sender.sendto(b"{}", server.udp_address)
        endpoint = server._transports[0]
        endpoint._readable()  # type: ignore[attr-defined]
        assert server.counts["datagrams"] == 32
    finally:
        server.close()


@pytest.mark.asyncio
async def test_what_the_kernel_dropped_is_counted() -> None:
    server, _ = _server(udp_port=0, max_rate_hz=100_000)
    await server.start()
    sent = 3_000
    try:
        assert server.udp_address is not None
        # A small receive buffer, whatever the machine's default: it must overflow.
        sock = server._transports[0]._sock  # type: ignore[attr-defined]
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            for _ in range(sent):  # the loop does not run meanwhile: the buffer overflows
                sender.sendto(b"{" + b" " * 1000 + b"}", server.udp_address)
            for _ in range(1_000):
                await asyncio.sleep(0)
            # The kernel tells the count with the next datagram it queues.
            sender.sendto(b"{}", server.udp_address)
            sent += 1
            for _ in range(1_000):
                await asyncio.sleep(0)
                if server.counts["datagrams"] + server.counts["kernel_drops"] >= sent:
                    break
        assert server.counts["kernel_drops"] > 0
        assert server.counts["datagrams"] + server.counts["kernel_drops"] == sent
    finally:
        server.close()


# --- 9. the Unix socket's path -----------------------------------------------------------------


@pytest.mark.asyncio
async def test_a_file_at_the_unix_path_is_not_deleted(tmp_path: Path) -> None:
    path = tmp_path / "link.sock"
    path.write_text("precious")
    server, _ = _server(udp_port=0, unix_path=str(path))
    with pytest.raises(LinkError, match="not a socket"):
        await server.start()
    server.close()
    assert path.read_text() == "precious"


@pytest.mark.asyncio
async def test_a_second_gateway_cannot_take_a_live_socket(tmp_path: Path) -> None:
    path = tmp_path / "link.sock"
    first, _ = _server(udp_port=0, unix_path=str(path))
    await first.start()
    try:
        second, _ = _server(udp_port=0, unix_path=str(path))
        with pytest.raises(LinkError, match="another process listens there"):
            await second.start()
        second.close()
        assert path.exists()  # the second one's close left the first one's socket alone
    finally:
        first.close()
    assert not path.exists()


@pytest.mark.asyncio
async def test_a_dead_socket_is_taken_and_a_replaced_path_is_left_alone(tmp_path: Path) -> None:
    path = tmp_path / "link.sock"
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    dead.bind(str(path))
    dead.close()  # what a killed gateway leaves behind
    server, _ = _server(udp_port=0, unix_path=str(path))
    await server.start()
    os.unlink(path)
    path.write_text("someone else's")
    server.close()
    assert path.read_text() == "someone else's"


@pytest.mark.asyncio
@pytest.mark.parametrize("allowed", [True, False])
async def test_descriptors_sent_over_the_unix_link_are_closed(
    tmp_path: Path, allowed: bool
) -> None:
    # 300 datagrams carrying 8 descriptors each once took the gateway from 8 to 608 open files.
    path = tmp_path / "link.sock"
    uids = [os.getuid()] if allowed else [os.getuid() + 1]
    server, queue = _server(udp_port=0, unix_path=str(path), unix_allowed_uids=uids)
    await server.start()
    client = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    spare = [os.open(os.devnull, os.O_RDONLY) for _ in range(8)]
    try:
        before = len(os.listdir("/proc/self/fd"))
        for _ in range(300):
            rights = [(socket.SOL_SOCKET, socket.SCM_RIGHTS, array.array("i", spare))]
            client.sendmsg([ENGAGE], rights, 0, str(path))
            await asyncio.sleep(0)
        for _ in range(100):
            await asyncio.sleep(0.001)
        after = len(os.listdir("/proc/self/fd"))
        assert after <= before + 2  # none of the 2,400 kept
        assert server.counts["descriptors_closed"] > 0
        assert (queue.qsize() > 0) == allowed
    finally:
        for fd in spare:
            os.close(fd)
        client.close()
        server.close()
