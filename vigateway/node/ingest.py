"""The command link: UDP on loopback and a Unix datagram socket, one message per datagram.

Every datagram is checked before anything else happens: too big (dropped before parsing), too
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
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from vigateway import wire
from vigateway.auth import HEADER_BYTES, AuthError, Verifier, is_signed
from vigateway.config import LinkSection
from vigateway.errors import LinkError

Address = Any  # (host, port) for UDP, a path for a Unix socket


@dataclass(slots=True)
class Received:
    """One accepted message, with where it came from and when (monotonic ns)."""

    message: wire.Inbound
    addr: Address
    json: bool
    arrived_ns: int
    transport: asyncio.DatagramTransport


@dataclass(slots=True)
class _Sender:
    tokens: float
    last_ns: int
    subscribed_until_ns: int = 0
    json: bool = True
    transport: asyncio.DatagramTransport | None = None


@dataclass
class LinkServer:
    """The link's endpoints, rate limits, subscribers and counters."""

    settings: LinkSection
    queue: asyncio.Queue[Received | None]
    counts: Counter[str] = field(default_factory=Counter)
    _senders: dict[Address, _Sender] = field(default_factory=dict)
    _transports: list[asyncio.DatagramTransport] = field(default_factory=list)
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
            except OSError as err:
                sock.close()
                msg = f"cannot listen on unix socket {path}: {err.strerror or err}"
                raise LinkError(msg) from err
            transport, _ = await loop.create_datagram_endpoint(lambda: _Protocol(self), sock=sock)
            self._transports.append(transport)

    def close(self) -> None:
        """Close every endpoint."""
        for transport in self._transports:
            transport.close()
        if self.settings.unix_path:
            with contextlib.suppress(FileNotFoundError):
                Path(self.settings.unix_path).unlink()

    # --- inbound -------------------------------------------------------------------------------

    def received(self, data: bytes, addr: Address, transport: asyncio.DatagramTransport) -> None:
        """Check one datagram and queue it, or answer with an error."""
        now_ns = time.monotonic_ns()
        self.counts["datagrams"] += 1
        json = wire.is_json(data[HEADER_BYTES:] if is_signed(data) else data)
        sender = self._sender(addr, now_ns, json, transport)
        if len(data) > self.settings.max_datagram_bytes:
            return self.reject(addr, transport, json, "oversize", f"{len(data)} bytes")
        if not self._take_token(sender, now_ns):
            return self.reject(addr, transport, json, "rate_limited", "too many datagrams")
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

    def _sender(
        self, addr: Address, now_ns: int, json: bool, transport: asyncio.DatagramTransport
    ) -> _Sender:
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
        transport: asyncio.DatagramTransport,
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
        transport: asyncio.DatagramTransport,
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
        self._transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # A datagram endpoint's transport (the selector one is not a DatagramTransport subclass).
        self._transport = cast("asyncio.DatagramTransport", transport)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        assert self._transport is not None  # noqa: S101 (connection_made came first)
        self._server.received(data, addr, self._transport)

    def error_received(self, exc: Exception) -> None:
        # An ICMP "port unreachable" for a reply to a client that went away.
        self._server.counts["send_failed"] += 1
        del exc
