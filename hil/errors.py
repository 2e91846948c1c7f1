"""Exception root of the ``hil`` package (see docs/conventions.md, "Errors")."""

from __future__ import annotations


class HilError(Exception):
    """Root of every error raised by ``hil``."""


class ConfigError(HilError, ValueError):
    """A configuration value is missing, malformed or out of range."""


class InputError(ConfigError, TypeError):
    """An array handed to a processing API has the wrong dtype or shape (named in the message).

    A :class:`ConfigError` too, so code catching the shape errors the processing raised
    before this class existed keeps working.
    """


class RecordingError(HilError, OSError):
    """A session recording cannot be written or read as asked."""


class MockServerError(HilError, OSError):
    """The mock bench server (``hil mock serve``) cannot start or stopped answering."""
