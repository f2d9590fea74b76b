"""The compiled decoder equals cantools (``decode_choices=False``) on every frame: the cantools
test DBCs with random frames, the opendbc DBCs with real candump logs, and random DBCs."""

from __future__ import annotations

import glob
import random
from pathlib import Path

import can
import cantools
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vigateway.replay.candump import read_candump
from vigateway.replay.columns import batch_of
from vigateway.replay.compiled import Decoder

from .exact import compare

REALDATA = Path(__file__).resolve().parents[3] / "shared" / "realdata"
CANTOOLS_DBC = REALDATA / "cantools_tests" / "dbc"
HONDA = "cantools_patched/honda_civic_hatchback_ex_2017_can_generated.patched.dbc"
HYUNDAI = "cantools_patched/hyundai_can_generated.patched.dbc"
PAIRS = [  # the pairs the real data's README lists as decoding
    ("honda_civic_typeR_2019__turnonanddrive.log", HONDA),
    ("honda_civic_typeR_2019__candump-2023-01-19_131743.log", HONDA),
    ("genesis_sedan__brakeAndPRND.log", HYUNDAI),
    ("genesis_sedan__turnedSteeringWheel.log", HYUNDAI),
    ("hyundai_kona__turnonlog.log", HYUNDAI),
    ("toyota_yaris_2009__steering.log", "toyota_nodsu_pt_generated.dbc"),
    ("mazda3__turnthewheel.log", "mazda_3_2019.dbc"),
]


def _need(path: Path) -> None:
    if not path.exists():
        pytest.skip(f"{path} is absent (the shared real data is not on this machine)")


def _dbcs() -> list[str]:
    files = sorted(glob.glob(str(CANTOOLS_DBC / "*.dbc")) + glob.glob(str(CANTOOLS_DBC / "*.DBC")))
    return [Path(f).name for f in files] or ["(absent)"]


@pytest.mark.parametrize("name", _dbcs())
def test_every_cantools_test_dbc_with_random_frames(name: str) -> None:
    _need(CANTOOLS_DBC / name)
    try:
        db = cantools.database.load_file(str(CANTOOLS_DBC / name), strict=False)
    except Exception as err:  # the fixtures cantools itself refuses
        pytest.skip(f"cantools does not load {name}: {err}")
    rng = random.Random(name)  # noqa: S311 (test data)
    frames = []
    for m in db.messages:
        for _ in range(40):
            n = max(0, m.length + rng.choice([0, 0, 0, 0, 0, 1, -1]))
            data = bytes(rng.getrandbits(8) for _ in range(n))
            ext = m.is_extended_frame
            frames.append(
                can.Message(arbitration_id=m.frame_id, is_extended_id=ext, data=data, is_fd=n > 8)
            )
    compare(db, frames)


@pytest.mark.parametrize(("log", "dbc"), PAIRS)
def test_real_logs_with_opendbc(log: str, dbc: str) -> None:
    log_path, dbc_path = REALDATA / "candump_real" / log, REALDATA / "opendbc" / dbc
    _need(log_path)
    _need(dbc_path)
    db = cantools.database.load_file(str(dbc_path), strict=False)
    frames = [
        can.Message(
            timestamp=float(b.t[i]),
            arbitration_id=int(b.arbitration_id[i]),
            is_extended_id=bool(b.is_extended[i]),
            data=bytes(b.data[i, : b.length[i]]),
        )
        for b in read_candump(log_path)
        for i in range(len(b))
    ]
    assert compare(db, frames) > 0


# --- random DBCs -------------------------------------------------------------------------------

_SCALES = [1, 2, -3, 0.1, 0.05, 0.001, 0.5, -0.25, 1e-7, 3.0]
_OFFSETS = [0, 5, -40, 0.5, 1000, -0.125, 1e6]


