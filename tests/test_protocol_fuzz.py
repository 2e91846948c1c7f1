"""Fuzzing of the stream decoder and the frame and message decoders (hypothesis, derandomised).

``tests/test_protocol_properties.py`` has the round trips and single-byte damage; this file
feeds arbitrary and adversarial bytes, in arbitrary chunkings, and checks the decoders
against small reference models written from ``docs/protocol.md`` (sections 2 and 4):

* the incremental :class:`StreamDecoder` gives, for any chunking, exactly the frames, the
  error counts and the byte accounting of a one-shot split on the 0x00 delimiter, and
  never holds more than one maximal encoded frame;
* valid frames behind garbage of any kind are all recovered, and each garbage run costs
  exactly one counted error;
* :func:`decode_frame` refuses exactly the frames the header rules refuse, with the kind the
  rules name, and what it accepts re-encodes to the same bytes;
* every registered message decodes a cut of its payload to the declared defaults when the
  cut falls on a field boundary and refuses it (``SchemaError``) inside a field.
"""
from __future__ import annotations

import math
import struct
import zlib
from collections import Counter

from cobs import cobs
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from firmware_protocol import (
    MAX_PAYLOAD,
    Frame,
    ProtocolError,
    SchemaError,
    StreamDecoder,
    decode_frame,
    encode_frame,
    encode_stream,
)
from firmware_protocol.frame import HEADER, OVERHEAD, PROTOCOL_VERSION
from firmware_protocol.schema import REGISTRY, decode_payload, encode_payload
from firmware_protocol.stream import cobs_max_encoded

