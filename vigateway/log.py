"""Logging with structlog: JSON lines when stdout is not a terminal (journald), console otherwise.

Nothing logs per frame or per cycle: state changes, warnings and a periodic summary only.
"""

from __future__ import annotations

import logging
import sys

import structlog


def configure(*, json: bool | None = None, level: int = logging.INFO, stderr: bool = False) -> None:
    """Set up structlog for the process (on stdout, or on stderr when stdout carries data)."""
    stream = sys.stderr if stderr else sys.stdout
    as_json = not stream.isatty() if json is None else json
    renderer: structlog.types.Processor = (
        structlog.processors.JSONRenderer() if as_json else structlog.dev.ConsoleRenderer()
    )
    structlog.configure(
        processors=[
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(level),
        # No file bound here: each logger writes to the sys.stdout (or stderr) of the moment it
        # is made.
        logger_factory=_StderrFactory() if stderr else structlog.PrintLoggerFactory(),
        cache_logger_on_first_use=False,
    )


class _StderrFactory:
    """structlog's print loggers on the sys.stderr of the moment."""

    def __call__(self, *args: object) -> structlog.PrintLogger:
        return structlog.PrintLogger(sys.stderr)
