"""HDF5 compression of recorded radar I/Q: ratio and host CPU speed per filter.

Synthesizes ``--frames`` frames of a config's mock scene through the RF world (its
``[mock]`` noise, ADC bits and targets), then writes them as ``frames/iq`` is written by
:class:`hil.recording.RecordingWriter` (complex64, one chunk per frame, SWMR file of
format v110) with each filter: none, lzf, gzip levels 1/4/6, each also behind the
byte-shuffle filter. Times the writes with ``time.process_time`` (median of
``--repeats``), so the figures are CPU MB/s of raw complex64 samples, and gives the
compressed size. Also times :class:`RecordingWriter` itself with the config key's
choices (``[recording] compression``: none, lzf, gzip).

Usage: ``python bench/recording_compression.py [CONFIG] [--frames 100] [--repeats 3]``
(default ``examples/fmcw.toml``). JSON on the last line.
"""
from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

from hil.config import load_config
from hil.recording import RecordingWriter
from hil.recording.writer import LIBVER
from hil.schedule import compile_schedule
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

ROOT = Path(__file__).resolve().parents[1]
FILTERS = [("none", {}), ("lzf", {"compression": "lzf"}), ("shuffle+lzf", {"compression": "lzf", "shuffle": True})] + [
    (f"{s}gzip-{level}", {"compression": "gzip", "compression_opts": level, "shuffle": bool(s)})
    for level in (1, 4, 6) for s in ("", "shuffle+")]


def _frames(cfg, n: int) -> np.ndarray:
    vco = VcoModel(ideal=True)
    rate, gate = cfg.timing.sample_rate_hz, cfg.timing.gate_delay_s
    sched = compile_schedule(cfg.waveform, vf_table=VfTable.linear(vco.f_min_hz, vco.f_max_hz),
                             sample_rate_hz=rate, gate_delay_s=gate)
    tables = TickTables(tick_period_s=1 / rate, dac_code=sched.dac_code, element=sched.element,
                        sample_mask=sched.sample_mask, gate_delay_s=gate)
    targets = [PointTarget(t.range_m, t.velocity_mps, getattr(t, "azimuth_deg", 0.0), t.amplitude)
               for t in cfg.mock.targets]
    world = RfWorld(targets=targets, array=ArrayGeometry(np.asarray(cfg.array.positions_m, dtype=float)), vco=vco,
                    noise_rms=cfg.mock.noise_rms, adc_bits=cfg.mock.adc_bits, seed=1)
    return np.stack([world.synthesize_frame(tables, k * sched.frame_duration_s).iq for k in range(n)]).astype(
        np.complex64), sched


def _h5(path: Path, frames: np.ndarray, options: dict) -> tuple[float, int]:
    t0 = time.process_time()
    with h5py.File(path, "w", libver=LIBVER) as f:
        ds = f.create_dataset("iq", shape=(0, frames.shape[1]), maxshape=(None, frames.shape[1]), dtype=np.complex64,
                              chunks=(1, frames.shape[1]), **options)
        f.swmr_mode = True
        for k, frame in enumerate(frames):
            ds.resize(k + 1, axis=0)
            ds[k] = frame
        f.flush()
        stored = ds.id.get_storage_size()
    return time.process_time() - t0, stored


def _writer(path: Path, frames: np.ndarray, sched, compression: str | None) -> float:
    writer = RecordingWriter(path, config_toml="", provenance={}, hello={}, schedule_labels=sched.labels(),
                             schedule_ticks=sched.ticks(), schedule_attrs={}, positions_m=np.zeros(1),
                             n_samples=sched.n_samples, compression=compression, flush_interval_s=0.1,
                             overwrite=True)
    t0 = time.process_time()
    for first in range(0, frames.shape[0], 8):  # batches of 8 frames, as the session hands them over
        part = frames[first:first + 8]
        writer.write_frames(t0_s=[0.0] * len(part), iq=part, valid=[True] * len(part), status=[0] * len(part),
                            dropped_samples=[0] * len(part), targets=[None] * len(part))
    writer.close()
    return time.process_time() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", nargs="?", default=str(ROOT / "examples" / "fmcw.toml"))
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    cfg = load_config(args.config)
    frames, sched = _frames(cfg, args.frames)
    raw_mb = frames.nbytes / 1e6
    ms_frame = 1e3 * sched.frame_duration_s
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, options in FILTERS:
            runs = [_h5(Path(tmp) / f"{name}.h5", frames, options) for _ in range(args.repeats)]
            cpu = statistics.median(r[0] for r in runs)
            row = {"filter": name, "ratio": round(raw_mb * 1e6 / runs[0][1], 3), "cpu_MBps": round(raw_mb / cpu, 1),
                   "ms_per_frame": round(1e3 * cpu / args.frames, 3)}
            results.append(row)
            print(f"{name:16s} ratio {row['ratio']:6.3f}  {row['cpu_MBps']:7.1f} MB/s  {row['ms_per_frame']:.3f} ms/frame",
                  flush=True)
        writer_rows = []
        for compression in (None, "lzf", "gzip"):
            cpu = statistics.median(_writer(Path(tmp) / "w.h5", frames, sched, compression) for _ in range(args.repeats))
            writer_rows.append({"compression": compression or "none", "ms_per_frame": round(1e3 * cpu / args.frames, 3)})
            print(f"RecordingWriter compression={compression or 'none'}: {writer_rows[-1]['ms_per_frame']} ms/frame "
                  f"(frame {ms_frame:.2f} ms)", flush=True)
    print(json.dumps({"config": args.config, "frames": args.frames, "frame_MB": round(raw_mb / args.frames, 4),
                      "frame_duration_ms": round(ms_frame, 3), "filters": results, "writer": writer_rows}))


if __name__ == "__main__":
    main()
