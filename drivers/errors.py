"""Exception hierarchy of the ``drivers`` package.

Every error raised by a link or a board driver derives from :class:`DeviceError`, which is
an :class:`OSError` like pyserial's and pyusb's own errors. Messages name the device (its
link URL) and what went wrong.
"""
from __future__ import annotations


class DeviceError(OSError):
    """Root of every error raised by ``drivers``."""


class LinkError(DeviceError):
    """The link to a device failed (open, read, write, or the device went away)."""


class DeviceNotFoundError(LinkError):
    """No device answers to the link URL (no such port, no USB device with that VID:PID)."""


class LinkTimeoutError(DeviceError, TimeoutError):
    """A device did not answer within the timeout."""


class HandshakeError(DeviceError):
    """HELLO failed: incompatible protocol version or schema, or an unexpected board."""


class NakError(DeviceError):
    """The device refused a request with a NAK.

    Attributes
    ----------
    code : int
        The NAK error code (see ``firmware_protocol.messages.NakCode``).
    detail : int
        A code-specific detail value (for example the offending offset).
    text : str
        The device's own explanation.
    """

    def __init__(self, message: str, *, code: int, detail: int = 0, text: str = "") -> None:
        super().__init__(message)
        self.code = code
        self.detail = detail
        self.text = text
