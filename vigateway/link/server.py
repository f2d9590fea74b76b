"""The command link: UDP on loopback and a Unix datagram socket, one message per datagram.

Every datagram is checked before anything else happens: from a user not allowed on the Unix
socket (``unix_allowed_uids``: the sender's uid as the kernel attests it, ``SCM_CREDENTIALS``,
since ``SO_PEERCRED`` only serves connected sockets), too big (dropped before parsing), too
fast for its sender, not signed when a key is set (see :mod:`vigateway.link.auth`), not a
message (see :mod:`vigateway.link.protocol`), or the queue to the safety task full: each gets an
``error`` reply with a code and a reason, is counted, and changes nothing.

Bounded by construction: a sender is remembered (its rate limit, its encoding, its
subscription) only once one of its datagrams authenticated and decoded, and at most
``max_senders`` at once (``too_many_senders``; idle ones are forgotten first); datagrams from
senders not yet known share one rate limit; at most ``max_subscribers`` subscribe at once
(``too_many_subscribers``). Each wake-up of a socket reads at most ``max_datagrams_per_turn``
datagrams, so no rate of datagrams holds the loop from the TX cycle; what the kernel dropped
for a full receive buffer is counted (``SO_RXQ_OVFL``: ``kernel_drops``).

Before a message is queued the gateway screens it (``screen``): a mode request that changes
nothing is done there, and one beyond the intake's budget for every sender together is refused
``busy``. Accepted messages go to the safety task through a bounded queue. Any datagram from an
address that subscribed renews its subscription; subscribers receive the reports and the
status.

The Unix socket's path is taken only when it is free or holds a dead socket (a regular file or
a live gateway's socket there is an error), and removed at the end only while it is still ours.
"""

from __future__ import annotations

import array
import asyncio
import contextlib
import errno
import os
import socket
import stat
import struct
import time
from collections import Counter, OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, Protocol

from vigateway.config import LinkSection
from vigateway.errors import LinkError, RefusalError
from vigateway.link import protocol
from vigateway.link.auth import HEADER_BYTES, Verifier, is_signed
from vigateway.messages import EMERGENCY_MESSAGES, Emergency
from vigateway.safety.intake import Message, Rejected
from vigateway.safety.rate import TokenBucket

Address = Any  # (host, port) for UDP, a path for a Unix socket
_UCRED = struct.Struct("iII")  # struct ucred: pid, uid, gid
_U32 = struct.Struct("I")
_SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)  # Linux: the receive queue's drop count
_IDLE_NS = 60 * 1_000_000_000  # a sender silent this long is forgotten (if not subscribed)


class Transport(Protocol):
    """Where replies go out: a datagram transport, or the Unix endpoint."""

    def sendto(self, data: bytes, addr: Address = None, /) -> None:
        """Send one datagram."""
        ...  # pragma: no cover - a protocol

    def close(self) -> None:
        """Close it."""
        ...  # pragma: no cover - a protocol


class Origin(NamedTuple):
    """Where a datagram came from and when (monotonic ns)."""

    addr: Address
    json: bool
    arrived_ns: int
    transport: Transport


@dataclass(slots=True)
class Received:
    """One accepted message, with where it came from and when (monotonic ns)."""

    message: Message
    addr: Address
    json: bool
    arrived_ns: int
    transport: Transport


@dataclass(slots=True)
class _Sender:
    limit: TokenBucket
    subscribed_until_ns: int = 0
    json: bool = True
    transport: Transport | None = None