SETTINGS = settings(max_examples=200, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SPECS = sorted(REGISTRY.values(), key=lambda s: (s.msg_id, s.direction))

_VALUES = {
    "u8": st.integers(0, 2**8 - 1), "u16": st.integers(0, 2**16 - 1), "u32": st.integers(0, 2**32 - 1),
    "u64": st.integers(0, 2**64 - 1), "i8": st.integers(-(2**7), 2**7 - 1), "i16": st.integers(-(2**15), 2**15 - 1),
    "i32": st.integers(-(2**31), 2**31 - 1), "i64": st.integers(-(2**63), 2**63 - 1),
    "f64": st.floats(), "f32": st.floats(width=32),
    "str": st.text(max_size=20), "bytes": st.binary(max_size=40),
}


def _frames(max_payload: int = 64):
    return st.builds(
        Frame, msg_id=st.integers(0, 0xFFFF), seq=st.integers(0, 0xFFFF),
        payload=st.binary(max_size=max_payload), flags=st.integers(0, 255), node=st.integers(0, 255),
    )


def _chunked(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({min(c, len(data)) for c in cuts} | {0, len(data)})
    return [data[a:b] for a, b in zip(points, points[1:])]


def _reference(data: bytes, max_payload: int):
    """One-shot model of the decoder: split on 0x00, decode each complete segment."""
    max_encoded = cobs_max_encoded(max_payload + OVERHEAD)
    *complete, tail = data.split(b"\x00")
    frames, errors, discarded = [], Counter(), 0
    for seg in complete:
        if not seg:
            continue  # a sync delimiter
        if len(seg) > max_encoded:
            errors["oversize"] += 1
            discarded += len(seg)
            continue
        try:
            frames.append(decode_frame(cobs.decode(seg), max_payload=max_payload))
        except cobs.DecodeError:
            errors["framing"] += 1
            discarded += len(seg)
        except ProtocolError as exc:
            errors[exc.kind] += 1
            discarded += len(seg)
    buffered = len(tail)
    if len(tail) > max_encoded:  # dropped as soon as it is provably too long
        errors["oversize"] += 1
        discarded += len(tail)
        buffered = 0
    return frames, errors, discarded, buffered


#: Wire soup: garbage, sync delimiters, valid frames, frames cut short, long zero-free runs.
_pieces = st.lists(
    st.one_of(
        st.binary(max_size=60),
        st.just(b"\x00"),
        _frames().map(encode_stream),
        st.tuples(_frames().map(encode_stream), st.integers(1, 30)).map(lambda t: t[0][: -t[1]]),
        st.integers(1, 400).map(lambda n: bytes([0x11]) * n),
    ),
    max_size=12,
)


@SETTINGS
@given(_pieces, st.lists(st.integers(0, 3000), max_size=20), st.sampled_from([0, 8, 64, 300, MAX_PAYLOAD]))
# Zero-free runs of exactly the encoded limit (23 B for an 8-byte payload) and one byte more,
# whole and split, with and without their delimiter.
@example([b"\x11" * 23], [], 8)
@example([b"\x11" * 24], [], 8)
@example([b"\x11" * 24, b"\x00"], [10], 8)
@example([b"\x11" * 23, b"\x00"], [22], 8)
def test_stream_decoder_in_any_chunking_matches_the_one_shot_model(pieces, cuts, max_payload):
    data = b"".join(pieces)
    seen: list[ProtocolError] = []
    dec = StreamDecoder(max_payload=max_payload, on_error=seen.append)
    got: list[Frame] = []
    settled = 0
    for chunk in _chunked(data, cuts):
        got += dec.feed(chunk)  # raises nothing: bad bytes are counted, not thrown
        assert dec.buffered <= dec.max_encoded, "the decoder holds more than one maximal frame"
        done = dec.stats.frames + dec.stats.error_count
        assert done >= settled, "a counter went backwards"
        settled = done
    frames, errors, discarded, buffered = _reference(data, max_payload)
    assert got == frames
    assert dec.stats.frames == len(frames)
    assert dec.stats.errors == dict(errors)
    assert Counter(e.kind for e in seen) == errors and all(isinstance(e, ProtocolError) for e in seen)
    assert dec.stats.bytes_in == len(data)
    assert dec.stats.discarded_bytes == discarded
    assert dec.buffered == buffered
    assert all(len(f.payload) <= max_payload for f in got)


@SETTINGS
@given(st.lists(st.tuples(st.binary(max_size=500), _frames()), min_size=1, max_size=6),
       st.lists(st.integers(0, 4000), max_size=12))
def test_valid_frames_behind_garbage_are_all_recovered(pairs, cuts):
    # Garbage of any content and length (possibly zero-free past the size limit, possibly
    # holding delimiters), then a delimiter, then a valid frame: every frame comes out, in
    # order, and each non-empty garbage run between delimiters is one counted error.
    wire = b"".join(garbage + b"\x00" + encode_stream(frame) for garbage, frame in pairs)
    dec = StreamDecoder(max_payload=64)
    got = []
    for chunk in _chunked(wire, cuts):
        got += dec.feed(chunk)
        assert dec.buffered <= dec.max_encoded
    assert got == [frame for _, frame in pairs]
    runs = sum(1 for garbage, _ in pairs for seg in garbage.split(b"\x00") if seg)
    assert dec.stats.error_count == runs
    assert dec.buffered == 0


def _expected_kind(raw: bytes, max_payload: int) -> str | None:
    """Which rule of docs/protocol.md section 2 refuses ``raw`` first (None: accepted)."""
    if len(raw) < OVERHEAD:
        return "truncated"
    ver, incompat, _flags, _node, _msg, _seq, length = HEADER.unpack_from(raw)
    if length > max_payload:
        return "oversize"
    if len(raw) != OVERHEAD + length:
        return "length"
    if zlib.crc32(raw[:-4]) != struct.unpack_from("<I", raw, len(raw) - 4)[0]:
        return "crc"
    if ver != PROTOCOL_VERSION or incompat:
        return "incompatible"
    return None


@st.composite
def _raw_frames(draw):
    """Frame-shaped bytes: any header fields, any payload, a right or wrong CRC, cut or padded."""
    ver = draw(st.sampled_from([PROTOCOL_VERSION, PROTOCOL_VERSION, 0, 2, 255]))
    incompat = draw(st.sampled_from([0, 0, 0, 1, 0x80]))
    payload = draw(st.binary(max_size=80))
    length = draw(st.one_of(st.just(len(payload)), st.integers(0, 0xFFFF)))
    head = HEADER.pack(ver, incompat, draw(st.integers(0, 255)), draw(st.integers(0, 255)),
                       draw(st.integers(0, 0xFFFF)), draw(st.integers(0, 0xFFFF)), length)
    crc = zlib.crc32(head + payload) ^ draw(st.sampled_from([0, 0, 0, 1, 0x80000000]))
    raw = head + payload + struct.pack("<I", crc)
    return draw(st.one_of(st.just(raw), st.integers(0, len(raw)).map(lambda n: raw[:n]),
                          st.binary(min_size=1, max_size=4).map(lambda b: raw + b)))


@SETTINGS
@given(_raw_frames(), st.sampled_from([0, 16, 80, MAX_PAYLOAD]))
def test_decode_frame_refuses_exactly_what_the_header_rules_refuse(raw, max_payload):
    kind = _expected_kind(raw, max_payload)
    try:
        frame = decode_frame(raw, max_payload=max_payload)
    except ProtocolError as exc:
        assert exc.kind == kind, f"refused as {exc.kind!r}: {exc}"
    else:
        assert kind is None, f"accepted a frame the rules refuse as {kind!r}"
        assert encode_frame(frame) == raw  # decoding is the inverse of encoding
    # The same bytes on a stream link: the frame, or exactly one error of that kind (or
    # "oversize" if the encoded chunk is longer than any acceptable frame's).
    dec = StreamDecoder(max_payload=max_payload)
    wire = cobs.encode(raw)
    out = dec.feed(wire + b"\x00")
    if kind is None:
        assert out == [decode_frame(raw, max_payload=max_payload)] and dec.stats.error_count == 0
    else:
        assert out == [] and dec.stats.errors == {"oversize" if len(wire) > dec.max_encoded else kind: 1}


def test_a_payload_of_exactly_the_limit_decodes_and_one_more_byte_is_refused():
    frame = Frame(msg_id=0x30, seq=1, payload=(bytes(range(256)) * 256)[:MAX_PAYLOAD], flags=4)
    assert len(frame.payload) == MAX_PAYLOAD
    raw = encode_frame(frame)
    assert decode_frame(raw) == frame
    assert StreamDecoder().feed(encode_stream(frame)) == [frame]
    small = Frame(msg_id=2, seq=1, payload=b"x" * 100)
    assert decode_frame(encode_frame(small), max_payload=100) == small
    assert StreamDecoder(max_payload=100).feed(encode_stream(small)) == [small]
    dec = StreamDecoder(max_payload=99)
    assert dec.feed(encode_stream(small)) == [] and dec.stats.errors == {"oversize": 1}


def _boundaries(spec, body) -> list[int]:
    """Byte offsets at which each field of ``body`` ends in its encoding."""
    ends, off = [], 0
    for f in spec.fields:
        if f.wire.fixed:
            off += f.wire.size
        else:
            value = getattr(body, f.name)
            off += struct.calcsize("<" + f.wire.prefix) + len(value.encode("utf-8") if f.wire.text else value)
        ends.append(off)
    return ends


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


@st.composite
def _bodies(draw):
    spec = draw(st.sampled_from(SPECS))
    values = {f.name: draw(_VALUES[f.wire.name], label=f.name) for f in spec.fields}
    return spec, spec.cls(**values)


@SETTINGS
@given(_bodies(), st.data())
def test_every_message_decodes_a_cut_payload_to_defaults_or_refuses_it(case, data):
    spec, body = case
    payload = encode_payload(body)
    ends = _boundaries(spec, body)
    assert ends[-1:] == [len(payload)] or not spec.fields
    cut = data.draw(st.integers(0, len(payload)), label="cut")
    try:
        got = decode_payload(spec, payload[:cut])
    except SchemaError as exc:
        assert cut not in [0, *ends], f"refused a payload cut at field boundary {cut}: {exc}"
        return
    assert cut in [0, *ends], f"accepted a payload cut inside a field at {cut}"
    kept = sum(1 for e in ends if e <= cut)
    for i, f in enumerate(spec.fields):
        want = getattr(body, f.name) if i < kept else f.default
        assert _same(getattr(got, f.name), want), f"{spec.name}.{f.name}"
    # Trailing bytes a newer peer appended are ignored (append-only rule).
    extra = decode_payload(spec, payload + data.draw(st.binary(max_size=20), label="extra"))
    assert all(_same(getattr(extra, f.name), getattr(body, f.name)) for f in spec.fields)


@SETTINGS
@given(st.sampled_from(SPECS), st.binary(max_size=120))
def test_every_message_decoder_takes_arbitrary_bytes_and_re_encodes_what_it_accepts(spec, payload):
    try:
        body = decode_payload(spec, payload)
    except SchemaError:
        return
    again = decode_payload(spec, encode_payload(body))  # what was accepted is a valid body
    assert all(_same(getattr(again, f.name), getattr(body, f.name)) for f in spec.fields)
