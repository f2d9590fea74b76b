"""Mutation testing of the safety core (mutmut): how many mutants the tests kill.

    pip install -e '.[mutation]'
    python bench/mutation.py          # or: make mutation

mutmut (configured in pyproject.toml, ``[tool.mutmut]``) mutates ``vigateway/safety/`` one
change at a time (an operator, a constant, a condition) and runs the tests of ``tests/safety``
that cover the mutated function; a mutant that no test notices survived. This prints the score
and the survivors by function (``mutmut show NAME`` shows one).
"""

from __future__ import annotations

import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).parent.parent


def main() -> int:
    """Run mutmut, then print the score and the surviving mutants by function."""
    mutmut = Path(sys.executable).parent / "mutmut"
    run = [str(mutmut), "run"]
    subprocess.run(run, cwd=ROOT, check=False, stdout=subprocess.DEVNULL)  # noqa: S603 (ours)
    out = subprocess.run(  # noqa: S603 (the venv's own mutmut)
        [str(mutmut), "results", "--all", "true"],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    status = Counter[str]()
    survivors = Counter[str]()
    for line in out.splitlines():
        name, _, state = line.strip().rpartition(": ")
        if not name:
            continue
        status[state] += 1
        if state == "survived":
            survivors[re.sub(r"__mutmut_\d+$", "", name)] += 1
    tested = sum(status.values()) - status["skipped"]
    killed = status["killed"] + status["timeout"]
    print(f"mutants: {sum(status.values())}, {dict(status)}")
    print(f"killed: {killed} of {tested} = {100 * killed / max(tested, 1):.1f} %")
    for name, n in survivors.most_common():
        print(f"  {n:3d} {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
