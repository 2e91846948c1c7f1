"""Host CPU per frame against the batch size, without links or mock boards.

What the session does with a batch of ``B`` frames of a config, timed with
``time.process_time`` over ``--frames`` frames for each ``B``: the stream blocks'
message decoding and frame assembly (``decode_body`` + :class:`FrameAssembler`, blocks
encoded beforehand as the mock ADC sends them), the processing (``process_batch``), the
recording (``RecordingWriter.write_frames``, ``flush_interval_s`` of the config) and the CAN
output (tracker every frame, a cycle per ``min_cycle_s``, on python-can's virtual bus
with a BLF log). Not included: the client reader's COBS/CRC decoding (per byte, not per
frame: ``bench/protocol_throughput.py``) and the thread hand-offs.

The frames are the config's mock targets synthesized from the closed form (static point
targets, seeded noise), so the processing finds them as in a session.

Usage: ``python bench/host_batch.py [CONFIG] [--frames 2000] [--batches 1,2,4,8,16,32,64]``
(default config: ``examples/stepped.toml``). JSON on the last line.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from drivers.stream_assembly import FrameAssembler
from firmware_protocol import decode_body, make_frame
from firmware_protocol.messages import SampleFormat, StreamBlock, StreamStatus
from hil.config import load_config
from hil.constants import C
from hil.methods import processing_plan
from hil.output import open_outputs
from hil.recording import RecordingWriter
from hil.schedule import compile_schedule
from hil.vf_table import VfTable

ROOT = Path(__file__).resolve().parents[1]


def _frames(schedule, cfg, n: int, rng) -> np.ndarray:
    iq = np.zeros((n, schedule.n_samples), dtype=np.complex128)
    for t in cfg.mock.targets:
        iq += t.amplitude * np.exp(2j * np.pi * schedule.freq_hz * (2.0 * t.range_m / C))
    iq += (rng.standard_normal(iq.shape) + 1j * rng.standard_normal(iq.shape)) * cfg.mock.noise_rms / np.sqrt(2)
    return np.round(iq.astype(np.complex64) * 32768.0) / 32768.0  # ADC codes, as the ADC board sends


def _blocks(frames: np.ndarray, block_samples: int) -> list:
    out, counter = [], 0
    n = frames.shape[1]
    for k, frame in enumerate(frames):
        codes = np.clip(np.round(frame.view(np.float32) * 32768.0), -32768, 32767).astype("<i2")
        for start in range(0, n, block_samples):
            stop = min(n, start + block_samples)
            status = (StreamStatus.FRAME_START if start == 0 else 0) | (StreamStatus.FRAME_END if stop == n else 0)
            body = StreamBlock(sample_format=int(SampleFormat.CI16), status=int(status), sample_count=stop - start,
                               block_counter=counter, first_sample_index=k * n + start, frame_index=k,
                               samples=codes[2 * start : 2 * stop].tobytes())
            out.append(make_frame(body, seq=counter & 0xFFFF))
            counter += 1
    return out


def measure(cfg, n_frames: int, batch: int, tmp: Path) -> dict:
    vf = VfTable(np.array([0.0, 65535.0]), np.array([cfg.mock.vco["f_min_hz"], cfg.mock.vco["f_max_hz"]]))
    schedule = compile_schedule(cfg.waveform, vf_table=vf, sample_rate_hz=cfg.timing.sample_rate_hz,
                                gate_delay_s=cfg.timing.gate_delay_s)
    rng = np.random.default_rng(1)
    frames = _frames(schedule, cfg, n_frames, rng)
    blocks = _blocks(frames, min(cfg.timing.block_samples, 16380))
    plan = processing_plan(schedule, **cfg.processing.plan_options())
    interval = cfg.bench.frame_interval_s or schedule.frame_duration_s
    writer = RecordingWriter(tmp / f"b{batch}.h5", config_toml="", provenance={}, hello={},
                             schedule_labels=schedule.labels(), schedule_ticks=schedule.ticks(), schedule_attrs={},
                             positions_m=np.zeros(1), n_samples=schedule.n_samples,
                             flush_interval_s=cfg.recording.flush_interval_s, overwrite=True)
    outputs = open_outputs(cfg, frame_period_s=interval, recording_path=tmp / f"b{batch}.h5")
    assembler = FrameAssembler(schedule.n_samples, n_frames)
    times = {"assembly": 0.0, "processing": 0.0, "recording": 0.0, "output": 0.0}
    per_frame = len(blocks) // n_frames
    found = 0
    for first in range(0, n_frames, batch):
        stop = min(n_frames, first + batch)
        t0 = time.process_time()
        done = []
        for frame in blocks[first * per_frame : stop * per_frame]:
            done += assembler.add(decode_body(frame))
        t1 = time.process_time()
        iq = np.stack([f.iq for f in done])
        rows = plan.process_batch(iq, first) if hasattr(plan, "process_batch") else \
            [plan.process(x, first + k) for k, x in enumerate(iq)]
        t2 = time.process_time()
        writer.write_frames(t0_s=[(first + k) * interval for k in range(len(done))], iq=iq,
                            valid=[f.valid for f in done], status=[int(f.status) for f in done],
                            dropped_samples=[0] * len(done), targets=rows)
        t3 = time.process_time()
        for k, r in enumerate(rows):
            outputs.frame(first + k, (first + k) * interval, r)
        t4 = time.process_time()
        found += sum(r.size for r in rows)
        for key, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            times[key] += dt
    writer.close()
    outputs.close()
    ms = {k: v / n_frames * 1e3 for k, v in times.items()}
    return {"batch": batch, **{f"{k}_ms": round(v, 4) for k, v in ms.items()},
            "total_ms": round(sum(ms.values()), 4), "targets_per_frame": found / n_frames}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", nargs="?", default=str(ROOT / "examples" / "stepped.toml"))
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--batches", default="1,2,4,8,16,32,64")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    cfg = load_config(args.config, overrides=args.set)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        measure(cfg, min(200, args.frames), 1, Path(tmp))  # warm-up
        for b in (int(x) for x in args.batches.split(",")):
            r = measure(cfg, args.frames, b, Path(tmp))
            rows.append(r)
            print("  ".join(f"{k} {v}" for k, v in r.items()), flush=True)
    print(json.dumps({"config": args.config, "frames": args.frames, "results": rows}))


if __name__ == "__main__":
    main()
