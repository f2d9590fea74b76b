"""The compiled encoding plans and the held payloads against cantools.

A plan must give ``Message.encode(strict=True)``'s bytes for every input, or refuse where cantools
refuses; a codec with its plan and its held payload must send what the same codec sends through
cantools alone, for any sequence of commands.
"""

from __future__ import annotations

import math

import cantools
import pytest
from cantools.database.can import Message, Signal
from cantools.database.conversion import BaseConversion
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.platforms.rig import RAPTOR_DBC, ROOT
from vigateway.platforms.mapping import MessageCodec, load_mapping
from vigateway.platforms.mapping.codec import EncodeMismatchError
from vigateway.platforms.mapping.encoding import EncodePlan, PlanRefusedError

REFUSED = (cantools.database.EncodeError, ValueError, KeyError, OverflowError)


def _mask(order: str, first: int, length: int, size: int) -> int:
    """The bits a signal takes, in the frame read little-endian."""
    if order == "little_endian":
        return ((1 << length) - 1) << first
    bits = ((1 << length) - 1) << (8 * size - first - length)
    return int.from_bytes(bits.to_bytes(size, "big"), "little")


@st.composite
def messages(draw: st.DrawFn) -> Message:
    """A message of random non-overlapping signals: both byte orders, signed, float, scaled."""
    size = draw(st.integers(1, 8))
    taken = 0
    signals = []
    for k in range(draw(st.integers(1, 6))):
        order = draw(st.sampled_from(["little_endian", "big_endian"]))
        is_float = draw(st.integers(0, 9)) == 0 and size * 8 >= 32
        length = draw(st.sampled_from([32, 64] if size == 8 else [32])) if is_float else None
        length = length or draw(st.integers(1, min(64, 8 * size)))
        first = draw(st.integers(0, 8 * size - length))  # Intel: its LSB; Motorola: its MSB
        bits = _mask(order, first, length, size)
        if taken & bits:
            continue
        taken |= bits
        start = first if order == "little_endian" else 8 * (first // 8) + 7 - first % 8
        scale = 1.0 if is_float else draw(st.sampled_from([1, 1, 0.5, 0.1, 0.001, 2, -0.25]))
        offset = 0.0 if is_float else draw(st.sampled_from([0, 0, -100, 3.5]))
        choices = {0: "zero", 3: "three"} if draw(st.booleans()) and not is_float else None
        bound = draw(st.none() | st.floats(-1e4, 1e4))
        signals.append(
            Signal(
                f"s{k}",
                start=start,
                length=length,
                byte_order=order,
                is_signed=draw(st.booleans()) and not is_float,
                conversion=BaseConversion.factory(
                    scale=scale, offset=offset, choices=choices, is_float=is_float
                ),
                minimum=None if bound is None else min(bound, bound + 50 * abs(scale)),
                maximum=None if bound is None else bound + 50 * abs(scale),
            )
        )
    return Message(0x123, "M", size, signals or [Signal("only", 0, 1)], strict=True)


def _values(draw: st.DrawFn, message: Message) -> dict[str, float]:
    out = {}
    for s in message.signals:
        if s.is_float:
            out[s.name] = draw(st.floats(allow_nan=True, allow_infinity=True))
            continue
        lo, hi = (
            (-(2 ** (s.length - 1)), 2 ** (s.length - 1) - 1)
            if s.is_signed
            else (0, 2**s.length - 1)
        )
        raw = draw(st.integers(lo - 2, hi + 2) | st.sampled_from([0, 3]))
        jitter = draw(st.sampled_from([0.0, 0.0, 0.3, -0.5, 0.5, 1e-9]))
        value = (raw + jitter) * s.scale + s.offset
        out[s.name] = math.nan if draw(st.integers(0, 60)) == 0 else value
    return out


def _both(message: Message, values: dict[str, float]) -> tuple[object, object]:
    plan = EncodePlan.compile(message, message.signals, {})
    assert plan is not None
    try:
        want: object = bytes(message.encode(values, scaling=True, strict=True))
    except REFUSED:
        want = "refused"
    try:
        got: object = plan.encode(values)
    except (PlanRefusedError, ValueError, OverflowError):
        got = "refused"
    return got, want


@settings(max_examples=600, deadline=None)
@given(st.data())
def test_a_plan_encodes_what_cantools_encodes_or_refuses_what_it_refuses(
    data: st.DataObject,
) -> None:
    message = data.draw(messages())
    values = _values(data.draw, message)
    got, want = _both(message, values)
    assert got == want, (message.signals, values)


def test_a_plan_refuses_missing_extra_and_another_branchs_signals() -> None:
    a, b = Signal("a", 0, 8), Signal("b", 8, 8)
    message = Message(1, "M", 2, [a, b], strict=True)
    plan = EncodePlan.compile(message, [a, b], {"a": 1.0})
    assert plan is not None
    assert plan.encode({"a": 1.0, "b": 2.0}) == b"\x01\x02"
    for bad in (
        {"a": 1.0},
        {"a": 1.0, "b": 2.0, "c": 0.0},
        {"a": 1.0, "c": 0.0},
        {"a": 2.0, "b": 0.0},
    ):
        with pytest.raises(PlanRefusedError):
            plan.encode(bad)


def test_no_plan_where_cantools_must_encode() -> None:
    a = Signal("a", 0, 8)
    assert EncodePlan.compile(Message(1, "M", 1, [a]), [], {}) is None
    assert EncodePlan.compile(Message(1, "M", 1, [a]), [a, Signal("b", 4, 8)], {}) is None
    assert EncodePlan.compile(Message(1, "M", 1, [a]), [Signal("c", 4, 8)], {}) is None
    odd = Signal("f", 0, 16, conversion=BaseConversion.factory(1, 0, is_float=True))
    assert EncodePlan.compile(Message(1, "M", 2, [a]), [odd], {}) is None


MAPPINGS = ROOT / "vigateway" / "platforms" / "mappings"


def _codecs(held: bool) -> list[MessageCodec]:
    codecs = list(load_mapping(MAPPINGS / "reference.toml").tx)
    if RAPTOR_DBC.exists():
        codecs += load_mapping(MAPPINGS / "raptor.toml", dbc=RAPTOR_DBC).tx
    if not held:
        for c in codecs:
            c._plan = None
            c._hold = False
    return codecs


PLANNED, CANTOOLS = _codecs(held=True), _codecs(held=False)


def test_every_sent_message_of_the_mappings_has_a_plan_and_a_held_payload() -> None:
    assert all(c._plan is not None and c._hold for c in PLANNED)


NUMBERS = st.floats(-50, 50) | st.sampled_from([0.0, 1.0, -1.0, 1e9, -1e9, math.inf, math.nan])
ENUMS = {b.target for c in PLANNED for b in c.bindings if b.conversion.codes is not None}
TARGETS = sorted({b.target for c in PLANNED for b in c.bindings})


@st.composite
def commands(draw: st.DrawFn) -> dict[str, float]:
    """A command's fields as the codecs get them: enum fields whole, numbers anything."""
    out = {}
    for target in draw(st.sets(st.sampled_from(TARGETS))):
        number = st.integers(-2, 8).map(float) if target in ENUMS else NUMBERS
        out[target] = draw(number)
    return out


@settings(max_examples=300, deadline=None)
@given(
    which=st.integers(0, len(PLANNED) - 1),
    steps=st.lists(
        st.tuples(
            commands(),
            st.booleans(),
            st.integers(0, 300),
        ),
        min_size=1,
        max_size=8,
    ),
)
def test_a_held_payload_sends_what_cantools_sends(
    which: int, steps: list[tuple[dict[str, float], bool, int]]
) -> None:
    planned, plain = PLANNED[which], CANTOOLS[which]
    for values, enable, counter in [*steps, *steps]:  # each again: from the held payload
        try:
            want: object = plain.encode(values, enable=enable, counter=counter)
        except EncodeMismatchError:
            want = "mismatch"
        try:
            got: object = planned.encode(values, enable=enable, counter=counter)
        except EncodeMismatchError:
            got = "mismatch"
        assert got == want, (planned.name, values, enable, counter)
