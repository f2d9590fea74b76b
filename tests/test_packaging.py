"""The package as a user installs it: the wheel carries the DBC and the mappings, and runs."""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest
import vigateway.dbc

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_the_package_list_names_every_package_of_the_tree() -> None:
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    on_disk = {
        ".".join(p.relative_to(ROOT).parts)
        for p in (ROOT / "vigateway").rglob("*")
        if p.is_dir() and p.name != "__pycache__" and any(p.iterdir())
    }
    assert listed == on_disk | {"vigateway", "vigateway.dbc"}
    assert PYPROJECT["tool"]["setuptools"]["package-dir"] == {"vigateway.dbc": "dbc"}


def test_an_editable_install_reads_the_top_level_dbc() -> None:
    # The source tree's dbc/ is vigateway.dbc (a wheel installs it there).
    assert Path(vigateway.dbc.__file__).resolve().parent == ROOT / "dbc"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    offline = ["--quiet", "--no-deps", "--no-build-isolation", "--wheel-dir", str(out)]
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", *offline, str(ROOT)],
        check=True,
        capture_output=True,
    )
    (built,) = out.glob("vigateway-*.whl")
    return built


def test_the_wheel_carries_the_dbc_and_the_mappings(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "vigateway/dbc/vigateway_dbw.dbc" in names
    assert "vigateway/dbc/README.md" in names
    assert "vigateway/platforms/mappings/reference.toml" in names
    assert "vigateway/platforms/mappings/raptor.toml" in names
    assert "vigateway/py.typed" in names
    assert not [n for n in names if n.startswith(("tests/", "bench/", "dbc/"))]


def test_the_installed_wheel_checks_the_sim_config(wheel: Path, tmp_path: Path) -> None:
    # A fresh venv with the wheel alone; its dependencies are this environment's (a .pth), so
    # the check needs no network and sees nothing of the source tree.
    fresh = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(fresh)], check=True)
    python = fresh / "bin" / "python"
    purelib = Path(
        subprocess.run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    )
    pip = [sys.executable, "-m", "pip", "--python", str(python)]
    subprocess.run(
        [*pip, "install", "--quiet", "--no-deps", "--no-index", str(wheel)],
        check=True,
        capture_output=True,
    )
    (purelib / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = subprocess.run(
        [str(python), "-c", "import vigateway.dbc; print(vigateway.dbc.__file__)"],
        cwd=tmp_path,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    assert where.startswith(str(purelib))
    out = subprocess.run(
        [str(fresh / "bin" / "vigateway"), "check", "--config", str(ROOT / "configs" / "sim.toml")],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    assert f"dbc: {purelib / 'vigateway' / 'dbc' / 'vigateway_dbw.dbc'}" in out.stdout
