"""The small files the gateway is configured with (configs, mappings, keys, DBCs), read safely.

A path may be a FIFO, a device such as ``/dev/zero``, a directory or a huge file: only a
regular file of at most ``limit`` bytes is read (opened without blocking, so a FIFO with no
writer cannot hang the start), and anything else is a :class:`~vigateway.errors.ConfigError`
naming the file.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import TYPE_CHECKING

from vigateway.errors import ConfigError, DbcError

if TYPE_CHECKING:
    import cantools

SMALL_FILE_BYTES = 16 * 1024 * 1024
"""The largest config, mapping, key or DBC file read (the biggest real DBCs are about 1 MB)."""


def read_small_file(path: str | Path, limit: int = SMALL_FILE_BYTES) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes, or ConfigError."""
    name = str(path)
    try:
        fd = os.open(name, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as err:
        raise ConfigError(f"cannot read: {err.strerror or err}", path=name) from err
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError("not a regular file", path=name)
        if st.st_size > limit:
            raise ConfigError(f"too large ({st.st_size} bytes; at most {limit})", path=name)
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(limit + 1)
    except OSError as err:
        raise ConfigError(f"cannot read: {err.strerror or err}", path=name) from err
    finally:
        os.close(fd)
    if len(data) > limit:
        raise ConfigError(f"too large (more than {limit} bytes)", path=name)
    return data


def check_regular(path: str | Path) -> None:
    """Refuse a path that exists and is not a regular file (before a library opens it)."""
    try:
        st = os.stat(path)
    except OSError:
        return  # missing: the library says so in its own words
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError("not a regular file", path=str(path))


def check_output_path(path: str | Path, what: str) -> None:
    """Refuse, before any work starts, an output path that cannot be written."""
    p = Path(path)
    parent = p.parent
    if not parent.is_dir():
        raise ConfigError(f"{what}: no such directory: {parent}", path=str(p))
    if p.is_dir():
        raise ConfigError(f"{what}: is a directory", path=str(p))
    if not os.access(parent, os.W_OK):
        raise ConfigError(f"{what}: the directory is not writable", path=str(p))


def package_file(relative: str) -> Path:
    """A file installed with the package (``dbc/``, ``platforms/mappings/``)."""
    return Path(__file__).resolve().parent / relative


def load_dbc(path: str | Path, *, strict: bool = True) -> cantools.database.can.Database:
    """Load a DBC file (cantools' ``strict``: overlapping signals refused), or DbcError.

    The gateway's mappings load strictly; replay reads any DBC cantools can (``strict=False``),
    as ``cantools decode`` does. cantools is imported here, not with this module.
    """
    import cantools  # noqa: PLC0415 (loading a config must not import it)

    check_regular(path)
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=strict)
    except FileNotFoundError as err:
        raise DbcError(f"{path}: DBC not found") from err
    except Exception as err:  # cantools raises many kinds for a bad file
        why = " ".join(str(err).split())  # cantools' messages may span lines
        raise DbcError(f"{path}: not a valid DBC: {why}") from err
    if not isinstance(db, cantools.database.can.Database):  # pragma: no cover - dbc format
        raise DbcError(f"{path}: not a CAN database")
    return db