@st.composite
def _layout(draw: st.DrawFn) -> tuple[str, int]:
    """A DBC with one message: random signals packed without overlap, either byte order."""
    length = draw(st.integers(1, 8))
    used: set[int] = set()
    lines, valtypes = [], []
    for k in range(draw(st.integers(1, 8))):
        big = draw(st.booleans())
        kind = draw(st.sampled_from(["int", "int", "int", "float32", "float64"]))
        n = {"float32": 32, "float64": 64}.get(kind) or draw(st.integers(1, min(64, 8 * length)))
        if n > 8 * length:
            continue
        q = draw(st.integers(0, 8 * length - n))
        # Bits as byte * 8 + bit: Intel runs upward from q, Motorola from q's byte MSB-first.
        bits = (
            {(p // 8) * 8 + (7 - p % 8) for p in range(q, q + n)} if big else set(range(q, q + n))
        )
        if bits & used:
            continue
        used |= bits
        start = (q // 8) * 8 + (7 - q % 8) if big else q
        signed = "-" if draw(st.booleans()) else "+"
        scale = draw(st.sampled_from(_SCALES))
        offset = draw(st.sampled_from(_OFFSETS))
        order = 0 if big else 1
        lines.append(f' SG_ S{k} : {start}|{n}@{order}{signed} ({scale},{offset}) [0|0] "" X')
        if kind != "int":
            valtypes.append(f"SIG_VALTYPE_ 100 S{k} : {1 if n == 32 else 2};")
    body = "\n".join(lines)
    text = f'VERSION ""\nBU_: X\nBO_ 100 M: {length} X\n{body}\n\n' + "\n".join(valtypes) + "\n"
    return text, length


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_layout(), st.lists(st.binary(min_size=0, max_size=9), min_size=1, max_size=20))
def test_random_dbcs_with_random_frames(layout: tuple[str, int], payloads: list[bytes]) -> None:
    text, length = layout
    try:
        db = cantools.database.load_string(text, "dbc", strict=False)
    except Exception:  # a layout cantools will not take is not a test case
        return
    frames = [
        can.Message(arbitration_id=100, is_extended_id=False, data=p, is_fd=len(p) > 8)
        for p in payloads
    ]
    frames += [
        can.Message(
            arbitration_id=100, is_extended_id=False, data=p.ljust(length, b"\xff")[:length]
        )
        for p in payloads
    ]
    compare(db, frames)


# --- ids: standard, extended, unknown, in one batch ------------------------------------------


@st.composite
def _ids_and_frames(draw: st.DrawFn) -> tuple[str, list[can.Message]]:
    """A DBC of standard and extended messages, and frames of their ids and of others.

    Extended ids at or below 0x7FF, standard frames with ids above it (cantools reads those as
    extended), ids next to the known ones: every path of the lookup.
    """
    standard = draw(st.lists(st.integers(0, 0x7FF), max_size=4, unique=True))
    extended = draw(st.lists(st.integers(0, 0x1FFFFFFF), max_size=4, unique=True))
    messages = [(i, False) for i in standard] + [(i, True) for i in extended]
    lines = [
        f'BO_ {i | (0x80000000 if ext else 0)} M{k}: 8 X\n SG_ S{k} : 0|16@1+ (1,{k}) [0|0] "" X'
        for k, (i, ext) in enumerate(messages)
    ]
    text = 'VERSION ""\nBU_: X\n' + "\n\n".join(lines) + "\n"
    near = [i + d for i, _ in messages for d in (-1, 1) if 0 <= i + d <= 0x1FFFFFFF]
    ident = st.sampled_from([i for i, _ in messages] + near) if messages else st.just(0)
    frame = st.builds(
        lambda i, ext, data: can.Message(arbitration_id=i, is_extended_id=ext, data=data),
        ident | st.integers(0, 0x1FFFFFFF),
        st.booleans(),
        st.binary(min_size=8, max_size=8),
    )
    return text, draw(st.lists(frame, min_size=1, max_size=40))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_ids_and_frames())
def test_frames_find_their_message_as_cantools_does(
    case: tuple[str, list[can.Message]],
) -> None:
    text, frames = case
    db = cantools.database.load_string(text, "dbc", strict=False)
    compare(db, frames)
    decoder = Decoder(db)
    decoder.decode(batch_of(frames))
    unknown = 0
    for f in frames:
        try:
            db.get_message_by_frame_id(f.arbitration_id, f.is_extended_id)
        except KeyError:
            unknown += 1
    assert decoder.counts["unknown_id"] == unknown
