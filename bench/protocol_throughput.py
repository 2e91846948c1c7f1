"""Protocol throughput: stream-block decoding speed, wire efficiency, table upload times.

Prints a human-readable report, then one JSON object on its last line:

- ``decode_payload_MBps``: frame-payload megabytes (1e6 B) per second through the stream
  decoder (COBS, CRC, header) and the message decoder (StreamBlock fields + samples as a
  numpy view), for STREAM_BLOCK frames carrying 4 KiB of samples, fed in random-size
  chunks of 1 .. 16384 bytes (what USB bulk reads return).
- ``wire_efficiency``: frame payload bytes / bytes on a stream link for those blocks.
- ``sample_wire_efficiency``: sample bytes / bytes on the wire (block header counted as overhead).
- ``table_upload_s_serial|usb|can``: wall time to upload and commit a 65,536-entry
  (uint16) table through the client to a mock board on each link kind.

Usage: ``python bench/protocol_throughput.py [--seconds 2]``
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from drivers.client import Client
from drivers.links import open_link
from drivers.tables import upload_table
from firmware_protocol import StreamDecoder, decode_body, encode_stream, make_frame
from firmware_protocol.messages import BoardKind, SampleFormat, StreamBlock
from mocks.firmware.core import MockFirmware
from mocks.serve import LINK_KINDS, serve

BLOCK_SAMPLE_BYTES = 4096


def make_wire(n_blocks: int, rng: np.random.Generator) -> tuple[bytes, int, int]:
    frames = []
    payload = 0
    for k in range(n_blocks):
        samples = rng.integers(-32768, 32767, size=BLOCK_SAMPLE_BYTES // 2, dtype=np.int16).tobytes()
        body = StreamBlock(
            stream_id=0, sample_format=int(SampleFormat.CI16), sample_count=BLOCK_SAMPLE_BYTES // 4,
            block_counter=k, first_sample_index=k * BLOCK_SAMPLE_BYTES // 4, samples=samples,
        )
        f = make_frame(body, seq=k)
        payload += len(f.payload)
        frames.append(encode_stream(f))
    return b"".join(frames), payload, n_blocks * BLOCK_SAMPLE_BYTES


def bench_decode(seconds: float, rng: np.random.Generator) -> dict[str, float]:
    wire, payload, sample_bytes = make_wire(512, rng)
    cuts = np.cumsum(rng.integers(1, 16385, size=len(wire) // 1000 + 10))
    cuts = cuts[cuts < len(wire)]
    chunks = [wire[a:b] for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(wire)])]
    total_payload = 0
    n_blocks = 0
    t0 = time.perf_counter()
    elapsed = 0.0
    while elapsed < seconds:
        dec = StreamDecoder()
        for chunk in chunks:
            for frame in dec.feed(chunk):
                block = decode_body(frame)
                np.frombuffer(block.samples, dtype="<i2")
                total_payload += len(frame.payload)
                n_blocks += 1
        elapsed = time.perf_counter() - t0
    assert n_blocks % 512 == 0 and dec.stats.error_count == 0
    return {
        "decode_payload_MBps": total_payload / elapsed / 1e6,
        "decode_blocks_per_s": n_blocks / elapsed,
        "wire_efficiency": payload / len(wire),
        "sample_wire_efficiency": sample_bytes / len(wire),
        "mean_chunk_bytes": len(wire) / len(chunks),
    }


def bench_upload(kind: str) -> float:
    fw = MockFirmware(board_kind=BoardKind.MODULATOR, serial=f"BENCH-{kind}")
    served = serve(fw, kind, role="modulator")
    client = Client(open_link(served.url, **served.open_kwargs), timeout=2.0)
    try:
        client.connect()
        table = np.arange(65536, dtype=np.uint16)
        t0 = time.perf_counter()
        upload_table(client, 0, table)
        elapsed = time.perf_counter() - t0
        assert fw.tables.committed[0].n_entries == 65536
        return elapsed
    finally:
        client.close()
        served.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description="wire protocol throughput")
    parser.add_argument("--seconds", type=float, default=2.0, help="decode benchmark duration")
    args = parser.parse_args()
    rng = np.random.default_rng(1)
    result = bench_decode(args.seconds, rng)
    for kind in LINK_KINDS:
        result[f"table_upload_s_{kind}"] = bench_upload(kind)
    for key, value in result.items():
        print(f"{key:28s} {value:12.4f}")
    print(json.dumps({k: round(v, 4) for k, v in result.items()}))


if __name__ == "__main__":
    main()
