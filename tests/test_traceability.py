"""docs/failure-analysis.md: every row names a test, and every test it names exists."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "failure-analysis.md"
REF = re.compile(r"`(tests/[\w/]+\.py)::(\w+(?:::\w+)?)`")


def rows() -> list[tuple[str, list[tuple[str, str]]]]:
    """Each table row's id and the tests it names."""
    found = []
    for line in DOC.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if not line.startswith("|") or cells[0] in ("#", "") or set(cells[0]) <= {"-"}:
            continue
        found.append((cells[0], REF.findall(cells[-1])))
    return found


def defined(path: Path) -> set[str]:
    """The test functions of a module, and ``Class::method`` for those of its classes."""
    tree = ast.parse(path.read_text())
    names = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            names.add(node.name)
        elif isinstance(node, ast.ClassDef):
            names.add(node.name)
            names |= {
                f"{node.name}::{n.name}"
                for n in node.body
                if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
            }
    return names


def test_the_document_covers_the_failure_analysis_and_the_designs() -> None:
    ids = [row for row, _ in rows()]
    assert ids[:15] == [f"FA-{i}" for i in range(1, 16)]  # the 15 mitigations
    assert {f"RI-{i}" for i in range(1, 9)} <= set(ids)
    assert {f"SM-{i}" for i in range(1, 7)} <= set(ids)
    assert len(ids) == len(set(ids))


def test_every_row_names_a_test_and_every_test_named_exists() -> None:
    missing = []
    for row, refs in rows():
        assert refs, f"{row} names no test"
        for file, name in refs:
            path = ROOT / file
            if not path.exists() or name not in defined(path):
                missing.append(f"{row}: {file}::{name}")
    assert not missing, missing
