"""Project exceptions.

Every error a user can cause derives from :class:`MavfdiError` and from the
built-in it most resembles, so library users can catch either. The CLI turns any
``MavfdiError`` into one line on stderr and a non-zero exit code.
"""

from __future__ import annotations


class MavfdiError(Exception):
    """Base of every error mavfdi raises on purpose."""


class VehicleError(MavfdiError, ValueError):
    """A vehicle file or name is unusable; the message names the key."""


class LogError(MavfdiError, ValueError):
    """A log file cannot be read at all (missing, a directory, not a log)."""


class ConnectionFailed(MavfdiError, OSError):
    """A MAVLink connection string could not be opened."""


class OutputExists(MavfdiError, FileExistsError):
    """An output file exists and ``--force`` was not given."""
