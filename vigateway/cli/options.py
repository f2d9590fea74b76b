"""Option types shared by the subcommands: argparse refuses a bad value with one line."""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from pathlib import Path

    from vigateway.bus import BusSettings


def port_number(text: str) -> int:
    """A UDP port, 0-65535 (argparse type)."""
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        msg = f"not a port number (0-65535): {text!r}"
        raise argparse.ArgumentTypeError(msg)
    return port


def positive_number(text: str) -> float:
    """A finite number > 0 (argparse type)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        msg = f"not a number > 0: {text!r}"
        raise argparse.ArgumentTypeError(msg)
    return value


def positive_whole(text: str) -> int:
    """A whole number > 0 (argparse type)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        msg = f"not a whole number > 0: {text!r}"
        raise argparse.ArgumentTypeError(msg)
    return value


def bounded(low: float, high: float, what: str) -> Callable[[str], float]:
    """An argparse type: a number from ``low`` to ``high``, else one line.

    NaN, infinities and values past either end are refused: a speed of 1e-300 overflows a
    division, a start time of nan never comes.
    """

    def parse(text: str) -> float:
        try:
            value = float(text)
        except (ValueError, OverflowError):
            value = math.nan
        if not (math.isfinite(value) and low <= value <= high):
            msg = f"not {what} ({low:g} to {high:g}): {text!r}"
            raise argparse.ArgumentTypeError(msg)
        return value

    parse.__name__ = what  # argparse names the type in its messages
    return parse


SPEED_FACTOR = bounded(1e-3, 1e3, "a speed factor")
"""How much faster than recorded a log plays."""
LOG_TIME = bounded(-1e12, 1e12, "a time in seconds")
"""A log time or a span of one (a year is 3e7 s; a log's clock may be the epoch's)."""
DURATION = bounded(0.0, 1e7, "a duration in seconds")
"""How long to run (about 115 days at most)."""


def jobs_number(text: str) -> int:
    """A number of processes, 1-256 (argparse type)."""
    try:
        jobs = int(text)
    except ValueError:
        jobs = 0
    if not 1 <= jobs <= 256:
        msg = f"not a number of processes (1-256): {text!r}"
        raise argparse.ArgumentTypeError(msg)
    return jobs


def table_or_lines(out: Path | None) -> Literal["parquet", "jsonl", "mcap"]:
    """The default format for ``--out``: Parquet for a folder, MCAP for ``.mcap``, else JSONL.

    A new name without a suffix is a folder to make; stdout, a file, a pipe, a device: JSONL.
    """
    if out is not None and (out.is_dir() or not (out.exists() or out.suffix)):
        return "parquet"
    if out is not None and out.suffix.lower() == ".mcap":
        return "mcap"
    return "jsonl"


def names(text: str) -> list[str]:
    """A comma-separated list of names (argparse type; with ``action="extend"`` repeatable).

    Not ``nargs="+"``: that would take the log files that follow as names too.
    """
    out = [name.strip() for name in text.split(",") if name.strip()]
    if not out:
        msg = f"no names in {text!r}"
        raise argparse.ArgumentTypeError(msg)
    return out


def add_log_options(parser: argparse.ArgumentParser) -> None:
    """The options of every ``replay`` subcommand that reads logs."""
    parser.add_argument("--strict", action="store_true", help="a malformed line is an error")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_bus_arguments(parser: argparse.ArgumentParser, *, config: bool = True) -> None:
    """python-can's own bus options, from ``can.cli`` (as ``can.logger`` has them).

    ``-i``, ``-c``, ``-b``, ``--fd``, ``--data-bitrate``, ``--timing``, ``--bus-kwargs``; over
    the config's ``[bus]`` where there is one (``run`` and ``sim``, with ``--config`` and
    ``--dbc``).
    """
    if config:
        parser.add_argument(
            "--config", required=True, metavar="FILE", help="the config file (TOML)"
        )
        parser.add_argument("--dbc", metavar="PATH", help="use this DBC instead of the mapping's")
    import can.cli  # noqa: PLC0415 (only the subcommands on a bus pay for python-can)

    can.cli.add_bus_arguments(
        parser,
        group_title="bus (python-can's options" + (", over the config's [bus])" if config else ")"),
    )


def bus_settings(args: argparse.Namespace, base: BusSettings) -> BusSettings:
    """``base`` (the config's bus) with the command line's bus options over it."""
    given = {
        name: getattr(args, name)
        for name in ("interface", "channel", "bitrate", "data_bitrate", "timing")
        if getattr(args, name, None) is not None
    }
    if getattr(args, "fd", False):
        given["fd"] = True
    extra = getattr(args, "bus_kwargs", None)
    if extra:
        given["kwargs"] = tuple({**dict(base.kwargs), **extra}.items())
    return dataclasses.replace(base, **given)
