"""How fast the mock ADC's stream path carries blocks, without the RF world.

A :class:`~mocks.boards.adc.MockAdcBoard` whose player returns a precomputed frame (no
synthesis) streams unpaced on a link of ``--kind`` (default "tcp", the link of every
board with ``[mock] process = "separate"``); the host side is the real driver stack
(``open_link`` -> ``Client`` reader -> ``ADCBoard.frames``: COBS and CRC decoding, frame
assembly). Both ends run in this process, so the figures bound what the mock's encoding
(StreamBlock -> frame -> CRC -> COBS), its board runner and the link's two ends sustain
together. Prints, per frame size, frames (blocks) per second and MB/s of samples, and one
JSON object on its last line.

Usage: ``python bench/mock_stream_rate.py [--kind tcp] [--seconds 3]``
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from drivers.boards import ADCBoard
from drivers.client import Client
from drivers.links import open_link
from mocks.boards.adc import MockAdcBoard
from mocks.rf.synth import FrameSamples
from mocks.serve import serve

CASES = ((1024, 1024), (16375, 16375), (65500, 16375))  # (samples per frame, samples per block)


def measure(kind: str, ticks: int, block: int, seconds: float) -> dict:
    codes = np.random.default_rng(1).integers(-2000, 2000, (ticks, 2)).astype(np.int16)
    frame = FrameSamples(iq=(codes[:, 0] + 1j * codes[:, 1]).astype(np.complex64), codes=codes, clipped=False)
    fw = MockAdcBoard(lambda mask, tick, gate, t0s: [frame] * len(t0s), realtime=False)
    served = serve(fw, kind, role="adc")
    board = ADCBoard(Client(open_link(served.url, **served.open_kwargs), timeout=2.0))
    try:
        board.connect()
        board.configure(sample_rate_hz=20e6, gate_delay_s=0.0, ticks_per_frame=ticks, block_samples=block)
        board.upload_gate_mask(0, np.ones(ticks, bool))
        board.select(0)
        n = max(50, int(seconds * 2e7 / (ticks * 4) * 4))  # about `seconds` at ~80 MB/s, at least 50
        n = min(n, int(seconds * 8000))
        board.arm(n)
        t0 = time.perf_counter()
        board.trigger(n)
        valid = sum(f.valid for f in board.frames(n, ticks, timeout=10.0))
        wall = time.perf_counter() - t0
    finally:
        board.close()
        served.stop()
    blocks = n * -(-ticks // min(block, board.config.block_samples if board.config else block))
    return {"kind": kind, "samples_per_frame": ticks, "block_samples": block, "frames": n, "valid": valid,
            "frames_per_s": n / wall, "blocks_per_s": blocks / wall, "sample_MBps": n * ticks * 4 / wall / 1e6}


def main() -> None:
    parser = argparse.ArgumentParser(description="mock ADC stream path rate, no RF world")
    parser.add_argument("--kind", default="tcp", choices=("tcp", "serial", "usb", "can"))
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    rows = []
    for ticks, block in CASES:
        row = measure(args.kind, ticks, block, args.seconds)
        rows.append(row)
        print(f"{args.kind} {ticks:6d} samples/frame, blocks of {block:5d}: {row['valid']}/{row['frames']} valid, "
              f"{row['frames_per_s']:8.0f} frames/s, {row['blocks_per_s']:8.0f} blocks/s, "
              f"{row['sample_MBps']:7.1f} MB/s", flush=True)
    import os
    print(json.dumps({"load_average": round(os.getloadavg()[0], 2),
                      "runs": [{k: (round(v, 2) if isinstance(v, float) else v) for k, v in r.items()} for r in rows]}))


if __name__ == "__main__":
    main()
