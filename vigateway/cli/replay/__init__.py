"""``vigateway replay``: decode a log, play it onto a bus, run a mapping or the gateway against it.

- ``decode``: every frame the DBC knows, exactly as cantools decodes it, to JSONL, CSV or Parquet;
- ``vi``: the frames through a platform mapping: the vehicle-interface timeline (odometry, state
  reports, extras) and the reports-side findings of the safety core;
- ``play``: onto a bus at the recorded timing, on absolute deadlines (like canplayer);
- ``gateway``: the vehicle side of the log on a virtual bus while the gateway runs against it.

Numpy, pyarrow and tqdm load only here.
"""

from __future__ import annotations

import argparse
import importlib

SUBCOMMANDS = ("decode", "play", "vi", "gateway")
"""Each is the module ``vigateway.cli.replay.<name>``."""


def add_subparser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
    parents: list[argparse.ArgumentParser],
    only: str | None = None,
) -> None:
    """Register ``replay`` and its subcommands (``only``: that one whole, the others by name)."""
    parser = subparsers.add_parser(
        "replay", help="decode, play or test against CAN logs", parents=parents
    )
    sub = parser.add_subparsers(dest="replay_command", required=True, metavar="SUBCOMMAND")
    for name in SUBCOMMANDS:
        if only is None or name == only or only not in SUBCOMMANDS:
            importlib.import_module(f"vigateway.cli.replay.{name}").add_parser(sub, parents)
        else:
            sub.add_parser(name)
