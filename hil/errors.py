"""Exception root of the ``hil`` package (see docs/conventions.md, "Errors")."""

from __future__ import annotations


class HilError(Exception):
    """Root of every error raised by ``hil``."""


class ConfigError(HilError, ValueError):
    """A configuration value is missing, malformed or out of range."""


class RecordingError(HilError, OSError):
    """A session recording cannot be written or read as asked."""


class MockServerError(HilError, OSError):
    """The mock bench server (``hil mock serve``) cannot start or stopped answering."""
