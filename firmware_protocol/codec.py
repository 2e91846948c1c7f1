"""Glue between frames and message bodies."""
from __future__ import annotations

from typing import Any

from firmware_protocol.frame import Flags, Frame
from firmware_protocol.messages import MsgId
from firmware_protocol.schema import Direction, decode_payload, encode_payload, lookup, spec_of

_DIRECTION_FLAGS = {
    Direction.REQUEST: Flags.NONE,
    Direction.RESPONSE: Flags.RESPONSE,
    Direction.STREAM: Flags.STREAM,
}


def make_frame(body: Any, *, seq: int, node: int = 0, error: bool = False) -> Frame:
    """Wrap a message body in a frame with the flags of its direction.

    ``error=True`` with a :class:`~firmware_protocol.messages.Nak` body needs the request's
    msg_id: use :func:`nak_frame`.
    """
    spec = spec_of(body)
    flags = _DIRECTION_FLAGS[spec.direction] | (Flags.ERROR if error else 0)
    return Frame(msg_id=spec.msg_id, seq=seq & 0xFFFF, payload=encode_payload(body), flags=int(flags), node=node)


def nak_frame(request: Frame, nak: Any) -> Frame:
    """The error response to ``request`` carrying ``nak``."""
    return Frame(
        msg_id=request.msg_id,
        seq=request.seq,
        payload=encode_payload(nak),
        flags=int(Flags.RESPONSE | Flags.ERROR),
        node=request.node,
    )


_STREAM, _RESPONSE, _ERROR = int(Flags.STREAM), int(Flags.RESPONSE), int(Flags.ERROR)


def frame_direction(frame: Frame) -> Direction:
    """Direction implied by a frame's flags."""
    if frame.flags & _STREAM:
        return Direction.STREAM
    if frame.flags & _RESPONSE:
        return Direction.RESPONSE
    return Direction.REQUEST


def encode_body(body: Any) -> bytes:
    """Payload bytes of a body (alias of :func:`firmware_protocol.schema.encode_payload`)."""
    return encode_payload(body)


def decode_body(frame: Frame, *, views: bool = False) -> Any:
    """Decode a frame's payload by its msg_id and flags (an ERROR response decodes as NAK);
    ``views``: byte fields as memoryviews of the payload (:func:`~firmware_protocol.schema.decode_payload`)."""
    if frame.flags & _ERROR:
        return decode_payload(lookup(MsgId.NAK, Direction.RESPONSE), frame.payload, views=views)
    return decode_payload(lookup(frame.msg_id, frame_direction(frame)), frame.payload, views=views)
