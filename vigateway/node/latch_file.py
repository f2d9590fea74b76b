"""The held emergency stop on disk: a restart does not end it, only a clear does.

The file holds the causes the emergency latch holds (``{"held": ["emergency_request"]}``); it is
written, atomically (a temporary file renamed over it), each time what the latch holds changes,
and removed when it is cleared. A gateway that starts with the file present starts with the
emergency stop held (restored as a request that has ended: only the clear ends it). Under
systemd the file is ``$STATE_DIRECTORY/emergency.json`` (the unit's ``StateDirectory=``) unless
``[emergency] state_file`` names another; elsewhere only where that key names one. A file that
cannot be read (a FIFO, a directory, too large: refused without blocking) or does not say what
it holds counts as held: the safe reading of a damaged record of an emergency.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import structlog

from vigateway.errors import ConfigError
from vigateway.safety.emergency import EmergencyLatch
from vigateway.safety.supervisor import StopReason
from vigateway.small_files import read_small_file

_MAX_BYTES = 4096


def state_path(configured: str | None, environ: dict[str, str] | None = None) -> Path | None:
    """Where the held emergency is kept: the config's file, else systemd's state directory."""
    if configured:
        return Path(configured)
    directory = (environ if environ is not None else dict(os.environ)).get("STATE_DIRECTORY")
    if directory:
        return Path(directory.split(":")[0]) / "emergency.json"
    return None


def restore(latch: EmergencyLatch, path: Path | None) -> frozenset[str]:
    """Hold the emergency again if the file says one was held; what it said (empty: none)."""
    if path is None or not path.exists():
        return frozenset()
    try:
        held = json.loads(read_small_file(path, _MAX_BYTES))["held"]  # never blocks on a FIFO
        causes = frozenset(str(StopReason(c)) for c in held) if isinstance(held, list) else None
    except (ConfigError, ValueError, KeyError, TypeError):
        causes = None
    if causes is None:
        causes = frozenset({"unreadable"})
    latch.request(on=True)  # held as an ended request: only the clear ends it
    latch.request(on=False)
    structlog.get_logger("vigateway").error(
        "emergency_restored", file=str(path), held=sorted(causes),
        action="the emergency stop held before the restart holds again until cleared",
    )  # fmt: skip
    return causes


def save(path: Path | None, held: frozenset[StopReason]) -> None:
    """Keep what the latch holds (nothing: the file is removed); a failure is one error line."""
    if path is None:
        return
    try:
        if not held:
            path.unlink(missing_ok=True)
            return
        temporary = path.with_name(f".{path.name}.new")
        temporary.unlink(missing_ok=True)  # made new: never a FIFO or a link left there
        fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o640)
        with os.fdopen(fd, "w") as out:
            out.write(json.dumps({"held": sorted(str(c) for c in held)}))
        temporary.replace(path)
    except OSError as err:
        structlog.get_logger("vigateway").error(
            "emergency_not_kept", file=str(path), error=err.strerror or str(err),
            action="the stop holds; a restart now would not know of it",
        )  # fmt: skip
