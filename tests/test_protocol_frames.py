"""Frame codec, stream decoder and schema: behaviour a firmware engineer relies on."""
from __future__ import annotations

import struct
import zlib

import pytest

from firmware_protocol import (
    CrcError,
    Frame,
    FrameLengthError,
    IncompatibleFlagsError,
    ProtocolError,
    StreamDecoder,
    decode_body,
    decode_frame,
    encode_frame,
    encode_stream,
    make_frame,
)
from firmware_protocol import messages as m
from firmware_protocol.schema import Direction, decode_payload, encode_payload, lookup, schema_hash


def test_crc_is_iso_hdlc_check_value():
    # The catalogue check value of CRC-32/ISO-HDLC.
    assert zlib.crc32(b"123456789") == 0xCBF43926
    frame = Frame(msg_id=2, seq=1, payload=b"123456789")
    raw = encode_frame(frame)
    assert struct.unpack("<I", raw[-4:])[0] == zlib.crc32(raw[:-4])


def test_header_layout_matches_the_spec():
    raw = encode_frame(Frame(msg_id=0x1234, seq=0xBEEF, payload=b"\xaa\xbb", flags=0x05, node=7))
    assert raw[:10] == bytes([1, 0, 0x05, 7, 0x34, 0x12, 0xEF, 0xBE, 2, 0])
    assert raw[10:12] == b"\xaa\xbb" and len(raw) == 16


def test_errors_name_the_offset():
    raw = bytearray(encode_frame(Frame(msg_id=2, seq=1, payload=b"abc")))
    raw[-1] ^= 0xFF
    with pytest.raises(CrcError, match="offset 13"):
        decode_frame(bytes(raw))
    with pytest.raises(FrameLengthError, match="offset 8"):
        decode_frame(encode_frame(Frame(msg_id=2, seq=1, payload=b"abc")) + b"x")


def test_unknown_incompat_flag_is_refused_but_unknown_flag_is_not():
    body = struct.pack("<BBBBHHH", 1, 0x80, 0, 0, 2, 1, 0)
    with pytest.raises(IncompatibleFlagsError, match="0x80"):
        decode_frame(body + struct.pack("<I", zlib.crc32(body)))
    body = struct.pack("<BBBBHHH", 1, 0, 0x80, 0, 2, 1, 0)
    assert decode_frame(body + struct.pack("<I", zlib.crc32(body))).flags == 0x80


def test_decoder_survives_arbitrary_chunking():
    frames = [make_frame(m.PingRequest(nonce=i, data=bytes([i]) * i), seq=i) for i in range(50)]
    wire = b"".join(encode_stream(f) for f in frames)
    dec = StreamDecoder()
    got = []
    pos = 0
    for size in [1, 2, 3, 5, 7, 250, 1000] * 100:
        got += dec.feed(wire[pos : pos + size])
        pos += size
        if pos >= len(wire):
            break
    assert got == frames
    assert dec.stats.error_count == 0 and dec.buffered == 0


