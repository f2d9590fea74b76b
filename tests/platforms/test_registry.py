"""The platform registry: built-ins by name, third-party platforms through entry points."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from vigateway.errors import ConfigError
from vigateway.messages import ViFeature
from vigateway.platforms.builtin import RaptorPlatform, ReferencePlatform
from vigateway.platforms.interface import PlatformInterface
from vigateway.platforms.registry import available_platforms, get_platform, register_platform


def test_builtins_by_name() -> None:
    assert get_platform("reference") is ReferencePlatform
    assert get_platform("raptor") is RaptorPlatform
    assert {"dbc", "raptor", "reference"} <= set(available_platforms())
    assert ReferencePlatform.supported_features == frozenset(ViFeature)
    assert ViFeature.HAND_BRAKE not in RaptorPlatform.supported_features


def test_unknown_name_suggests() -> None:
    with pytest.raises(
        ConfigError, match=r"unknown platform 'refrence' \(did you mean 'reference'"
    ):
        get_platform("refrence")


def test_a_name_is_registered_once() -> None:
    with pytest.raises(ValueError, match="already registered"):
        register_platform("reference")(RaptorPlatform)


def _install_entry_point(tmp_path: Path, module: str, body: str, target: str) -> None:
    (tmp_path / f"{module}.py").write_text(textwrap.dedent(body))
    dist = tmp_path / f"{module}-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module}\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(f"[vigateway.platforms]\n{module} = {target}\n")


def test_entry_point_platform_is_found_by_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _install_entry_point(
        tmp_path,
        "fakecar",
        """
        from vigateway.platforms.dbc import DbcPlatform

        class FakeCar(DbcPlatform):
            default_mapping = "platforms/mappings/reference.toml"
        """,
        "fakecar:FakeCar",
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "fakecar" in available_platforms()
    cls = get_platform("fakecar")
    assert cls.__name__ == "FakeCar"
    assert issubclass(cls, PlatformInterface)
    assert cls.name == "fakecar"
    platform = cls.create(lambda frame: None)
    assert platform.features() == ReferencePlatform.supported_features


def test_broken_entry_points_are_config_errors(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _install_entry_point(tmp_path, "notacar", "class NotACar:\n    pass\n", "notacar:NotACar")
    _install_entry_point(tmp_path, "brokencar", "raise ImportError('no')\n", "brokencar:X")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ConfigError, match="is not a PlatformInterface"):
        get_platform("notacar")
    with pytest.raises(ConfigError, match="failed to load: no"):
        get_platform("brokencar")


def test_import_vigateway_imports_no_platform_module() -> None:
    code = (
        "import sys, vigateway, vigateway.platforms, vigateway.safety, vigateway.messages\n"
        "print([m for m in sys.modules if m.startswith('vigateway.platforms.')])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
