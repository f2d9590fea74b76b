"""Every counter the code increments is in vigateway.counters' list, and docs/counters.md is it."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

import vigateway
from vigateway.counters import COUNTERS, describe

PACKAGE = Path(vigateway.__file__).parent
SOURCES = [
    *sorted((PACKAGE / "node").glob("*.py")),
    PACKAGE / "link" / "server.py",
    PACKAGE / "ros2" / "link.py",
    PACKAGE / "platforms" / "dbc.py",
    PACKAGE / "bus.py",
]
# Names that reach a counter through a variable: the events and rejection reasons.
INDIRECT = {
    "bus_off_recovered",
    "bus_reopened",
    "dbw_dropped_out",
    "dbw_engage_refused",
    "emergency_requests",
    "emergency_cleared",
    "wrong_length",
    "bad_checksum",
    "bad_counter",
    "old_data",
    "out_of_order",
    "future_stamp",
    "driver_override",
    "fault_*",
}


def _incremented(path: Path) -> set[str]:
    """The names (literal, or an f-string's literal head + ``*``) a module adds to counts."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        targets = node.targets if isinstance(node, ast.Assign) else [getattr(node, "target", None)]
        if not isinstance(node, (ast.AugAssign, ast.Assign)):
            continue
        subscript = targets[0]
        if not isinstance(subscript, ast.Subscript):
            continue
        target = subscript.value
        holder = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if holder not in ("counts", "_counts"):
            continue
        key = subscript.slice
        if isinstance(key, ast.Constant) and isinstance(key.value, str):
            names.add(key.value)
        elif isinstance(key, ast.JoinedStr) and isinstance(key.values[0], ast.Constant):
            names.add(f"{key.values[0].value}*")
    return names


def _kept() -> set[str]:
    return set().union(*(_incremented(p) for p in SOURCES)) | INDIRECT


def test_every_counter_the_code_keeps_is_listed() -> None:
    kept = _kept()
    assert len(kept) > 40  # the scan sees the code
    assert (
        sorted(
            n
            for n in kept
            if n.replace("*", "_*").replace("__*", "_*") not in COUNTERS and describe(n) is None
        )
        == []
    )


def test_every_listed_counter_is_kept_somewhere() -> None:
    kept = {n.replace("*", "_*").replace("__*", "_*") for n in _kept()}
    assert sorted(set(COUNTERS) - kept) == []


@pytest.mark.parametrize(
    ("name", "family"), [("rejected_busy", "rejected_*"), ("tx_ok", "tx_*"), ("tx_prompt", None)]
)
def test_a_family_member_is_described_by_its_family(name: str, family: str | None) -> None:
    assert describe(name) == COUNTERS[family or name]


def test_docs_counters_is_the_list() -> None:
    text = (PACKAGE.parent / "docs" / "counters.md").read_text()
    rows = dict(re.findall(r"^\| `([a-z0-9_*]+)` \| (.+) \|$", text, re.MULTILINE))
    assert rows == COUNTERS
