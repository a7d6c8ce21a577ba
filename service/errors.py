"""The one exception hierarchy of dampwatch.

Foreign errors (python-can, cantools, pydantic, sqlite3, OS) are wrapped at the boundary
with ``raise ... from`` so that callers only ever catch these::

    DampwatchError
     ├── ConfigError          a setting or config file is wrong (CLI exit status 2)
     ├── InputError           a file or frame stream cannot be used (CLI exit status 2)
     │    ├── DbcError        the DBC is missing, unparsable or lacks a required message
     │    └── LogFormatError  a log line is malformed (strict mode; carries the line number)
     ├── BusError             the live CAN bus failed, could not be opened or went away
     ├── EstimationError      a numerical routine refused its input (shape, length, NaN)
     ├── StoreError           the SQLite store cannot be opened, read or written
     └── UplinkError          the MQTT uplink failed: broker unreachable, TLS setup refused
"""

from __future__ import annotations


class DampwatchError(Exception):
    """Base of every error dampwatch raises on purpose."""


class ConfigError(DampwatchError):
    """A configuration value or file is invalid; the message names the field."""


class InputError(DampwatchError):
    """An input file or stream cannot be used."""


class DbcError(InputError):
    """The DBC file is missing, unparsable or lacks a message the service needs."""


class LogFormatError(InputError):
    """A malformed line in a log read in strict mode."""

    def __init__(self, message: str, *, line_number: int | None = None, unit: str = "line") -> None:
        """``unit``: "record" where a reader counts records, not lines (python-can's)."""
        super().__init__(message if line_number is None else f"{unit} {line_number}: {message}")
        self.line_number = line_number


class BusError(DampwatchError):
    """The live CAN bus could not be opened or failed while running."""


class EstimationError(DampwatchError):
    """A numerical routine was given input it cannot honestly process."""


class StoreError(DampwatchError):
    """The SQLite store cannot be opened, read or written."""


class UplinkError(DampwatchError):
    """The MQTT uplink failed (a wrong setting is a ``ConfigError``)."""


__all__ = [
    "BusError",
    "ConfigError",
    "DampwatchError",
    "DbcError",
    "EstimationError",
    "InputError",
    "LogFormatError",
    "StoreError",
    "UplinkError",
]