@dataclass
class LinkServer:
    """The link's endpoints, rate limits, subscribers and counters."""

    settings: LinkSection
    queue: asyncio.Queue[Received | None]
    counts: Counter[str] = field(default_factory=Counter)
    _senders: OrderedDict[Address, _Sender] = field(default_factory=OrderedDict)
    """Known senders, the least recently heard first."""
    _subscribers: dict[Address, _Sender] = field(default_factory=dict)
    _newcomers: _Sender = field(init=False)
    """The one rate limit of every datagram from a sender not known yet."""
    _transports: list[Transport] = field(default_factory=list)
    _unix_id: tuple[int, int] | None = None
    udp_address: tuple[str, int] | None = None
    verifier: Verifier | None = None
    """Set: only signed datagrams are accepted (see :mod:`vigateway.link.auth`)."""
    clock: Callable[[], int] = time.monotonic_ns
    """The monotonic clock arrivals are stamped with (the gateway's)."""
    screen: Callable[[Message | Emergency, int], Rejected | bool] = lambda _message, _now_ns: False
    """The gateway's word before a message is queued: True, done already (nothing to act on);
    a refusal (its budget for all senders is spent); False, queue it."""

    def __post_init__(self) -> None:
        self._newcomers = _Sender(self._limit(self.clock()))

    async def start(self) -> None:
        """Open the UDP endpoint (and the Unix socket, if configured)."""
        loop = asyncio.get_running_loop()
        s = self.settings
        udp = socket.socket(
            socket.AF_INET6 if ":" in s.udp_host else socket.AF_INET, socket.SOCK_DGRAM
        )
        try:
            udp.bind((s.udp_host, s.udp_port))
        except (OSError, OverflowError) as err:
            udp.close()
            why = getattr(err, "strerror", None) or err
            msg = f"cannot listen on udp {s.udp_host}:{s.udp_port}: {why}"
            raise LinkError(msg) from err
        self._transports.append(_Endpoint(udp, self, loop))
        self.udp_address = udp.getsockname()[:2]
        if s.unix_path:
            self._transports.append(self._open_unix(Path(s.unix_path), loop))

    def _open_unix(self, path: Path, loop: asyncio.AbstractEventLoop) -> _Endpoint:
        _take_unix_path(path)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        try:
            sock.bind(str(path))
            os.chmod(path, 0o660)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
            st = path.stat()
        except OSError as err:
            sock.close()
            msg = f"cannot listen on unix socket {path}: {err.strerror or err}"
            raise LinkError(msg) from err
        self._unix_id = (st.st_dev, st.st_ino)
        return _Endpoint(sock, self, loop, unix=True)

    def close(self) -> None:
        """Close every endpoint; remove the Unix socket if the path still holds ours."""
        for transport in self._transports:
            transport.close()
        self._transports.clear()
        if self.settings.unix_path and self._unix_id is not None:
            path = Path(self.settings.unix_path)
            with contextlib.suppress(OSError):
                st = path.lstat()
                if (st.st_dev, st.st_ino) == self._unix_id:
                    path.unlink()
            self._unix_id = None

    # --- inbound -------------------------------------------------------------------------------

    def received(
        self, data: bytes, addr: Address, transport: Transport, uid: int | None = None
    ) -> None:
        """Check one datagram and queue it, or answer with an error.

        ``uid``: the sender's user, for datagrams on the Unix socket.
        """
        now_ns = self.clock()
        self.counts["datagrams"] += 1
        json = protocol.is_json(data[HEADER_BYTES:] if is_signed(data) else data)
        refused = self._refusal(data, addr, transport=transport, uid=uid, now_ns=now_ns)
        if refused is not None:
            return self.reject(addr, transport, json, *refused)
        try:
            if self.verifier is not None:
                data = self.verifier.verify(data)
            message = protocol.decode(data)
        except RefusalError as err:
            return self.reject(addr, transport, json, err.code, err.reason)
        sender = self._sender(addr, now_ns)
        if sender is None:
            return self.reject(addr, transport, json, "too_many_senders", "the link is full")
        sender.json = json
        sender.transport = transport
        if isinstance(message, protocol.Subscribe):
            return self._subscribe(addr, sender, now_ns)
        return self._queue(message, Origin(addr, json, now_ns, transport))

    def _queue(self, message: Message | Emergency, at: Origin) -> None:
        """Hand a good message to the safety task, as the gateway's screen says."""
        screened = self.screen(message, at.arrived_ns)
        if screened is True:  # taken: nothing to act on (every datagram is accounted for)
            self.counts["accepted"] += 1
            return None
        if screened is not False:
            code, reason = str(screened.code), screened.reason
        else:
            assert not isinstance(message, EMERGENCY_MESSAGES)  # noqa: S101 (the screen's)
            try:
                self.queue.put_nowait(Received(message, *at))
            except asyncio.QueueFull:
                code, reason = "busy", "the gateway is behind"
            else:
                self.counts["accepted"] += 1
                return None
        return self.reject(at.addr, at.transport, at.json, code, reason)

    def _refusal(
        self,
        data: bytes,
        addr: Address,
        *,
        transport: Transport,
        uid: int | None,
        now_ns: int,
    ) -> tuple[str, str] | None:
        """Why a datagram is refused before it is parsed (code, reason), or None."""
        allowed = self.settings.unix_allowed_uids
        if getattr(transport, "unix", False) and allowed is not None and uid not in allowed:
            return "peer_not_allowed", f"uid {uid}"
        if len(data) > self.settings.max_datagram_bytes:
            return "oversize", f"{len(data)} bytes"
        known = self._senders.get(addr)
        if not (known or self._newcomers).limit.take(now_ns):
            return "rate_limited", "too many datagrams"
        return None

    def _sender(self, addr: Address, now_ns: int) -> _Sender | None:
        """The state of a sender whose datagram was good; None when the table is full."""
        senders = self._senders
        sender = senders.get(addr)
        if sender is None:
            self._forget_idle(now_ns)
            if len(senders) >= self.settings.max_senders:
                return None
            sender = _Sender(self._limit(now_ns))
            sender.limit.tokens -= 1  # this datagram's, taken from the newcomers' limit before
            senders[addr] = sender
        else:
            senders.move_to_end(addr)
        if sender.subscribed_until_ns > now_ns:
            sender.subscribed_until_ns = now_ns + self._ttl_ns()
        return sender

    def _forget_idle(self, now_ns: int) -> None:
        idle_ns = max(_IDLE_NS, self._ttl_ns())
        senders = self._senders
        while senders:
            addr, oldest = next(iter(senders.items()))
            if now_ns - oldest.limit.last_ns <= idle_ns:
                return
            del senders[addr]
            self._subscribers.pop(addr, None)

    def _subscribe(self, addr: Address, sender: _Sender, now_ns: int) -> None:
        subscribers = self._subscribers
        if addr not in subscribers:
            self._prune_subscribers(now_ns)
            if len(subscribers) >= self.settings.max_subscribers:
                assert sender.transport is not None  # noqa: S101 (set on every good datagram)
                return self.reject(
                    addr, sender.transport, sender.json, "too_many_subscribers", "the link is full"
                )
            subscribers[addr] = sender
        sender.subscribed_until_ns = now_ns + self._ttl_ns()
        self.counts["subscribe"] += 1
        return None

    def _prune_subscribers(self, now_ns: int) -> None:
        gone = [a for a, s in self._subscribers.items() if s.subscribed_until_ns <= now_ns]
        for addr in gone:
            del self._subscribers[addr]

    def _ttl_ns(self) -> int:
        return round(self.settings.subscription_ttl_s * 1e9)

    def _limit(self, now_ns: int) -> TokenBucket:
        """A sender's rate limit, full: ``max_rate_hz``, a tenth of a second's worth at once."""
        rate = self.settings.max_rate_hz
        return TokenBucket(rate_hz=rate, burst=max(10.0, rate / 10), last_ns=now_ns)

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
            transport.sendto(protocol.encode(obj, json=json), addr)
        except OSError:
            self.counts["send_failed"] += 1

    def publish(self, obj: dict[str, object]) -> None:
        """Send a report to every live subscriber (at most ``max_subscribers``)."""
        if not self._subscribers:
            return
        now_ns = self.clock()
        for addr, sender in list(self._subscribers.items()):
            if sender.subscribed_until_ns <= now_ns:
                del self._subscribers[addr]
            elif sender.transport is not None:
                self.send(addr, sender.transport, obj, json=sender.json)

    @property
    def subscribers(self) -> int:
        """How many addresses receive reports now."""
        now_ns = self.clock()
        return sum(1 for s in self._subscribers.values() if s.subscribed_until_ns > now_ns)

    @property
    def senders(self) -> int:
        """How many senders are remembered now."""
        return len(self._senders)


