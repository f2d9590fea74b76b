"""The README's example runs and says what it claims."""

from __future__ import annotations

import re
from pathlib import Path

from vigateway.messages import Gear
from vigateway.safety import StateMachineReport

README = Path(__file__).parent.parent / "README.md"


def test_readme_example() -> None:
    block = re.search(r"```python\n(.*?)```", README.read_text(), re.DOTALL)
    assert block is not None
    namespace: dict[str, object] = {}
    exec(compile(block[1], "README.md", "exec"), namespace)  # noqa: S102 (our own README)
    safe, sm = namespace["safe"], namespace["sm"]
    assert safe.control.longitudinal.acceleration == 3.0  # type: ignore[attr-defined]
    assert safe.state.gear == Gear.NO_COMMAND  # type: ignore[attr-defined]
    assert sm.reports() == (  # type: ignore[attr-defined]
        StateMachineReport.CLAMP_PAST_THRESHOLD,
        StateMachineReport.REMOVE_GEAR_COMMAND,
    )


def test_readme_test_command_is_what_ci_runs() -> None:
    ci = (README.parent / ".ci" / "run").read_text()
    readme = README.read_text()
    assert "make test" in readme
    commands = [
        line for line in ci.strip().splitlines() if not line.startswith(("#", "set ", "cd "))
    ]
    # The README's test command, as it gives it, then the real-time and kernel tiers it names.
    assert commands == [
        "make test",
        "make test-slow",
        "bash tests/kernel/install-vm.sh",
        "make test-kernel",
    ]
    assert "`make test-slow`" in readme
    assert "`make test-kernel`" in readme
