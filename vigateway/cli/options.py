"""Option types shared by the subcommands: argparse refuses a bad value with one line."""

from __future__ import annotations

import argparse
import math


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


def add_log_options(parser: argparse.ArgumentParser) -> None:
    """The options of every ``replay`` subcommand that reads logs."""
    parser.add_argument("--strict", action="store_true", help="a malformed line is an error")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """The config and python-can's bus options over it (``run`` and ``sim`` alike)."""
    parser.add_argument("--config", required=True, metavar="FILE", help="the config file (TOML)")
    parser.add_argument("-i", "--interface", help="python-can interface (default: the config's)")
    parser.add_argument("-c", "--channel", help="bus channel, e.g. vcan0 (default: the config's)")
    parser.add_argument("--dbc", metavar="PATH", help="use this DBC instead of the mapping's")