def test_decoder_resyncs_after_garbage_and_truncation():
    a, b = (make_frame(m.PingRequest(nonce=n), seq=n) for n in (1, 2))
    wire_a = encode_stream(a)
    stream = b"\x13\x37garbage\x00" + wire_a[: len(wire_a) // 2] + b"\x00" + encode_stream(b)
    dec = StreamDecoder()
    assert dec.feed(stream) == [b]
    assert dec.stats.error_count == 2 and dec.stats.discarded_bytes > 0


def test_decoder_drops_oversize_without_buffering_it():
    dec = StreamDecoder(max_payload=1024)
    huge = encode_stream(Frame(msg_id=2, seq=1, payload=b"\x01" * 60000))
    small = make_frame(m.PingRequest(nonce=5), seq=3)
    out = []
    bound = 1024 + 14 + (1024 + 14) // 254 + 1  # COBS bound of a 1024-byte payload frame, worked out here
    for i in range(0, len(huge), 512):
        out += dec.feed(huge[i : i + 512])
        assert dec.buffered <= bound
        if i >= 2 * 512:  # refused as soon as it is provably too long, not at its delimiter
            assert dec.stats.errors == {"oversize": 1}
    out += dec.feed(encode_stream(small))
    assert out == [small]
    assert dec.stats.errors == {"oversize": 1}
    # Every byte of the oversize frame but its delimiter is counted as discarded, once.
    assert dec.stats.discarded_bytes == len(huge) - 1
    assert dec.stats.frames == 1 and dec.stats.bytes_in == len(huge) + len(encode_stream(small))


def test_reset_forgets_a_partial_frame_and_decodes_the_next_one():
    dec = StreamDecoder(max_payload=64)
    good = Frame(msg_id=2, seq=4, payload=b"abc")
    dec.feed(encode_stream(Frame(msg_id=2, seq=3, payload=b"x" * 50))[:20])  # cut mid-frame
    dec.reset()
    assert dec.buffered == 0 and dec.stats.discarded_bytes == 20
    assert dec.feed(encode_stream(good)) == [good]
    dec.feed(encode_stream(Frame(msg_id=2, seq=5, payload=b"y" * 200))[:150])  # oversize: now skipping
    dec.reset()
    assert dec.feed(encode_stream(good)) == [good] and dec.stats.frames == 2


@pytest.mark.parametrize("flags", range(8))
def test_frame_flag_properties_read_one_bit_each(flags):
    frame = Frame(msg_id=2, seq=1, payload=b"", flags=flags)
    assert (frame.is_response, frame.is_error, frame.is_stream) == (bool(flags & 1), bool(flags & 2), bool(flags & 4))
    assert all(isinstance(v, bool) for v in (frame.is_response, frame.is_error, frame.is_stream))


def test_frames_are_immutable_values():
    import dataclasses

    frame = Frame(msg_id=2, seq=1, payload=b"ab")
    with pytest.raises(dataclasses.FrozenInstanceError):
        frame.seq = 2  # type: ignore[misc]
    assert {frame: 1}[Frame(msg_id=2, seq=1, payload=b"ab")] == 1  # equal frames hash equal


def test_every_core_message_round_trips_with_defaults():
    for (msg_id, direction), spec in __import__("firmware_protocol.schema", fromlist=["REGISTRY"]).REGISTRY.items():
        body = spec.cls()
        assert decode_payload(spec, encode_payload(body)) == body, spec.name


def test_payloads_extend_append_only():
    spec = lookup(m.MsgId.PING, Direction.RESPONSE)
    full = encode_payload(m.PingResponse(nonce=9, data=b"xy", uptime_s=1.5))
    # An older board that does not send uptime_s: the field takes its default.
    older = full[: -8]
    assert decode_payload(spec, older) == m.PingResponse(nonce=9, data=b"xy", uptime_s=0.0)
    # A newer board that appends a field we do not know: it is ignored.
    assert decode_payload(spec, full + b"\x01\x02\x03") == m.PingResponse(nonce=9, data=b"xy", uptime_s=1.5)


def test_schema_rejects_length_running_past_the_end():
    spec = lookup(m.MsgId.PING, Direction.REQUEST)
    bad = struct.pack("<II", 1, 100) + b"short"
    with pytest.raises(ProtocolError, match="runs past the payload end"):
        decode_payload(spec, bad)


def test_error_response_decodes_as_nak():
    req = make_frame(m.TableCommitRequest(table_id=1, crc32=5), seq=9)
    from firmware_protocol.codec import nak_frame

    nak = decode_body(nak_frame(req, m.Nak(code=5, detail=7, text="bad crc")))
    assert isinstance(nak, m.Nak) and (nak.code, nak.detail, nak.text) == (5, 7, "bad crc")


def test_schema_hash_is_stable_and_sensitive():
    h = schema_hash()
    assert h == schema_hash() and 0 < h < 2**64
    from firmware_protocol import schema as sch

    desc = sch.schema_description()
    desc[0]["fields"][0][1] = "u16"  # a retyped field must change the hash
    import hashlib
    import json

    text = json.dumps(desc, separators=(",", ":"), sort_keys=True)
    assert int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") != h


# ---------------------------------------------------------------- the payload-length limit
def test_a_payload_of_exactly_the_limit_round_trips_and_one_byte_more_is_refused():
    from firmware_protocol.errors import OversizeError
    from firmware_protocol.frame import MAX_PAYLOAD

    full = Frame(msg_id=0x0301, seq=9, payload=bytes(range(256)) * (MAX_PAYLOAD // 256) + b"\x07" * (MAX_PAYLOAD % 256))
    assert len(full.payload) == MAX_PAYLOAD == 0xFFFF  # the 16-bit length field's maximum
    raw = encode_frame(full)
    assert decode_frame(raw) == full
    assert StreamDecoder().feed(encode_stream(full)) == [full]
    with pytest.raises(OversizeError, match=f"{MAX_PAYLOAD + 1} bytes exceeds"):
        encode_frame(Frame(msg_id=0x0301, seq=9, payload=full.payload + b"\x00"))


@pytest.mark.parametrize("limit", [1, 100, 1024])
def test_a_smaller_payload_limit_accepts_exactly_the_limit_and_refuses_one_more(limit):
    from firmware_protocol.errors import OversizeError

    at = Frame(msg_id=2, seq=1, payload=b"\xa5" * limit)
    over = Frame(msg_id=2, seq=2, payload=b"\xa5" * (limit + 1))
    assert decode_frame(encode_frame(at), max_payload=limit) == at
    with pytest.raises(OversizeError, match=f"length field {limit + 1} at offset 8 exceeds the maximum payload of {limit}"):
        decode_frame(encode_frame(over), max_payload=limit)
    dec = StreamDecoder(max_payload=limit)
    assert dec.feed(encode_stream(at) + encode_stream(over) + encode_stream(at)) == [at, at]
    assert dec.stats.error_count == 1


def test_a_frame_of_the_longest_possible_encoding_decodes_when_it_arrives_in_pieces():
    from cobs import cobs

    from firmware_protocol.frame import OVERHEAD
    from firmware_protocol.stream import cobs_max_encoded

    limit = 1024
    bound = cobs_max_encoded(limit + OVERHEAD)
    # Some seq values make the frame's COBS encoding exactly as long as the bound allows.
    frames = (Frame(msg_id=0x0101, seq=s, payload=b"\xa5" * limit, flags=0x01, node=1) for s in range(1, 300))
    frame = next(f for f in frames if len(cobs.encode(encode_frame(f))) == bound)
    wire = encode_stream(frame)
    for cut in (1, len(wire) // 2, len(wire) - 2, len(wire) - 1):
        dec = StreamDecoder(max_payload=limit)
        assert dec.feed(wire[:cut]) + dec.feed(wire[cut:]) == [frame], cut
        assert dec.stats.error_count == 0
    for size in (1, 7, 300):  # many pieces: the partial frame grows across feeds
        dec = StreamDecoder(max_payload=limit)
        assert sum((dec.feed(wire[i : i + size]) for i in range(0, len(wire), size)), []) == [frame], size


def test_a_length_field_that_disagrees_with_the_frame_names_both_sizes():
    raw = encode_frame(Frame(msg_id=2, seq=1, payload=b"abcd"))
    with pytest.raises(FrameLengthError, match=r"length field 4 at offset 8 needs 18 bytes, frame has 17"):
        decode_frame(raw[:12] + raw[13:])


# ---------------------------------------------------------------- payload schema, found by mutation testing
def test_an_older_payload_ending_on_any_field_boundary_decodes_with_defaults_for_the_rest():
    from firmware_protocol.boards import AdcConfigRequest, BoardMsgId

    spec = lookup(BoardMsgId.ADC_CONFIG, Direction.REQUEST)
    body = AdcConfigRequest(sample_rate_hz=1e6, gate_delay_s=6e-7, ticks_per_frame=33280, frame_interval_s=0.05,
                            block_samples=8192, sample_format=1)
    full = encode_payload(body)
    names = ["sample_rate_hz", "gate_delay_s", "ticks_per_frame", "frame_interval_s", "block_samples",
             "sample_format"]
    sizes = [8, 8, 4, 8, 4, 1]
    assert len(full) == sum(sizes)
    default = AdcConfigRequest()
    ends = [sum(sizes[:k]) for k in range(len(sizes) + 1)]
    for k, end in enumerate(ends):
        got = decode_payload(spec, full[:end])
        expected = {n: getattr(body if i < k else default, n) for i, n in enumerate(names)}
        assert {n: getattr(got, n) for n in names} == expected, end
    for end in sorted(set(range(len(full))) - set(ends)):  # inside a field: refused, naming it
        with pytest.raises(ProtocolError, match=f"payload ends at offset {end} inside the field"):
            decode_payload(spec, full[:end])


def test_an_older_payload_ending_before_a_variable_length_field_decodes_with_defaults():
    spec = lookup(m.MsgId.PING, Direction.RESPONSE)
    full = encode_payload(m.PingResponse(nonce=9, data=b"xy", uptime_s=1.5))
    assert decode_payload(spec, full[:4]) == m.PingResponse(nonce=9)
    with pytest.raises(ProtocolError, match="inside the length at offset 4"):
        decode_payload(spec, full[:5])


def test_values_that_do_not_fit_their_wire_field_are_schema_errors():
    from firmware_protocol.errors import SchemaError

    with pytest.raises(SchemaError, match="PING: cannot encode"):
        encode_payload(m.PingRequest(nonce=2**32))
    with pytest.raises(SchemaError, match="PING: cannot encode"):
        encode_payload(m.PingRequest(nonce=-1))
    limit = (1 << 16) - 1  # u16 length prefix of a text field
    nak = decode_body(make_frame(m.Nak(code=1, text="a" * limit), seq=1, error=True))
    assert nak.text == "a" * limit
    with pytest.raises(SchemaError, match=f"NAK.text: {limit + 1} bytes exceed the {limit}-byte field limit"):
        encode_payload(m.Nak(code=1, text="a" * (limit + 1)))


def test_an_error_frame_carries_its_direction_flag_and_the_error_flag():
    ok = make_frame(m.PingResponse(nonce=1), seq=3)
    err = make_frame(m.PingResponse(nonce=1), seq=3, error=True)
    assert ok.is_response and not ok.is_error
    assert err.is_response and err.is_error and not err.is_stream


def test_schema_errors_name_the_offsets():
    spec = lookup(m.MsgId.PING, Direction.REQUEST)
    with pytest.raises(ProtocolError, match=r"PING.data: length 100 at offset 4 runs past the payload end \(13\)"):
        decode_payload(spec, struct.pack("<II", 1, 100) + b"short")
    nak = encode_payload(m.Nak(code=1, detail=2, text="abcd"))
    bad = nak[:-2] + b"\xff" + nak[-1:]  # third character of the text is not UTF-8
    with pytest.raises(ProtocolError, match=rf"NAK.text: invalid UTF-8 at offset {len(nak) - 2}"):
        decode_payload(lookup(m.MsgId.NAK, Direction.RESPONSE), bad)


def test_schema_hash_is_the_documented_digest_of_the_canonical_description():
    import hashlib
    import json

    from firmware_protocol.schema import schema_description

    text = json.dumps(schema_description(), separators=(",", ":"), sort_keys=True)
    assert schema_hash() == int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little")


def test_stream_views_share_stream_payloads_only_and_decode_the_same_bodies():
    block = m.StreamBlock(sample_count=3, block_counter=9, frame_index=1, samples=bytes(range(12)), table_id=2)
    stream = make_frame(block, seq=9)
    answer = make_frame(m.PingResponse(nonce=5, data=b"abc"), seq=4)
    got_stream, got_answer = StreamDecoder(stream_views=True).feed(encode_stream(stream) + encode_stream(answer))
    assert isinstance(got_stream.payload, memoryview) and got_stream.payload.readonly
    assert got_stream == stream and bytes(got_stream.payload) == stream.payload
    assert type(got_answer.payload) is bytes and got_answer == answer  # responses are copies, as always
    viewed = decode_body(got_stream, views=True)
    assert isinstance(viewed.samples, memoryview) and viewed == block == decode_body(got_stream)
