"""Mutation testing of the safety core (mutmut): how many mutants the tests kill.

    pip install -e '.[mutation]'
    python bench/mutation.py          # or: make mutation

mutmut (configured in pyproject.toml, ``[tool.mutmut]``) mutates ``vigateway/safety/`` one
change at a time (an operator, a constant, a condition) and runs the tests of ``tests/safety``
that cover the mutated function; a mutant that no test notices survived. This prints the score
and the survivors by function (``mutmut show NAME`` shows one).

``--gate FILE`` (``make mutation-gate``, run by CI) fails on any mutant that survived and is not
listed in FILE as equivalent. A mutant is known by its function and the line it changes (the
removed and the added text), not by its number, so the list holds while other code changes::

    [[equivalent]]
    function = "vigateway.safety.supervisor.xǁSupervisorǁ__init__"
    removed = "self._fresh = False"
    added = "self._fresh = None"
    why = "only ever tested for truth"
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tomllib
from collections import Counter
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).parent.parent


def _mutmut(*args: str) -> str:
    """The venv's own mutmut, run in the project; its output."""
    mutmut = Path(sys.executable).parent / "mutmut"
    return subprocess.run(  # noqa: S603 (the venv's own mutmut)
        [str(mutmut), *args], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout


def change_of(name: str) -> tuple[str, str, str]:
    """A mutant's function, and the text of the line it removes and of the one it adds."""
    removed, added = [], []
    for line in _mutmut("show", name).splitlines():
        if line.startswith("-") and not line.startswith("---"):
            removed.append(line[1:].strip())
        elif line.startswith("+") and not line.startswith("+++"):
            added.append(line[1:].strip())
    return re.sub(r"__mutmut_\d+$", "", name), "\n".join(removed), "\n".join(added)


def gate(
    listed: Path,
    survivors: list[str],
    show: Callable[[str], tuple[str, str, str]] = change_of,
) -> int:
    """0 if every survivor is a listed equivalent; else print the new ones and return 1."""
    entries = tomllib.loads(listed.read_text())["equivalent"]
    for entry in entries:
        if not str(entry.get("why", "")).strip():
            print(f"{listed.name}: {entry['function']}: an equivalent mutant needs its reason")
            return 1
    known = {(e["function"], e["removed"], e["added"]) for e in entries}
    seen = set()
    new = []
    for name in survivors:
        change = show(name)
        seen.add(change)
        if change not in known:
            new.append((name, change))
    for function, removed, added in sorted(known - seen):
        print(f"listed, no longer surviving: {function}: {removed!r} -> {added!r}")
    for name, (_, removed, added) in new:
        print(f"NEW SURVIVOR {name}\n  - {removed}\n  + {added}")
    if new:
        print(
            f"{len(new)} surviving mutant(s) not in {listed.name}: add a test that kills each, "
            "or list it there with the reason it is equivalent"
        )
        return 1
    print(f"mutation gate: every survivor ({len(survivors)}) is a listed equivalent")
    return 0


def main() -> int:
    """Run mutmut, then print the score and the surviving mutants by function."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--gate", type=Path, help="fail on a survivor this file does not list")
    args = parser.parse_args()
    mutmut = Path(sys.executable).parent / "mutmut"
    # A run from scratch: mutmut keeps which tests cover which function from its last run,
    # and a function added since would count as covered by none.
    shutil.rmtree(ROOT / "mutants", ignore_errors=True)
    subprocess.run(  # noqa: S603 (ours)
        [str(mutmut), "run"], cwd=ROOT, check=False, stdout=subprocess.DEVNULL
    )
    out = _mutmut("results", "--all", "true")
    status = Counter[str]()
    survivors = Counter[str]()
    failing = []
    for line in out.splitlines():
        name, _, state = line.strip().rpartition(": ")
        if not name:
            continue
        status[state] += 1
        if state not in ("killed", "timeout", "skipped"):
            failing.append(name)
            survivors[re.sub(r"__mutmut_\d+$", "", name)] += 1
    tested = sum(status.values()) - status["skipped"]
    killed = status["killed"] + status["timeout"]
    print(f"mutants: {sum(status.values())}, {dict(status)}")
    print(f"killed: {killed} of {tested} = {100 * killed / max(tested, 1):.1f} %")
    for name, n in survivors.most_common():
        print(f"  {n:3d} {name}")
    if args.gate is not None:
        return gate(args.gate, failing)
    return 0


if __name__ == "__main__":
    sys.exit(main())
