"""One error tree for everything vigateway reports to a user or a caller.

Foreign errors (python-can, cantools, msgspec, OS) are translated at the edge with
``raise ... from err``, so the runtime only ever handles these.
"""

from __future__ import annotations


class VigatewayError(Exception):
    """Base of every error vigateway raises on purpose."""


class ConfigError(VigatewayError):
    """A configuration file is wrong: the message names the file and the key."""

    def __init__(self, message: str, *, path: str | None = None, key: str | None = None) -> None:
        self.reason = message
        self.path = path
        self.key = key
        where = ": ".join(part for part in (path, key) if part)
        super().__init__(f"{where}: {message}" if where else message)


class DbcError(VigatewayError):
    """A DBC file cannot be read or does not hold what a mapping needs."""


class BusError(VigatewayError):
    """The CAN bus refused an operation or went away."""


class LinkError(VigatewayError):
    """The command link cannot listen where it was told to."""


class RefusalError(VigatewayError):
    """A datagram the link refuses: not a message, or not signed right.

    ``code`` says which way; it is what the error reply to the sender carries.
    """

    def __init__(self, code: str, reason: str) -> None:
        super().__init__(reason)
        self.code = code
        self.reason = reason


class OutputError(VigatewayError):
    """An output (a file, a directory, stdout) cannot be written."""
