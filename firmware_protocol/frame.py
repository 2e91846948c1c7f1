"""Frame codec: header, payload, CRC-32.

Layout (little-endian), see ``docs/protocol.md``::

    off size field
      0    1 ver             protocol major version (PROTOCOL_VERSION)
      1    1 incompat_flags  bits a receiver must understand or refuse the frame
      2    1 flags           RESPONSE | ERROR | STREAM (unknown bits are ignored)
      3    1 node            board address on a shared link (0 = point to point)
      4    2 msg_id
      6    2 seq
      8    2 len             payload length in bytes
     10  len payload
 10+len    4 crc32           CRC-32/ISO-HDLC (zlib.crc32) of bytes 0 .. 9+len

The codec owns no port: it turns :class:`Frame` objects into bytes and back.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from enum import IntFlag

from firmware_protocol.errors import (
    CrcError,
    FrameLengthError,
    IncompatibleFlagsError,
    OversizeError,
    TruncatedFrameError,
)

#: Protocol major version carried in every frame's first byte.
PROTOCOL_VERSION = 1

HEADER = struct.Struct("<BBBBHHH")
HEADER_SIZE = HEADER.size  # 10
CRC_SIZE = 4
OVERHEAD = HEADER_SIZE + CRC_SIZE
#: Largest payload the 16-bit length field can describe.
MAX_PAYLOAD = 0xFFFF
_CRC = struct.Struct("<I")


class Flags(IntFlag):
    """Bits of the ``flags`` byte; receivers ignore bits they do not know."""

    NONE = 0
    RESPONSE = 0x01  #: a reply to the request with the same msg_id and seq
    ERROR = 0x02  #: with RESPONSE: the payload is a NAK
    STREAM = 0x04  #: unsolicited data from the device (seq is the stream's own counter)


class IncompatFlags(IntFlag):
    """Bits of ``incompat_flags``. None is defined in version 1: any set bit is refused."""

    NONE = 0


KNOWN_INCOMPAT = int(IncompatFlags.NONE)
_STREAM_FLAG = int(Flags.STREAM)


@dataclass(frozen=True, slots=True)
class Frame:
    """One protocol frame.

    Parameters
    ----------
    msg_id : int
        Message id (``firmware_protocol.schema``), 0..65535.
    seq : int
        Sequence number, 0..65535; a response carries its request's.
    payload : bytes
        The encoded message body.
    flags : int
        :class:`Flags` bits.
    node : int
        Board address on a shared link.
    version, incompat_flags : int
        Header fields, normally left at their defaults.
    """

    msg_id: int
    seq: int
    payload: bytes = b""
    flags: int = 0
    node: int = 0
    version: int = PROTOCOL_VERSION
    incompat_flags: int = 0

    @property
    def is_response(self) -> bool:
        return bool(self.flags & 0x01)

    @property
    def is_error(self) -> bool:
        return bool(self.flags & 0x02)

    @property
    def is_stream(self) -> bool:
        return bool(self.flags & 0x04)


def encode_frame(frame: Frame) -> bytes:
    """Serialise ``frame`` with its CRC trailer.

    Raises
    ------
    OversizeError
        If the payload does not fit the 16-bit length field.
    """
    n = len(frame.payload)
    if n > MAX_PAYLOAD:
        raise OversizeError(f"payload of {n} bytes exceeds the {MAX_PAYLOAD}-byte frame limit (msg_id 0x{frame.msg_id:04x})")
    head = HEADER.pack(
        frame.version, frame.incompat_flags, frame.flags, frame.node, frame.msg_id, frame.seq, n
    )
    crc = zlib.crc32(frame.payload, zlib.crc32(head))
    return b"".join((head, frame.payload, _CRC.pack(crc)))


def decode_frame(data: bytes | bytearray | memoryview, *, max_payload: int = MAX_PAYLOAD,
                 stream_views: bool = False) -> Frame:
    """Parse one complete frame (without COBS) and check its CRC, length and version.

    With ``stream_views`` the payload of a STREAM frame decoded from ``bytes`` is a
    read-only ``memoryview`` of ``data`` instead of a copy (a reader passing sample blocks
    on saves a copy per block); other frames' payloads are ``bytes`` always.

    Raises
    ------
    TruncatedFrameError, FrameLengthError, CrcError, IncompatibleFlagsError, OversizeError
        Each message names the offset or the field that is wrong.
    """
    n = len(data)
    if n < OVERHEAD:
        raise TruncatedFrameError(f"frame of {n} bytes is shorter than the {OVERHEAD}-byte header+CRC")
    ver, incompat, flags, node, msg_id, seq, length = HEADER.unpack_from(data, 0)
    if length > max_payload:
        raise OversizeError(f"length field {length} at offset 8 exceeds the maximum payload of {max_payload} bytes")
    if n != OVERHEAD + length:
        raise FrameLengthError(
            f"length field {length} at offset 8 needs {OVERHEAD + length} bytes, frame has {n}"
        )
    (crc_rx,) = _CRC.unpack_from(data, n - CRC_SIZE)
    crc = zlib.crc32(memoryview(data)[: n - CRC_SIZE])
    if crc != crc_rx:
        raise CrcError(
            f"CRC mismatch at offset {n - CRC_SIZE}: received 0x{crc_rx:08x}, computed 0x{crc:08x}"
            f" (msg_id 0x{msg_id:04x}, seq {seq})"
        )
    if ver != PROTOCOL_VERSION:
        raise IncompatibleFlagsError(
            f"frame version {ver} at offset 0 is not supported (this side speaks {PROTOCOL_VERSION})"
        )
    unknown = incompat & ~KNOWN_INCOMPAT
    if unknown:
        raise IncompatibleFlagsError(
            f"unknown incompatibility flags 0x{unknown:02x} at offset 1: frame refused"
        )
    if stream_views and flags & _STREAM_FLAG and isinstance(data, bytes):
        payload = memoryview(data)[HEADER_SIZE : n - CRC_SIZE]  # immutable underneath: safe to share
    else:
        payload = bytes(memoryview(data)[HEADER_SIZE : n - CRC_SIZE])
    return Frame(msg_id, seq, payload, flags, node, ver, incompat)
