"""Signed datagrams: the MAC, the sequence, the age, and the key file's mode."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from vigateway.config import parse_config
from vigateway.errors import ConfigError, RefusalError
from vigateway.link.auth import HEADER_BYTES, Signer, Verifier, is_signed, load_key, sign

KEY = b"k" * 32
NOW = 1_800_000_000_000_000_000


def verifier() -> Verifier:
    return Verifier(KEY, max_age_ms=1000, clock=lambda: NOW)


def test_a_signed_datagram_verifies_to_its_message() -> None:
    data = sign(KEY, 1, b'{"type": "subscribe"}', stamp_ns=NOW)
    assert is_signed(data)
    assert len(data) == HEADER_BYTES + len(b'{"type": "subscribe"}')
    assert verifier().verify(data) == b'{"type": "subscribe"}'


@pytest.mark.parametrize(
    ("make", "code"),
    [
        (lambda: b'{"type": "subscribe"}', "auth_required"),
        (lambda: sign(b"x" * 32, 1, b"{}", stamp_ns=NOW), "bad_mac"),
        (lambda: sign(KEY, 1, b"{}", stamp_ns=NOW)[:-1] + b"]", "bad_mac"),
        (lambda: sign(KEY, 1, b"{}", stamp_ns=NOW)[:20], "bad_mac"),
        (lambda: sign(KEY, 1, b"{}", stamp_ns=NOW - 2_000_000_000), "too_old"),
        (lambda: sign(KEY, 1, b"{}", stamp_ns=NOW + 2_000_000_000), "too_old"),
    ],
)
def test_bad_datagrams_are_refused(make: object, code: str) -> None:
    with pytest.raises(RefusalError) as info:
        verifier().verify(make())  # type: ignore[operator]
    assert info.value.code == code


def test_a_datagram_is_accepted_once_whoever_resends_it() -> None:
    v = verifier()
    first = sign(KEY, 10, b"{}", stamp_ns=NOW)
    v.verify(first)
    for _ in range(50):  # the address it comes from is not part of the check
        with pytest.raises(RefusalError) as info:
            v.verify(first)
        assert info.value.code == "replay"
    v.verify(sign(KEY, 9, b"{}", stamp_ns=NOW))  # another datagram (another signer's sequence)


def test_accepted_macs_are_forgotten_once_their_stamps_are_too_old() -> None:
    now = [NOW]
    v = Verifier(KEY, max_age_ms=1000, clock=lambda: now[0])
    for seq in range(100):
        v.verify(sign(KEY, seq, b"{}", stamp_ns=NOW))
    now[0] = NOW + 2_000_000_001  # two ages later: none of them could pass the age check
    v.verify(sign(KEY, 1000, b"{}", stamp_ns=now[0]))
    assert len(v._seen) == 1


def test_the_replay_cache_is_bounded() -> None:
    v = Verifier(KEY, max_age_ms=1000, clock=lambda: NOW, max_cached=3)
    for seq in range(3):
        v.verify(sign(KEY, seq, b"{}", stamp_ns=NOW))
    with pytest.raises(RefusalError) as info:
        v.verify(sign(KEY, 3, b"{}", stamp_ns=NOW))
    assert info.value.code == "replay_cache_full"
    assert len(v._seen) == 3


def test_the_signer_counts_up() -> None:
    signer = Signer(KEY)
    v = Verifier(KEY)
    for _ in range(3):
        assert v.verify(signer(b"{}")) == b"{}"


def test_key_file_mode_and_length(tmp_path: Path) -> None:
    key = tmp_path / "link.key"
    key.write_bytes(KEY + b"\n")
    os.chmod(key, 0o640)
    with pytest.raises(ConfigError, match=r"readable by group or others \(mode 640\); chmod 600"):
        load_key(key)
    os.chmod(key, 0o600)
    assert load_key(key) == KEY
    short = tmp_path / "short.key"
    short.write_bytes(b"abc")
    os.chmod(short, 0o600)
    with pytest.raises(ConfigError, match="at least 16 bytes"):
        load_key(short)
    with pytest.raises(ConfigError, match="cannot read"):
        load_key(tmp_path / "none.key")


@pytest.mark.parametrize("host", ["0.0.0.0", "192.0.2.10", "::", "vehicle-pc"])  # noqa: S104
def test_a_reachable_bind_needs_a_key(host: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(f'[link]\nudp_host = "{host}"\n', "car.toml")
    assert info.value.key == "link.udp_host"
    assert "set link.key_file" in str(info.value)


def test_loopback_needs_no_key_and_a_key_file_is_resolved(tmp_path: Path) -> None:
    assert parse_config('[link]\nudp_host = "::1"\n').link.key_file is None
    assert parse_config('[link]\nudp_host = "localhost"\n').link.udp_host == "localhost"
    config = parse_config(
        '[link]\nudp_host = "0.0.0.0"\nkey_file = "link.key"\n',
        "car.toml",
        base=tmp_path,
    )
    assert config.link.key_file == str(tmp_path / "link.key")
