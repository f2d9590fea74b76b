"""CI's mutation gate: a survivor it does not list fails the run; a listed one, with its reason,
passes; the list holds while other code moves (a mutant is known by its change, not its number).
"""

from __future__ import annotations

import importlib.util
import tomllib
from pathlib import Path

import pytest

_SCRIPT = Path(__file__).resolve().parents[1] / "bench" / "mutation.py"
_SPEC = importlib.util.spec_from_file_location("mutation", _SCRIPT)
assert _SPEC is not None
assert _SPEC.loader is not None
mutation = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(mutation)

LISTED = """
[[equivalent]]
function = "vigateway.safety.filters.xǁLowPassFilterǁupdate"
removed = "if dt_ns <= 0:"
added = "if dt_ns < 0:"
why = "a sample at the same stamp has zero weight either way"
"""

CHANGES = {
    "vigateway.safety.filters.xǁLowPassFilterǁupdate__mutmut_9": (
        "vigateway.safety.filters.xǁLowPassFilterǁupdate",
        "if dt_ns <= 0:",
        "if dt_ns < 0:",
    ),
    "vigateway.safety.filters.xǁLowPassFilterǁupdate__mutmut_12": (  # renumbered, same change
        "vigateway.safety.filters.xǁLowPassFilterǁupdate",
        "if dt_ns <= 0:",
        "if dt_ns < 0:",
    ),
    "vigateway.safety.envelope.xǁEnvelopeǁ_speed__mutmut_1": (
        "vigateway.safety.envelope.xǁEnvelopeǁ_speed",
        'bounds.cap(-top, top, "speed_limit")',
        'bounds.cap(-top, top, "XXspeed_limitXX")',
    ),
}


@pytest.fixture
def listed(tmp_path: Path) -> Path:
    path = tmp_path / "equivalent_mutants.toml"
    path.write_text(LISTED)
    return path


def test_listed_survivors_pass_whatever_their_number(
    listed: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    names = list(CHANGES)[:2]
    assert mutation.gate(listed, names, show=CHANGES.__getitem__) == 0
    assert "every survivor (2) is a listed equivalent" in capsys.readouterr().out


def test_a_new_survivor_fails_the_gate(listed: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert mutation.gate(listed, list(CHANGES), show=CHANGES.__getitem__) == 1
    out = capsys.readouterr().out
    assert "NEW SURVIVOR vigateway.safety.envelope.xǁEnvelopeǁ_speed__mutmut_1" in out
    assert '+ bounds.cap(-top, top, "XXspeed_limitXX")' in out


def test_an_equivalent_without_its_reason_fails(tmp_path: Path) -> None:
    path = tmp_path / "equivalent_mutants.toml"
    path.write_text(
        LISTED.replace('why = "a sample at the same stamp has zero weight either way"', 'why = ""')
    )
    assert mutation.gate(path, [], show=CHANGES.__getitem__) == 1


def test_the_checked_in_list_gives_every_entry_its_reason() -> None:
    path = Path(__file__).parent / "safety" / "equivalent_mutants.toml"
    entries = tomllib.loads(path.read_text())["equivalent"]
    assert entries
    for entry in entries:
        assert set(entry) == {"function", "removed", "added", "why"}
        assert entry["function"].startswith("vigateway.safety.")
        assert len(entry["why"]) > 10
    keys = [(e["function"], e["removed"], e["added"]) for e in entries]
    assert len(keys) == len(set(keys))
