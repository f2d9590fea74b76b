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


def _runtime_imports(path: Path) -> set[str]:
    """What a module imports when it runs (not what it names for the type checker only)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) == "TYPE_CHECKING":
            node.body = []
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_the_node_core_is_pure() -> None:
    """The node's decisions: no event loop, sockets, bus, clock or thread of their own."""
    imported = _runtime_imports(SAFETY.parent / "node" / "core.py")
    tops = {name.split(".")[0] for name in imported}
    assert not tops & (FORBIDDEN - {"logging", "structlog"}), tops
    ours = {name for name in imported if name.startswith("vigateway.")}
    allowed = ("vigateway.messages", "vigateway.safety", "vigateway.config", "vigateway.errors")
    assert all(name.startswith(allowed) or name == "vigateway.platforms.interface" for name in ours)


def test_safety_core_imports_no_io_at_runtime() -> None:
    code = (
        "import sys, vigateway.safety, vigateway.messages;"
        "print(' '.join(sorted(m for m in ('asyncio', 'can', 'cantools', 'structlog', 'numpy')"
        " if m in sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


# --- the package order and no import cycles ---------------------------------------------------

PACKAGE = SAFETY.parent
LAYERS: dict[str, int] = {
    # the command line, over everything
    "__main__": 10,
    "cli": 9,
    # the running node: the gateway task group, the system that assembles it
    "node": 8,
    # the platforms' users: the simulated vehicle, log replay, the command link
    "sim": 7,
    "replay": 7,
    "link": 7,
    "ros2": 7,
    # vehicles: the interface, the registry, DBC + mapping platforms
    "platforms": 6,
    # configuration (it holds the safety core's settings); the status as diagnostics
    "config": 5,
    "diagnostics": 5,
    # the pure core, then the messages it speaks
    "safety": 4,
    "messages": 3,
    # leaves every layer may use: typed TOML files, safe file reading, python-can's edge,
    # logging set-up, the error tree
    "settings_files": 2,
    "small_files": 1,
    "bus": 1,
    "log": 1,
    "counters": 0,
    "errors": 0,
    "vigateway": 0,
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _unit(module: str) -> str:
    """The layer unit of a module: its subpackage, or its own name at the top."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _runtime_imports(path: Path) -> set[str]:
    """The vigateway modules a module imports, anywhere in it but under ``if TYPE_CHECKING``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    skipped: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skipped.update(id(n) for child in node.body for n in ast.walk(child))
    modules = {_module_name(p) for p in PACKAGE.rglob("*.py")}
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            # ``from a import b``: the module a.b if there is one, else a (b is a name in it).
            subs = [f"{node.module}.{alias.name}" for alias in node.names]
            names = [s for s in subs if s in modules] or [node.module]
            if len(names) < len(subs):
                names.append(node.module)
        out.update(n for n in names if n in modules and n != "vigateway")
    out.discard(_module_name(path))
    return out


GRAPH = {_module_name(p): _runtime_imports(p) for p in sorted(PACKAGE.rglob("*.py"))}


def test_every_unit_has_a_layer() -> None:
    assert {_unit(m) for m in GRAPH} <= set(LAYERS)


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_imports_go_down_the_layers(module: str) -> None:
    mine = LAYERS[_unit(module)]
    for target in sorted(GRAPH[module]):
        theirs = LAYERS[_unit(target)]
        same = _unit(target) == _unit(module)
        assert same or theirs < mine, f"{module} (layer {mine}) imports {target} ({theirs})"


def test_no_import_cycles() -> None:
    # Every module's imports, followed to the end, never lead back to it (lazy imports too).
    done: set[str] = set()

    def visit(module: str, path: list[str]) -> None:
        if module in path:
            cycle = " -> ".join([*path[path.index(module) :], module])
            raise AssertionError(f"import cycle: {cycle}")
        if module in done:
            return
        for target in sorted(GRAPH.get(module, ())):
            visit(target, [*path, module])
        done.add(module)

    for module in sorted(GRAPH):
        visit(module, [])
