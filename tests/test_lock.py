"""The locks in requirements/ agree with pyproject.toml, carry hashes, and are what is installed.

Each lock names the extras it was compiled for in its own header (pip-compile writes the command
line there), so the check needs no list of its own: every requirement of those extras (and the
runtime ones) is pinned in the lock at a version its specifier admits. A dependency added to
pyproject.toml without ``make lock``, or a bound raised past the pin, fails here.
"""

from __future__ import annotations

import re
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
LOCKS = sorted((ROOT / "requirements").glob("*.txt"))
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)")


def pins(lock: Path) -> dict[str, tuple[Version, list[str]]]:
    """Every package of a lock: its exact version and its hashes."""
    found: dict[str, tuple[Version, list[str]]] = {}
    name = ""
    for line in lock.read_text().splitlines():
        if match := PIN.match(line):
            name = canonicalize_name(match[1])
            found[name] = (Version(match[2]), [])
        elif (hashed := line.strip()).startswith("--hash=sha256:") and name:
            found[name][1].append(hashed.removeprefix("--hash=sha256:").rstrip(" \\"))
    return found


def extras_of(lock: Path) -> list[str]:
    """The extras the lock's header says it was compiled for."""
    header = next(
        line for line in lock.read_text().splitlines() if line.startswith("#    pip-compile ")
    )
    assert "pyproject.toml" in header, f"{lock.name}: not compiled from pyproject.toml"
    return re.findall(r"--extra[= ](\S+)", header)


def wanted(extras: list[str]) -> list[Requirement]:
    """The requirements of the runtime and the extras, for this interpreter."""
    lines = list(PYPROJECT["dependencies"])
    for extra in extras:
        lines += PYPROJECT["optional-dependencies"][extra]
    reqs = [Requirement(line) for line in lines]
    return [r for r in reqs if r.marker is None or r.marker.evaluate({"extra": ""})]


def test_there_are_the_three_locks() -> None:
    assert [p.name for p in LOCKS] == ["dev.txt", "ros2.txt", "vehicle.txt"]
    assert extras_of(ROOT / "requirements" / "vehicle.txt") == []
    assert extras_of(ROOT / "requirements" / "ros2.txt") == ["ros2"]


def test_the_dev_lock_holds_every_extra_the_make_targets_and_ci_install() -> None:
    # fuzz (atheris) is run by hand only (bench/fuzz.py); every other extra is in CI's venv.
    assert set(extras_of(ROOT / "requirements" / "dev.txt")) == set(
        PYPROJECT["optional-dependencies"]
    ) - {"ros2", "fuzz"}


@pytest.mark.parametrize("lock", LOCKS, ids=lambda p: p.name)
def test_every_requirement_is_pinned_within_its_bounds_with_hashes(lock: Path) -> None:
    pinned = pins(lock)
    for req in wanted(extras_of(lock)):
        name = canonicalize_name(req.name)
        assert name in pinned, f"{lock.name} lacks {req.name}: make lock"
        version, _ = pinned[name]
        assert req.specifier.contains(version, prereleases=True), (
            f"{lock.name} pins {name}=={version}, pyproject.toml asks {req}: make lock"
        )
    for name, (_, hashes) in pinned.items():
        assert hashes, f"{lock.name}: {name} has no hash"
        assert all(re.fullmatch(r"[0-9a-f]{64}", h) for h in hashes), name


@pytest.mark.parametrize("lock", LOCKS, ids=lambda p: p.name)
def test_the_lock_pins_the_build_backend(lock: Path) -> None:
    # The package installs with --no-build-isolation: its build backend comes from the lock.
    backend = Requirement(
        tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]["requires"][0]
    )
    version, _ = pins(lock)[canonicalize_name(backend.name)]
    assert backend.specifier.contains(version)


def test_the_environment_holds_the_dev_lock_exactly() -> None:
    # The venv `make` builds is the lock: the mypy that checks the code is the locked one.
    pinned = pins(ROOT / "requirements" / "dev.txt")
    installed = {canonicalize_name(d.metadata["Name"]): d.version for d in metadata.distributions()}
    differ = {
        name: (str(version), installed[name])
        for name, (version, _) in pinned.items()
        if name in installed and Version(installed[name]) != version
    }
    assert not differ, f"installed versions differ from requirements/dev.txt: {differ}"
    missing = sorted(set(pinned) - set(installed))
    assert not missing, f"locked but not installed: {missing}"
