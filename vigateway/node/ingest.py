"""The command link: UDP on loopback and a Unix datagram socket, one message per datagram.

Every datagram is checked before anything else happens: from a user not allowed on the Unix
socket (``unix_allowed_uids``: the sender's uid as the kernel attests it, ``SCM_CREDENTIALS``,
since ``SO_PEERCRED`` only serves connected sockets), too big (dropped before parsing), too
fast for its sender, not a message (see :mod:`vigateway.wire`), or the queue to the safety task
full: each gets an ``error`` reply with a code and a reason, is counted, and changes nothing.
Accepted messages go to the safety task through a bounded queue. Any datagram from an address
that subscribed renews its subscription; subscribers receive the reports and the status.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import struct
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, cast

from vigateway import wire
from vigateway.auth import HEADER_BYTES, AuthError, Verifier, is_signed
from vigateway.config import LinkSection
from vigateway.errors import LinkError

Address = Any  # (host, port) for UDP, a path for a Unix socket
_UCRED = struct.Struct("iII")  # struct ucred: pid, uid, gid


class Transport(Protocol):
    """Where replies go out: a datagram transport, or the Unix endpoint."""

    def sendto(self, data: bytes, addr: Address = None, /) -> None:
        """Send one datagram."""
        ...  # pragma: no cover - a protocol

    def close(self) -> None:
        """Close it."""
        ...  # pragma: no cover - a protocol


@dataclass(slots=True)
class Received:
    """One accepted message, with where it came from and when (monotonic ns)."""

    message: wire.Inbound
    addr: Address
    json: bool
    arrived_ns: int
    transport: Transport


@dataclass(slots=True)
class _Sender:
    tokens: float
    last_ns: int
    subscribed_until_ns: int = 0
    json: bool = True
    transport: Transport | None = None


@dataclass
class LinkServer:
    """The link's endpoints, rate limits, subscribers and counters."""

    settings: LinkSection
    queue: asyncio.Queue[Received | None]
    counts: Counter[str] = field(default_factory=Counter)
    _senders: dict[Address, _Sender] = field(default_factory=dict)
    _transports: list[Transport] = field(default_factory=list)
    udp_address: tuple[str, int] | None = None
    verifier: Verifier | None = None
    """Set: only signed datagrams are accepted (see :mod:`vigateway.auth`)."""

    async def start(self) -> None:
        """Open the UDP endpoint (and the Unix socket, if configured)."""
        loop = asyncio.get_running_loop()
        s = self.settings
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Protocol(self), local_addr=(s.udp_host, s.udp_port)
            )
        except OSError as err:
            msg = f"cannot listen on udp {s.udp_host}:{s.udp_port}: {err.strerror or err}"
            raise LinkError(msg) from err
        self._transports.append(transport)
        self.udp_address = transport.get_extra_info("sockname")[:2]
        if s.unix_path:
            path = Path(s.unix_path)
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            try:
                sock.bind(str(path))
                os.chmod(path, 0o660)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
            except OSError as err:
                sock.close()
                msg = f"cannot listen on unix socket {path}: {err.strerror or err}"
                raise LinkError(msg) from err
            self._transports.append(_UnixEndpoint(sock, self, loop))

    def close(self) -> None:
        """Close every endpoint."""
        for transport in self._transports:
            transport.close()
        if self.settings.unix_path:
            with contextlib.suppress(FileNotFoundError):
                Path(self.settings.unix_path).unlink()

    # --- inbound -------------------------------------------------------------------------------

    def received(
        self, data: bytes, addr: Address, transport: Transport, uid: int | None = None
    ) -> None:
        """Check one datagram and queue it, or answer with an error.

        ``uid``: the sender's user, for datagrams on the Unix socket.
        """
        now_ns = time.monotonic_ns()
        self.counts["datagrams"] += 1
        json = wire.is_json(data[HEADER_BYTES:] if is_signed(data) else data)
        refused = self._refusal(data, addr, transport=transport, uid=uid, now_ns=now_ns, json=json)
        if refused is not None:
            return self.reject(addr, transport, json, *refused)
        sender = self._senders[addr]
        try:
            if self.verifier is not None:
                data = self.verifier.verify(data, addr)
            message = wire.decode(data)
        except (AuthError, wire.WireError) as err:
            return self.reject(addr, transport, json, err.code, err.reason)
        if isinstance(message, wire.SubscribeIn):
            ttl_ns = round(self.settings.subscription_ttl_s * 1e9)
            sender.subscribed_until_ns = now_ns + ttl_ns
            self.counts["subscribe"] += 1
            return None
        try:
            self.queue.put_nowait(Received(message, addr, json, now_ns, transport))
        except asyncio.QueueFull:
            return self.reject(addr, transport, json, "busy", "the gateway is behind")
        self.counts["accepted"] += 1
        return None

    def _refusal(  # noqa: PLR0913 (one datagram and where it came from)
        self,
        data: bytes,
        addr: Address,
        *,
        transport: Transport,
        uid: int | None,
        now_ns: int,
        json: bool,
    ) -> tuple[str, str] | None:
        """Why a datagram is refused before it is parsed (code, reason), or None."""
        allowed = self.settings.unix_allowed_uids
        if isinstance(transport, _UnixEndpoint) and allowed is not None and uid not in allowed:
            return "peer_not_allowed", f"uid {uid}"
        sender = self._sender(addr, now_ns, json, transport)
        if len(data) > self.settings.max_datagram_bytes:
            return "oversize", f"{len(data)} bytes"
        if not self._take_token(sender, now_ns):
            return "rate_limited", "too many datagrams"
        return None

    def _sender(self, addr: Address, now_ns: int, json: bool, transport: Transport) -> _Sender:
        sender = self._senders.get(addr)
        if sender is None:
            sender = _Sender(tokens=self._burst(), last_ns=now_ns)
            self._senders[addr] = sender
        sender.json = json
        sender.transport = transport
        if sender.subscribed_until_ns > now_ns:
            ttl_ns = round(self.settings.subscription_ttl_s * 1e9)
            sender.subscribed_until_ns = now_ns + ttl_ns
        return sender

    def _burst(self) -> float:
        return max(10.0, self.settings.max_rate_hz / 10)

    def _take_token(self, sender: _Sender, now_ns: int) -> bool:
        rate = self.settings.max_rate_hz
        sender.tokens = min(self._burst(), sender.tokens + (now_ns - sender.last_ns) / 1e9 * rate)
        sender.last_ns = now_ns
        if sender.tokens < 1:
            return False
        sender.tokens -= 1
        return True

    def reject(
        self,
        addr: Address,
        transport: Transport,
        json: bool,
        code: str,
        reason: str,
    ) -> None:
        """Count a rejection and answer it."""
        self.counts[f"rejected_{code}"] += 1
        self.send(addr, transport, {"type": "error", "code": code, "reason": reason}, json=json)

    # --- outbound ------------------------------------------------------------------------------

    def send(
        self,
        addr: Address,
        transport: Transport,
        obj: dict[str, object],
        *,
        json: bool = True,
    ) -> None:
        """Send one message to one address (never raises: a gone peer is counted)."""
        if not addr:
            self.counts["unanswerable"] += 1  # an unbound Unix client has no address
            return
        try:
            transport.sendto(wire.encode(obj, json=json), addr)
        except OSError:
            self.counts["send_failed"] += 1

    def publish(self, obj: dict[str, object]) -> None:
        """Send a report to every live subscriber."""
        now_ns = time.monotonic_ns()
        for addr, sender in list(self._senders.items()):
            if sender.subscribed_until_ns <= now_ns:
                if now_ns - sender.last_ns > 60 * 1_000_000_000:
                    del self._senders[addr]  # forget long-gone senders
                continue
            if sender.transport is not None:
                self.send(addr, sender.transport, obj, json=sender.json)

    @property
    def subscribers(self) -> int:
        """How many addresses receive reports now."""
        now_ns = time.monotonic_ns()
        return sum(1 for s in self._senders.values() if s.subscribed_until_ns > now_ns)


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, server: LinkServer) -> None:
        self._server = server
        self._transport: Transport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # A datagram endpoint's transport (the selector one is not a DatagramTransport subclass).
        self._transport = cast("Transport", transport)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        assert self._transport is not None  # noqa: S101 (connection_made came first)
        self._server.received(data, addr, self._transport)

    def error_received(self, exc: Exception) -> None:
        # An ICMP "port unreachable" for a reply to a client that went away.
        self._server.counts["send_failed"] += 1
        del exc


