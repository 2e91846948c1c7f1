"""Exception hierarchy of the wire protocol.

Every error the codec raises is a :class:`ProtocolError` (a :class:`ValueError`): bytes
that arrive from a link can make the codec raise nothing else. Each subclass has a short
``kind`` used by the test vectors and the decoder's statistics.
"""
from __future__ import annotations


class ProtocolError(ValueError):
    """Root of every error raised by ``firmware_protocol``."""

    kind = "protocol"


class FramingError(ProtocolError):
    """The COBS layer of a stream link is broken (a zero inside a frame, a bad code byte)."""

    kind = "framing"


class TruncatedFrameError(ProtocolError):
    """Fewer bytes than a header and CRC need."""

    kind = "truncated"


class FrameLengthError(ProtocolError):
    """The header's length field disagrees with the number of bytes received."""

    kind = "length"


class CrcError(ProtocolError):
    """The CRC-32 trailer does not match the frame contents."""

    kind = "crc"


class IncompatibleFlagsError(ProtocolError):
    """The frame sets an incompatibility flag this implementation does not know (or a wrong version)."""

    kind = "incompatible"


class OversizeError(ProtocolError):
    """A frame is larger than the configured maximum."""

    kind = "oversize"


class SchemaError(ProtocolError):
    """A payload does not match the message schema (unknown id, short payload, bad value)."""

    kind = "schema"
