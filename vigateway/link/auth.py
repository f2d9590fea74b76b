"""Authenticated link datagrams: HMAC-SHA256, a maximum age, and each datagram accepted once.

A signed datagram is the message (JSON or msgpack, as unsigned) behind a 52-byte header::

    b"VGA1" | seq: u64 | stamp_ns: u64 (CLOCK_REALTIME) | mac: 32 bytes | message

``mac = HMAC-SHA256(key, b"VGA1" | seq | stamp_ns | message)``. The gateway accepts a datagram
only with a valid MAC and a stamp within the maximum age of its own clock, and only once: the
MACs accepted within the last two maximum ages are remembered (whatever address a copy comes
from: the source address of a datagram proves nothing), up to ``max_cached`` of them; when that
many are live, further datagrams are refused (``replay_cache_full``) until the oldest age out.
The sequence makes every datagram of a sender distinct (the signer counts up from the time).
The key is a file that only its owner may read.
"""

from __future__ import annotations

import hashlib
import hmac
import stat
import struct
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vigateway.errors import ConfigError, RefusalError
from vigateway.small_files import read_small_file

MAGIC = b"VGA1"
_HEADER = struct.Struct(">4sQQ32s")
HEADER_BYTES = _HEADER.size


def load_key(path: str | Path) -> bytes:
    """Read a key file, refusing one that group or others may read."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
    except OSError as err:
        raise ConfigError(f"cannot read: {err.strerror or err}", path=str(p)) from err
    key = read_small_file(p, limit=4096).strip()
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        mode_text = f"{stat.S_IMODE(mode):o}"
        msg = f"the key file is readable by group or others (mode {mode_text}); chmod 600 it"
        raise ConfigError(msg, path=str(p))
    if len(key) < 16:
        msg = "the key must have at least 16 bytes (e.g. head -c 32 /dev/urandom | base64)"
        raise ConfigError(msg, path=str(p))
    return key


def _mac(key: bytes, seq: int, stamp_ns: int, message: bytes) -> bytes:
    header = MAGIC + struct.pack(">QQ", seq, stamp_ns)
    return hmac.new(key, header + message, hashlib.sha256).digest()


def sign(key: bytes, seq: int, message: bytes, stamp_ns: int | None = None) -> bytes:
    """The signed datagram of ``message``."""
    stamp = time.time_ns() if stamp_ns is None else stamp_ns
    return _HEADER.pack(MAGIC, seq, stamp, _mac(key, seq, stamp, message)) + message


def is_signed(data: bytes) -> bool:
    """Whether a datagram carries the signature header."""
    return data[:4] == MAGIC


@dataclass
class Verifier:
    """Checks signed datagrams; remembers the MACs it accepted within the age window."""

    key: bytes
    max_age_ms: float = 1000.0
    clock: Any = time.time_ns
    max_cached: int = 100_000
    _seen: OrderedDict[bytes, int] = field(default_factory=OrderedDict)
    """Accepted MACs -> when they were accepted, oldest first."""

    def verify(self, data: bytes) -> bytes:
        """The message inside a signed datagram, or RefusalError."""
        if not is_signed(data):
            raise RefusalError("auth_required", "this gateway takes signed datagrams only")
        if len(data) < HEADER_BYTES:
            raise RefusalError("bad_mac", "truncated signature header")
        _, seq, stamp_ns, mac = _HEADER.unpack_from(data)
        message = data[HEADER_BYTES:]
        if not hmac.compare_digest(mac, _mac(self.key, seq, stamp_ns, message)):
            raise RefusalError("bad_mac", "the signature does not match")
        now_ns = self.clock()
        max_age_ns = round(self.max_age_ms * 1_000_000)
        if abs(now_ns - stamp_ns) > max_age_ns:
            raise RefusalError(
                "too_old", f"stamp outside {self.max_age_ms:g} ms of the gateway's clock"
            )
        seen = self._seen
        # A copy is refused while its stamp can still pass the age check: two ages cover both
        # sides of the gateway's clock.
        while seen and next(iter(seen.values())) < now_ns - 2 * max_age_ns:
            seen.popitem(last=False)
        if mac in seen:
            raise RefusalError("replay", "this datagram was accepted already")
        if len(seen) >= self.max_cached:
            raise RefusalError(
                "replay_cache_full", "too many signed datagrams within the age window"
            )
        seen[mac] = now_ns
        return message


class Signer:
    """Signs datagrams with a sequence that increases across restarts (it starts from time)."""

    def __init__(self, key: bytes) -> None:
        self.key = key
        self._seq = time.time_ns()

    def __call__(self, message: bytes) -> bytes:
        """The signed datagram."""
        self._seq += 1
        return sign(self.key, self._seq, message)
