"""An asyncio client of the command link (used by ``vigateway send``, ``monitor`` and the tests).

    client = await GatewayClient.connect("127.0.0.1", 47800)
    await client.subscribe()
    client.engage()
    client.send(AckermannControlCommand(stamp_ns=time.monotonic_ns(), ...))
    odometry = await client.wait_for("vehicle_odometry")

Commands without a stamp are stamped by the client with ``time.monotonic_ns()``, the gateway's
default stamp clock.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from vigateway.errors import LinkError, RefusalError
from vigateway.link import protocol
from vigateway.link.auth import Signer


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, inbox: asyncio.Queue[dict[str, Any]]) -> None:
        self.inbox = inbox

    def datagram_received(self, data: bytes, addr: object) -> None:
        with contextlib.suppress(RefusalError, asyncio.QueueFull):
            self.inbox.put_nowait(protocol.decode_outbound(data))

    def error_received(self, exc: Exception) -> None:
        del exc  # the gateway is not listening (yet): replies simply do not come


class GatewayClient:
    """A connection to a gateway's UDP command link."""

    def __init__(
        self, transport: asyncio.DatagramTransport, inbox: asyncio.Queue[dict[str, Any]]
    ) -> None:
        self._transport = transport
        self.inbox = inbox
        self._renew: asyncio.Task[None] | None = None
        self.json = True
        self.signer: Signer | None = None
        self.clock: Callable[[], int] = time.monotonic_ns
        """Stamps the commands sent without one (the gateway's monotonic clock)."""

    @classmethod
    async def connect(
        cls, host: str = "127.0.0.1", port: int = 47800, *, key: bytes | None = None
    ) -> GatewayClient:
        """Open a UDP socket towards the gateway; with ``key``, every datagram is signed."""
        loop = asyncio.get_running_loop()
        inbox: asyncio.Queue[dict[str, Any]] = asyncio.Queue(10_000)
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Protocol(inbox), remote_addr=(host, port)
            )
        except OSError as err:
            msg = f"cannot reach the gateway at {host}:{port}: {err.strerror or err}"
            raise LinkError(msg) from err
        client = cls(transport, inbox)
        if key is not None:
            client.signer = Signer(key)
        return client

    def send_bytes(self, data: bytes) -> None:
        """Send one datagram (signed, if the client has a key)."""
        self._transport.sendto(self.signer(data) if self.signer is not None else data)

    def send(self, command: protocol.Inbound) -> None:
        """Send a command of the message model (stamped now if it has no stamp)."""
        if getattr(command, "stamp_ns", None) == 0:
            command = replace(command, stamp_ns=self.clock())  # type: ignore[arg-type]
        self.send_bytes(protocol.encode_command(command, json=self.json))

    def send_dict(self, obj: dict[str, object]) -> None:
        """Send a message given as a dict with its ``type``."""
        self.send_bytes(protocol.encode(obj, json=self.json))

    def engage(self) -> None:
        """Ask the gateway to engage the DBW system."""
        self.send_dict({"type": "mode_change_request", "mode": 1})

    def disengage(self) -> None:
        """Ask the gateway to hand control back to the driver."""
        self.send_dict({"type": "mode_change_request", "mode": 2})

    async def subscribe(self, renew_s: float = 2.0) -> None:
        """Receive reports, renewing the subscription every ``renew_s``."""
        self.send_dict({"type": "subscribe"})

        async def renew() -> None:
            while True:
                await asyncio.sleep(renew_s)
                self.send_dict({"type": "subscribe"})

        if self._renew is None:
            self._renew = asyncio.create_task(renew(), name="subscription")

    async def receive(self, timeout: float = 1.0) -> dict[str, Any]:
        """The next report or reply."""
        return await asyncio.wait_for(self.inbox.get(), timeout)

    async def wait_for(
        self,
        kind: str,
        predicate: Callable[[dict[str, Any]], bool] = lambda _m: True,
        timeout: float = 5.0,
    ) -> dict[str, Any]:
        """The next message of type ``kind`` that satisfies ``predicate`` (others are dropped)."""
        deadline = asyncio.get_running_loop().time() + timeout
        while True:
            left = deadline - asyncio.get_running_loop().time()
            if left <= 0:
                msg = f"no {kind} within {timeout} s"
                raise TimeoutError(msg)
            message = await self.receive(left)
            if message.get("type") == kind and predicate(message):
                return message

    def drain(self) -> list[dict[str, Any]]:
        """Everything received so far."""
        out = []
        while not self.inbox.empty():
            out.append(self.inbox.get_nowait())
        return out

    def close(self) -> None:
        """Close the socket."""
        if self._renew is not None:
            self._renew.cancel()
        self._transport.close()
