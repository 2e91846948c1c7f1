"""The shared test vectors are the contract: they must match the codec and the generator."""
from __future__ import annotations

import json

import pytest

from firmware_protocol import ProtocolError, StreamDecoder, decode_body, decode_frame
from firmware_protocol.testvectors import VECTOR_DIR, build_vectors, render


@pytest.mark.parametrize("stem", sorted(build_vectors()))
def test_vector_files_do_not_drift_from_the_generator(stem):
    on_disk = (VECTOR_DIR / f"{stem}.json").read_text()
    assert on_disk == render(build_vectors()[stem]), (
        f"{stem}.json differs from the generator: run `python -m firmware_protocol.testvectors --write`"
        " and review the diff (a wire-format change must be deliberate)"
    )


def _load(stem):
    return json.loads((VECTOR_DIR / f"{stem}.json").read_text())["vectors"]


@pytest.mark.parametrize("vec", _load("frames_valid"), ids=lambda v: v["name"])
def test_valid_vectors_decode_to_their_fields(vec):
    frame = decode_frame(bytes.fromhex(vec["raw_hex"]))
    (streamed,) = StreamDecoder().feed(bytes.fromhex(vec["stream_hex"]))
    assert streamed == frame
    assert {k: getattr(frame, k) for k in ("version", "flags", "node", "msg_id", "seq")} == {
        k: vec["frame"][k] for k in ("version", "flags", "node", "msg_id", "seq")
    }
    body = decode_body(frame)
    assert type(body).__name__ == vec["message"]
    for name, value in vec["fields"].items():
        got = getattr(body, name)
        if isinstance(value, str) and value.startswith("0x"):
            value = int(value, 16)  # u64 values are hex strings in the vector files
        assert (got.hex() if isinstance(got, bytes) else got) == value, name


@pytest.mark.parametrize("vec", _load("frames_invalid"), ids=lambda v: v["name"])
def test_invalid_vectors_fail_with_their_error_kind(vec):
    if vec["raw_hex"] is not None:
        with pytest.raises(ProtocolError) as info:
            decode_frame(bytes.fromhex(vec["raw_hex"]), max_payload=vec["max_payload"])
        assert info.value.kind == vec["error"]
    dec = StreamDecoder(max_payload=vec["max_payload"])
    assert dec.feed(bytes.fromhex(vec["stream_hex"])) == []
    assert dec.stats.errors == {vec["error"]: 1}
