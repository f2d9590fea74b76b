"""The README's example runs and says what it claims."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import can.cli

from vigateway.cli import build_parser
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
    # The README's test command, as it gives it, then the real-time, kernel and systemd tiers.
    assert commands == [
        "make test",
        "make test-slow",
        "make mutation-gate",
        "bash tests/kernel/install-vm.sh",
        "make test-kernel",
        "make test-systemd",
    ]
    assert "`make test-slow`" in readme
    assert "`make mutation-gate`" in readme
    assert "`make test-kernel`" in readme
    assert "`make test-systemd`" in readme


def _synopsis() -> dict[str, set[str]]:
    """The options each subcommand's lines of the README's synopsis name, by subcommand."""
    text = README.read_text().split("## Command line", 1)[1]
    block = text.split("```\n", 2)[1]
    found: dict[str, set[str]] = {}
    command = ""
    for line in block.splitlines():
        if line.startswith("vigateway "):
            words = line.split()[1:]
            command = " ".join(w for w in words[:2] if re.fullmatch(r"[a-z]+", w))
            found.setdefault(command, set())
        options = set(re.findall(r"(?<![\w-])(--?[a-z][a-z0-9-]*)", line))
        if "BUS OPTIONS" in line:
            options.add("BUS OPTIONS")
        found[command] |= options
    return found


def _commands(
    parser: argparse.ArgumentParser, prefix: str = ""
) -> dict[str, argparse.ArgumentParser]:
    out = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                inner = _commands(sub, f"{prefix}{name} ")
                out.update(inner or {f"{prefix}{name}": sub})
    return out


def test_the_synopsis_is_the_parser() -> None:
    reference = argparse.ArgumentParser()
    can.cli.add_bus_arguments(reference)
    bus = {o for a in reference._actions for o in a.option_strings} - {"-h", "--help"}
    everywhere = {"-h", "--help", "--debug"}
    parser = build_parser()
    synopsis = _synopsis()
    top = {o for a in parser._actions for o in a.option_strings}
    assert synopsis.pop("") | {"-h", "--help"} == top
    commands = _commands(parser)
    assert set(synopsis) == set(commands)
    for name, sub in commands.items():
        options = {o for a in sub._actions for o in a.option_strings} - everywhere
        written = synopsis[name]
        if "BUS OPTIONS" in written:
            assert bus <= options, name
            options -= bus
            written = written - {"BUS OPTIONS"}
        assert written == options, name
