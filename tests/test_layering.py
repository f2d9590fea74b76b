"""The layering rules: a pure safety core, and a light top-level import."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import vigateway

SAFETY = Path(vigateway.__file__).parent / "safety"
FORBIDDEN = {
    "asyncio",
    "can",
    "cantools",
    "logging",
    "structlog",
    "socket",
    "time",
    "datetime",
    "threading",
    "selectors",
    "os",
    "random",
    "numpy",
}
ALLOWED_VIGATEWAY = {"vigateway.messages", "vigateway.safety"}


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize("path", sorted(SAFETY.glob("*.py")), ids=lambda p: p.name)
def test_safety_core_is_pure(path: Path) -> None:
    for name in imported_modules(path):
        top = name.split(".")[0]
        assert top not in FORBIDDEN, f"{path.name} imports {name}"
        if top == "vigateway":
            assert any(name == a or name.startswith(a + ".") for a in ALLOWED_VIGATEWAY), name


def test_safety_core_imports_no_io_at_runtime() -> None:
    code = (
        "import sys, vigateway.safety, vigateway.messages;"
        "print(' '.join(sorted(m for m in ('asyncio', 'can', 'cantools', 'structlog', 'numpy')"
        " if m in sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
