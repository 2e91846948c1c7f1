"""The radar-hil wire protocol: pure codec, no I/O.

``frame`` (header + CRC), ``stream`` (COBS framing and the incremental decoder),
``schema`` (declarative message bodies, codec, schema hash) and ``messages`` (the core
messages). See ``docs/protocol.md``.
"""
from firmware_protocol import boards as boards  # registers the board messages
from firmware_protocol import messages as messages  # registers the core messages
from firmware_protocol.codec import decode_body, encode_body, make_frame
from firmware_protocol.errors import (
    CrcError,
    FrameLengthError,
    FramingError,
    IncompatibleFlagsError,
    OversizeError,
    ProtocolError,
    SchemaError,
    TruncatedFrameError,
)
from firmware_protocol.frame import MAX_PAYLOAD, PROTOCOL_VERSION, Flags, Frame, decode_frame, encode_frame
from firmware_protocol.schema import Direction, schema_hash
from firmware_protocol.stream import StreamDecoder, encode_stream

__all__ = [
    "CrcError", "Direction", "Flags", "Frame", "FrameLengthError", "FramingError",
    "IncompatibleFlagsError", "MAX_PAYLOAD", "OversizeError", "PROTOCOL_VERSION",
    "ProtocolError", "SchemaError", "StreamDecoder", "TruncatedFrameError", "decode_body",
    "decode_frame", "encode_body", "encode_frame", "encode_stream", "boards", "make_frame", "messages",
    "schema_hash",
]
