"""How fast the RF world synthesises frames: samples/s and frames/s, old code vs new.

Cases (the scene of each config: its targets, noise, ADC, VCO; tick tables compiled from
its waveform with the VCO's true V-f curve, as a counter calibration would measure it):

- ``stepped_1k``: ``examples/stepped.toml`` (1,024 samples, 1,040 ticks at 1 MHz);
- ``fmcw_1k``: ``examples/fmcw.toml`` with ``chirps = 2`` (1,024 samples, 4 elements);
- ``stepped_16k``: ``examples/stepped.toml`` with ``sweeps = 128`` (16,384 samples);
- ``fmcw``: ``examples/fmcw.toml`` as shipped (16,384 samples, 8.26 ms);
- ``default``: the built-in default config (the two-phase switched array).

For each case: CPU time (``time.process_time``) per frame of frames played back to back,
``--repeats`` runs of ``--frames`` frames each, median over the runs; samples/s and frames/s
are per CPU second (one core). ``new_single`` calls ``RfWorld.synthesize_frame`` per frame,
``new_batch`` calls ``synthesize_frames`` with ``--batch`` frames at a time (1k cases) or 4
(larger frames); ``old`` runs ``synthesize_frame`` of the RF world at git revision
``--base`` (default the last commit before the fast path; extracted to a temporary
directory, run in a child process), unless ``--base ''``.

Prints a table and, on the last line, one JSON object: per case and path,
``ms_per_frame``, ``samples_per_s``, ``frames_per_s``.

Usage: ``python bench/synth_rate.py [--base REV] [--frames 40] [--repeats 5] [--batch 32]``
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
#: The last commit with the per-frame RF world the fast path replaced.
BASE = "ec5db43"
CASES = {
    "stepped_1k": ("examples/stepped.toml", ()),
    "fmcw_1k": ("examples/fmcw.toml", ("waveform.chirps=2",)),
    "stepped_16k": ("examples/stepped.toml", ("waveform.sweeps=128",)),
    "fmcw": ("examples/fmcw.toml", ()),
    "default": (None, ()),
}


#: ``--set`` overrides applied to every case (e.g. ``mock.if_filter_order=4``).
EXTRA: list[str] = []


def build(case: str):
    """(world factory, tick tables, frame length s, samples per frame) of a case."""
    from hil.config import load_config
    from hil.schedule import compile_schedule
    from hil.vf_table import VfTable
    from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

    path, overrides = CASES[case]
    cfg = load_config(None if path is None else ROOT / path, overrides=tuple(overrides) + tuple(EXTRA))
    vco = VcoModel(ideal=cfg.mock.ideal_vco, **cfg.mock.vco)
    codes = np.linspace(0, vco.max_code, 257).round().astype(int)
    vf = VfTable(codes, vco.static_frequency(codes))
    sched = compile_schedule(cfg.waveform, vf_table=vf, sample_rate_hz=cfg.timing.sample_rate_hz,
                             gate_delay_s=cfg.timing.gate_delay_s)
    tables = TickTables(sched.tick_period_s, sched.dac_code, sched.element, sched.sample_mask,
                        sched.gate_delay_s)
    tx = getattr(cfg.array, "tx_positions_m", None)
    geometry = (ArrayGeometry(np.asarray(cfg.array.positions_m, float)) if tx is None
                else ArrayGeometry(np.asarray(cfg.array.positions_m, float), tx_positions_m=tx))

    extra = {}
    if getattr(cfg.mock, "if_filter_order", 0):  # only then: the old RF world has no such argument
        from mocks.rf import IfFilter
        extra["if_filter"] = IfFilter(cfg.mock.if_filter_order, cfg.mock.if_cutoff_hz)

    def world():
        return RfWorld(targets=[PointTarget(**dataclasses.asdict(t)) for t in cfg.mock.targets],
                       array=geometry, vco=vco, noise_rms=cfg.mock.noise_rms,
                       adc_bits=cfg.mock.adc_bits, seed=cfg.mock.seed, **extra)

    return world, tables, tables.duration_s, int(np.count_nonzero(sched.sample_mask))


def measure(case: str, path: str, frames: int, repeats: int, batch: int) -> dict:
    make_world, tables, dur, n = build(case)
    world = make_world()
    k = 0
    runs = []
    for rep in range(repeats + 1):  # the first run warms up (plans, caches) and is not counted
        t0s = [(k + i) * dur for i in range(frames)]
        k += frames
        start = time.process_time()
        if path == "new_batch":
            for i in range(0, frames, batch):
                world.synthesize_frames(tables, t0s[i:i + batch])
        else:
            for t0 in t0s:
                world.synthesize_frame(tables, t0)
        if rep:
            runs.append((time.process_time() - start) / frames)
    per = statistics.median(runs)
    return {"ms_per_frame": per * 1e3, "samples_per_s": n / per, "frames_per_s": 1.0 / per,
            "samples_per_frame": n, "frame_s": dur}


def old_figures(base: str, cases: list[str], frames: int, repeats: int) -> dict:
    """Run the ``old`` path in a child process with ``mocks/`` of git revision ``base``."""
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", base, "mocks"], check=True,
                                 capture_output=True).stdout
        tar_path = Path(tmp) / "old.tar"
        tar_path.write_bytes(archive)
        with tarfile.open(tar_path) as tar:
            tar.extractall(tmp, filter="data")
        cmd = [sys.executable, __file__, "--worker-old", tmp, "--frames", str(frames),
               "--repeats", str(repeats), "--cases", ",".join(cases)]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=dict(os.environ)).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default=BASE, help="git revision of the old RF world to compare with "
                    "(default: the commit before the fast path; '' = new code only)")
    ap.add_argument("--frames", type=int, default=40, help="frames per run (1k cases; /4 for larger)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--batch", type=int, default=32, help="frames per synthesize_frames call (1k cases)")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override for every case (new code only), e.g. mock.if_filter_order=4")
    ap.add_argument("--worker-old", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    EXTRA.extend(args.set)
    cases = args.cases.split(",")
    if args.worker_old:  # child: the old mocks/ first on the path
        sys.path.insert(0, args.worker_old)
        import mocks.rf
        assert Path(mocks.rf.__file__).is_relative_to(args.worker_old), mocks.rf.__file__
        res = {}
        for c in cases:
            frames = args.frames if c.endswith("1k") else max(4, args.frames // 4)
            res[c] = measure(c, "old", frames, args.repeats, 1)
        print(json.dumps(res))
        return
    result: dict = {c: {} for c in cases}
    for c in cases:
        small = c.endswith("1k")
        frames = args.frames if small else max(4, args.frames // 4)
        result[c]["new_single"] = measure(c, "new_single", frames, args.repeats, 1)
        result[c]["new_batch"] = measure(c, "new_batch", frames, args.repeats, args.batch if small else 4)
    if args.base:
        for c, fig in old_figures(args.base, cases, args.frames, args.repeats).items():
            result[c]["old"] = fig
            result[c]["speedup_batch_vs_old"] = fig["ms_per_frame"] / result[c]["new_batch"]["ms_per_frame"]
    print(f"{'case':12s} {'samples':>8s} {'path':>10s} {'ms/frame':>9s} {'Msamples/s':>11s} {'frames/s':>9s}")
    for c in cases:
        for path in ("old", "new_single", "new_batch"):
            if path in result[c]:
                r = result[c][path]
                print(f"{c:12s} {r['samples_per_frame']:8d} {path:>10s} {r['ms_per_frame']:9.3f} "
                      f"{r['samples_per_s'] / 1e6:11.2f} {r['frames_per_s']:9.0f}")
    print(json.dumps({"base": args.base, "repeats": args.repeats, "cases": result}))


if __name__ == "__main__":
    main()
