"""Property tests of the codec (hypothesis, derandomised so CI is reproducible)."""
from __future__ import annotations

import dataclasses

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_protocol import Frame, ProtocolError, StreamDecoder, decode_body, decode_frame, encode_stream, make_frame
from firmware_protocol.schema import REGISTRY, U8, U16, U32, U64, F64, WireType

SETTINGS = settings(max_examples=300, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])

_FIXED = {
    "u8": st.integers(0, 2**8 - 1), "u16": st.integers(0, 2**16 - 1), "u32": st.integers(0, 2**32 - 1),
    "u64": st.integers(0, 2**64 - 1), "i8": st.integers(-(2**7), 2**7 - 1), "i16": st.integers(-(2**15), 2**15 - 1),
    "i32": st.integers(-(2**31), 2**31 - 1), "i64": st.integers(-(2**63), 2**63 - 1),
    "f64": st.floats(allow_nan=False), "f32": st.floats(width=32, allow_nan=False),
    "str": st.text(max_size=40), "bytes": st.binary(max_size=300),
}


def _body(spec):
    return st.fixed_dictionaries({f.name: _FIXED[f.wire.name] for f in spec.fields}).map(lambda kw: spec.cls(**kw))


@st.composite
def bodies(draw):
    spec = draw(st.sampled_from(sorted(REGISTRY.values(), key=lambda s: (s.msg_id, s.direction))))
    return draw(_body(spec)), draw(st.integers(0, 0xFFFF))


@SETTINGS
@given(bodies())
def test_every_message_round_trips(case):
    body, seq = case
    frame = make_frame(body, seq=seq)
    (got,) = StreamDecoder().feed(encode_stream(frame))
    assert got == frame
    assert decode_body(got) == body


@SETTINGS
@given(st.binary(max_size=600))
def test_arbitrary_bytes_raise_only_protocol_errors(data):
    try:
        decode_body(decode_frame(data))
    except ProtocolError:
        pass
    dec = StreamDecoder(max_payload=256)
    for frame in dec.feed(data):  # whatever comes out must be a well-formed frame
        assert isinstance(frame, Frame)


def _stream(n):
    return [make_frame(__import__("firmware_protocol.messages", fromlist=["x"]).PingRequest(nonce=i, data=bytes(range(i % 7 * 40))), seq=i) for i in range(n)]


@SETTINGS
@given(st.data())
def test_single_byte_damage_loses_at_most_the_two_neighbouring_frames(data):
    frames = _stream(8)
    parts = [encode_stream(f) for f in frames]
    wire = bytearray(b"".join(parts))
    pos = data.draw(st.integers(0, len(wire) - 1), label="pos")
    op = data.draw(st.sampled_from(["delete", "insert", "flip"]), label="op")
    if op == "delete":
        del wire[pos]
    elif op == "insert":
        wire.insert(pos, data.draw(st.integers(0, 255), label="byte"))
    else:
        wire[pos] ^= data.draw(st.integers(1, 255), label="mask")
    # Which frame holds byte ``pos``: the damage may cost it and the one next to it.
    ends, acc = [], 0
    for p in parts:
        acc += len(p)
        ends.append(acc)
    hit = next(i for i, e in enumerate(ends) if pos < e)
    chunk = data.draw(st.integers(1, 97), label="chunk")
    dec = StreamDecoder()
    got = []
    for i in range(0, len(wire), chunk):
        got += dec.feed(bytes(wire[i : i + chunk]))
    expected_min = [f for i, f in enumerate(frames) if i not in (hit - 1, hit, hit + 1)]
    assert all(f in frames for f in got), "a damaged frame was delivered"
    assert [f for f in got if f in expected_min] == expected_min
    assert len(frames) - len(got) <= 2


@SETTINGS
@given(st.sampled_from(sorted(REGISTRY.values(), key=lambda s: (s.msg_id, s.direction))), st.binary(max_size=400),
       st.sampled_from([0, 0x01, 0x02, 0x03, 0x04]))
def test_valid_frames_with_arbitrary_payloads_decode_or_raise_protocol_errors(spec, payload, flags):
    # A frame with a correct CRC around any payload, for every message id and direction
    # bit pattern: decoding the body gives a body or a ProtocolError, nothing else.
    frame = Frame(msg_id=spec.msg_id, seq=1, payload=payload, flags=flags)
    (got,) = StreamDecoder().feed(encode_stream(frame))
    try:
        decode_body(got)
    except ProtocolError:
        pass
