"""Shared test vectors: the contract every implementation of the protocol is checked against.

``python -m firmware_protocol.testvectors --write`` regenerates
``firmware_protocol/vectors/*.json``; ``tests/test_vectors.py`` fails if the files and the
generator drift apart. Each vector gives the raw frame and its stream-link form in hex, and
either the decoded fields or the expected error kind.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import struct
import zlib
from pathlib import Path
from typing import Any

from cobs import cobs

from firmware_protocol import boards as b
from firmware_protocol import messages as m
from firmware_protocol.codec import decode_body, make_frame, nak_frame
from firmware_protocol.frame import Frame, decode_frame, encode_frame
from firmware_protocol.schema import schema_hash
from firmware_protocol.stream import encode_stream

VECTOR_DIR = Path(__file__).with_name("vectors")


def _body_fields(body: Any) -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(body):
        v = getattr(body, f.name)
        if isinstance(v, bytes):
            v = v.hex()
        elif isinstance(v, int) and v >= 2**53:
            v = f"0x{v:016x}"  # JSON numbers above 2**53 lose precision in many parsers
        out[f.name] = v
    return out


def _frame_fields(frame: Frame) -> dict[str, Any]:
    return {
        "version": frame.version, "incompat_flags": frame.incompat_flags, "flags": frame.flags,
        "node": frame.node, "msg_id": frame.msg_id, "seq": frame.seq, "payload_len": len(frame.payload),
    }


def _valid(name: str, frame: Frame) -> dict[str, Any]:
    raw = encode_frame(frame)
    body = decode_body(frame)
    return {
        "name": name,
        "raw_hex": raw.hex(),
        "stream_hex": encode_stream(frame).hex(),
        "frame": _frame_fields(frame),
        "message": type(body).__name__,
        "fields": _body_fields(body),
    }


def valid_vectors() -> list[dict[str, Any]]:
    """One vector per message body, with representative field values."""
    H = schema_hash()
    req = make_frame(m.TableCommitRequest(table_id=1, crc32=0xCBF43926), seq=41)
    frames = [
        ("hello_request", make_frame(m.HelloRequest(proto_min=1, proto_max=1, schema_hash=H, host="radar-hil"), seq=1)),
        ("hello_response", make_frame(m.HelloResponse(
            proto_min=1, proto_max=1, fw_major=1, fw_minor=2, fw_patch=3, board_kind=int(m.BoardKind.ADC),
            schema_hash=H, max_payload=65535, table_slots=4, table_capacity=65536, capabilities=0x3,
            serial="ADC-0001", board_name="mock ADC board"), seq=1)),
        ("ping_request", make_frame(m.PingRequest(nonce=0xDEADBEEF, data=b"\x00\x01\x02\xff"), seq=2)),
        ("ping_response", make_frame(m.PingResponse(nonce=0xDEADBEEF, data=b"\x00\x01\x02\xff", uptime_s=12.5), seq=2)),
        ("status_request", make_frame(m.StatusRequest(), seq=3)),
        ("status_response", make_frame(m.StatusResponse(state=1, selected_table=2, requests=10, replays=1, rx_errors=0, naks=2, frames_done=7), seq=3)),
        ("table_begin_request", make_frame(m.TableBeginRequest(table_id=1, table_kind=1, entry_size=2, n_entries=65536), seq=40)),
        ("table_begin_response", make_frame(m.TableBeginResponse(table_id=1, n_bytes=131072), seq=40)),
        ("table_chunk_request", make_frame(m.TableChunkRequest(table_id=1, offset=4096, data=bytes(range(16))), seq=42)),
        ("table_chunk_response", make_frame(m.TableChunkResponse(table_id=1, offset=4096, length=16), seq=42)),
        ("table_commit_request", req),
        ("table_commit_response", make_frame(m.TableCommitResponse(table_id=1, crc32=0xCBF43926, n_entries=65536), seq=41)),
        ("table_commit_nak", nak_frame(req, m.Nak(code=int(m.NakCode.TABLE_CRC_MISMATCH), detail=0x12345678, text="CRC mismatch"))),
        ("table_select_request", make_frame(m.TableSelectRequest(table_id=1), seq=43)),
        ("table_select_response", make_frame(m.TableSelectResponse(table_id=1), seq=43)),
        ("arm_request", make_frame(m.ArmRequest(n_frames=10), seq=50)),
        ("arm_response", make_frame(m.ArmResponse(state=1), seq=50)),
        ("trigger_request", make_frame(m.TriggerRequest(n_frames=10), seq=51)),
        ("trigger_response", make_frame(m.TriggerResponse(state=2, first_frame=0), seq=51)),
        ("abort_request", make_frame(m.AbortRequest(), seq=52)),
        ("abort_response", make_frame(m.AbortResponse(state=0), seq=52)),
        ("stream_block", make_frame(m.StreamBlock(
            stream_id=0, sample_format=int(m.SampleFormat.CI16), status=int(m.StreamStatus.FRAME_START),
            sample_count=4, block_counter=7, first_sample_index=28, dropped=0, frame_index=1,
            samples=struct.pack("<8h", 1, -1, 32767, -32768, 0, 0, 256, -256)), seq=7)),
        ("stream_block_table_2", make_frame(m.StreamBlock(
            stream_id=0, sample_format=int(m.SampleFormat.CI16), status=int(m.StreamStatus.FRAME_START),
            sample_count=1, block_counter=8, first_sample_index=32, dropped=0, frame_index=2,
            samples=struct.pack("<2h", 3, -3), table_id=2), seq=8)),
        ("adc_table_next_request", make_frame(b.AdcTableNextRequest(table_id=2), seq=60)),
        ("adc_table_next_response", make_frame(b.AdcTableNextResponse(table_id=2, first_frame=17), seq=60)),
    ]
    return [_valid(name, f) for name, f in frames]


def _with_crc(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


def invalid_vectors() -> list[dict[str, Any]]:
    """Frames that must be refused, with the error kind (``ProtocolError.kind``)."""
    good = encode_frame(make_frame(m.PingRequest(nonce=1), seq=9))
    bad_crc = good[:-1] + bytes([good[-1] ^ 0x01])
    flipped_payload = good[:10] + bytes([good[10] ^ 0x80]) + good[11:]
    bad_len = _with_crc(good[:8] + struct.pack("<H", 99) + good[10:-4])
    incompat = _with_crc(good[:1] + b"\x01" + good[2:-4])
    bad_version = _with_crc(b"\x07" + good[1:-4])
    truncated = good[:9]
    oversize = _with_crc(struct.pack("<BBBBHHH", 1, 0, 0, 0, 2, 1, 0xFFFF) + bytes(8))
    cases = [
        ("bad_crc", bad_crc, "crc"),
        ("flipped_payload_bit", flipped_payload, "crc"),
        ("length_field_mismatch", bad_len, "length"),
        ("unknown_incompat_flag", incompat, "incompatible"),
        ("unsupported_version", bad_version, "incompatible"),
        ("truncated_header", truncated, "truncated"),
        ("oversized_length", oversize, "oversize"),
    ]
    out = [
        {"name": n, "raw_hex": raw.hex(), "stream_hex": (cobs.encode(raw) + b"\x00").hex(), "error": kind,
         "max_payload": 1024 if n == "oversized_length" else 65535}
        for n, raw, kind in cases
    ]
    # A stream-only defect: COBS code byte pointing past the end of the chunk.
    out.append({"name": "broken_cobs", "raw_hex": None, "stream_hex": "05010203" + "00", "error": "framing", "max_payload": 65535})
    return out


def crc_vectors() -> list[dict[str, Any]]:
    """CRC-32/ISO-HDLC check values."""
    return [
        {"input_ascii": "123456789", "crc32": "cbf43926"},
        {"input_ascii": "", "crc32": "00000000"},
        {"input_hex": "00" * 4, "crc32": f"{zlib.crc32(bytes(4)):08x}"},
    ]


def build_vectors() -> dict[str, Any]:
    """Everything the vector files contain, keyed by file stem."""
    return {
        "frames_valid": {"schema_hash": f"{schema_hash():016x}", "vectors": valid_vectors()},
        "frames_invalid": {"vectors": invalid_vectors()},
        "crc32": {"algorithm": "CRC-32/ISO-HDLC (zlib.crc32)", "vectors": crc_vectors()},
    }


def render(doc: Any) -> str:
    return json.dumps(doc, indent=1, sort_keys=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="write the vector files")
    args = parser.parse_args(argv)
    for stem, doc in build_vectors().items():
        path = VECTOR_DIR / f"{stem}.json"
        if args.write:
            path.write_text(render(doc))
            print(f"wrote {path}")
        else:
            print(render(doc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
