"""The ``vigateway`` command line: one module per subcommand, each with ``add_subparser``.

Errors are one line, ``error: ...``, and a non-zero exit; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from vigateway import __version__
from vigateway.cli import check, demo, explain, monitor, replay, run, send, sim
from vigateway.errors import VigatewayError

_SUBCOMMANDS = (run, demo, send, monitor, check, sim, explain, replay)


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="vigateway",
        description="Safe vehicle interface between an autonomous-driving stack and a DBW car.",
    )
    parser.add_argument("--version", action="version", version=f"vigateway {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in _SUBCOMMANDS:
        module.add_subparser(subparsers)
    return parser


def _leaves(group: BaseExceptionGroup[BaseException]) -> list[BaseException]:
    out: list[BaseException] = []
    for err in group.exceptions:
        out.extend(_leaves(err) if isinstance(err, BaseExceptionGroup) else [err])
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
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
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader went away (``vigateway demo | head``): stop quietly.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    return status
