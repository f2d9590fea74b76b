"""The ``vigateway`` command line: one module per subcommand, each with ``add_subparser``.

Only the subcommand asked for is imported (``vigateway send`` never loads the replay stack,
``--version`` loads none). Errors are one line, ``error: ...``, and a non-zero exit;
``--debug`` (before or after the subcommand) shows the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import shlex
import sys
from collections.abc import Sequence

from vigateway import __version__
from vigateway.cli.interrupt import interrupted
from vigateway.errors import VigatewayError

SUBCOMMANDS = ("run", "demo", "send", "monitor", "check", "sim", "explain", "replay")
"""In ``--help``'s order; each is the module ``vigateway.cli.<name>``."""


def build_parser(only: str | None = None, nested: str | None = None) -> argparse.ArgumentParser:
    """The argument parser: with every subcommand, or only ``only`` whole ("": none).

    The others are then names alone, so that their modules are not imported; ``nested`` does
    the same one level down (``replay decode`` imports no bus).
    """
    parser = argparse.ArgumentParser(
        prog="vigateway",
        description="Safe vehicle interface between an autonomous-driving stack and a DBW car.",
    )
    parser.add_argument("--version", action="version", version=f"vigateway {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    debug = argparse.ArgumentParser(add_help=False)
    debug.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks on errors"
    )
    for name in SUBCOMMANDS:
        if only is None or name == only:
            module = importlib.import_module(f"vigateway.cli.{name}")
            if nested is not None and hasattr(module, "SUBCOMMANDS"):
                module.add_subparser(subparsers, parents=[debug], only=nested)
            else:
                module.add_subparser(subparsers, parents=[debug])
        else:
            subparsers.add_parser(name)
    return parser


def _parser_for(argv: Sequence[str]) -> argparse.ArgumentParser:
    """The parser that ``argv`` needs: its subcommand's alone, or none for ``--version``."""
    words = [a for a in argv if not a.startswith("-")]
    command = words[0] if words else None
    if command in SUBCOMMANDS:
        return build_parser(command, words[1] if len(words) > 1 else None)
    if "--version" in argv and "-h" not in argv and "--help" not in argv:
        return build_parser("")
    return build_parser()


def _leaves(group: BaseExceptionGroup[BaseException]) -> list[BaseException]:
    out: list[BaseException] = []
    for err in group.exceptions:
        out.extend(_leaves(err) if isinstance(err, BaseExceptionGroup) else [err])
    return out


def _complete() -> None:
    """Shell completion (argcomplete: ``eval "$(register-python-argcomplete vigateway)"``).

    Only when the shell asks (argcomplete's environment); it answers and exits.
    """
    import argcomplete  # noqa: PLC0415 (only when completing)

    words = shlex.split(os.environ.get("COMP_LINE", ""))[1:]
    argcomplete.autocomplete(_parser_for(words[:-1] if words else words))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    if "_ARGCOMPLETE" in os.environ:
        _complete()
    args = _parser_for(sys.argv[1:] if argv is None else argv).parse_args(argv)
    try:
        status: int = args.func(args)
    except VigatewayError as err:
        if args.debug:
            raise
        print(f"error: {err}", file=sys.stderr)
        return 2
    except BaseExceptionGroup as group:
        # A task group ends with its tasks' errors: ours are one line each, anything else
        # is a bug and shows its traceback.
        ours, rest = group.split(VigatewayError)
        if args.debug or ours is None or rest is not None:
            raise
        for leaf in _leaves(ours):
            print(f"error: {leaf}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        return interrupted(getattr(args, "on_interrupt", "stopped"), err)
    except BrokenPipeError:
        # The reader went away (``vigateway demo | head``): stop quietly.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    return status