class _UnixEndpoint:
    """The Unix datagram socket on the loop, read with ``recvmsg`` for the sender's credentials.

    asyncio's datagram endpoint reads with ``recvfrom``, which drops them.
    """

    def __init__(
        self, sock: socket.socket, server: LinkServer, loop: asyncio.AbstractEventLoop
    ) -> None:
        sock.setblocking(False)  # noqa: FBT003 (the socket API)
        self._sock = sock
        self._server = server
        self._loop = loop
        self._ancillary = socket.CMSG_SPACE(_UCRED.size)
        loop.add_reader(sock.fileno(), self._readable)

    def _readable(self) -> None:
        size = self._server.settings.max_datagram_bytes + 1  # one more: oversize is seen
        for _ in range(64):
            try:
                data, ancdata, _flags, addr = self._sock.recvmsg(size, self._ancillary)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self._server.counts["receive_failed"] += 1
                return
            uid = None
            for level, kind, payload in ancdata:
                if level == socket.SOL_SOCKET and kind == socket.SCM_CREDENTIALS:
                    _pid, uid, _gid = _UCRED.unpack(payload[: _UCRED.size])
            self._server.received(data, addr or None, self, uid)

    def sendto(self, data: bytes, addr: Address = None, /) -> None:
        """Reply to a bound client (a full socket buffer drops the reply, counted)."""
        try:
            self._sock.sendto(data, addr)
        except BlockingIOError:
            self._server.counts["send_failed"] += 1

    def close(self) -> None:
        """Stop reading and close the socket."""
        if self._sock.fileno() >= 0:
            self._loop.remove_reader(self._sock.fileno())
            self._sock.close()