def _close_descriptors(payload: bytes) -> int:
    """Close the file descriptors of an SCM_RIGHTS payload; how many there were."""
    fds = array.array("i")
    fds.frombytes(payload[: len(payload) - len(payload) % fds.itemsize])
    for fd in fds:
        with contextlib.suppress(OSError):
            os.close(fd)
    return len(fds)


def _take_unix_path(path: Path) -> None:
    """Make ``path`` free for our socket, or say why it is not ours to take."""
    try:
        st = path.lstat()
    except FileNotFoundError:
        return
    except OSError as err:
        msg = f"cannot listen on unix socket {path}: {err.strerror or err}"
        raise LinkError(msg) from err
    if not stat.S_ISSOCK(st.st_mode):
        msg = f"cannot listen on unix socket {path}: something that is not a socket is there"
        raise LinkError(msg)
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        probe.connect(str(path))
    except OSError as err:
        if err.errno != errno.ECONNREFUSED:
            msg = f"cannot listen on unix socket {path}: {err.strerror or err}"
            raise LinkError(msg) from err
        path.unlink()  # a dead socket: a gateway before us did not remove it
        return
    finally:
        probe.close()
    msg = f"cannot listen on unix socket {path}: another process listens there"
    raise LinkError(msg)


class _Endpoint:
    """A datagram socket on the loop, read with ``recvmsg``.

    ``recvmsg`` brings the ancillary data asyncio's datagram endpoint drops: the sender's
    credentials on the Unix socket, the kernel's drop count on both. At most
    ``max_datagrams_per_turn`` datagrams are read per wake-up.
    """

    def __init__(
        self,
        sock: socket.socket,
        server: LinkServer,
        loop: asyncio.AbstractEventLoop,
        *,
        unix: bool = False,
    ) -> None:
        sock.setblocking(False)  # noqa: FBT003 (the socket API)
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, _SO_RXQ_OVFL, 1)
        self.unix = unix
        self._sock = sock
        self._server = server
        self._loop = loop
        self._ancillary = socket.CMSG_SPACE(_U32.size) + (
            socket.CMSG_SPACE(_UCRED.size) if unix else 0
        )
        loop.add_reader(sock.fileno(), self._readable)

    def _readable(self) -> None:
        server = self._server
        size = server.settings.max_datagram_bytes + 1  # one more: oversize is seen
        for _ in range(server.settings.max_datagrams_per_turn):
            try:
                data, ancdata, _flags, addr = self._sock.recvmsg(
                    size, self._ancillary, socket.MSG_CMSG_CLOEXEC
                )
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                server.counts["receive_failed"] += 1
                return
            uid = None
            for level, kind, payload in ancdata:
                if level != socket.SOL_SOCKET:
                    continue
                if kind == socket.SCM_CREDENTIALS:
                    _pid, uid, _gid = _UCRED.unpack(payload[: _UCRED.size])
                elif kind == socket.SCM_RIGHTS:
                    # Descriptors sent along (by anyone, a refused uid included) are never used:
                    # closed at once, or a sender fills the table and a bus reopen fails.
                    server.counts["descriptors_closed"] += _close_descriptors(payload)
                elif kind == _SO_RXQ_OVFL and len(payload) >= _U32.size:
                    (drops,) = _U32.unpack(payload[: _U32.size])
                    server.counts["kernel_drops"] = max(server.counts["kernel_drops"], drops)
            server.received(data, addr or None, self, uid)

    def sendto(self, data: bytes, addr: Address = None, /) -> None:
        """Reply to a client (a full socket buffer drops the reply, counted)."""
        try:
            self._sock.sendto(data, addr)
        except BlockingIOError:
            self._server.counts["send_failed"] += 1

    def close(self) -> None:
        """Stop reading and close the socket."""
        if self._sock.fileno() >= 0:
            self._loop.remove_reader(self._sock.fileno())
            self._sock.close()
