"""The seed's worked example (US 8,232,914 B2, Eq. 9) on the mock bench, end to end."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hil.bench import Bench
from hil.config import load_config
from hil.constants import C
from hil.recording import open_recording

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_stepped_seed_example_gives_1000_hz_and_15_m(tmp_path):
    # a test of content: unpaced and inline, so the machine's load cannot change the outcome
    cfg = load_config(EXAMPLES / "stepped_seed.toml", overrides=["mock.realtime=false", "mock.process=inline"])
    wf = cfg.waveform
    # The seed's numbers, as configured: 1000 steps of 1 MHz, one per sample, 100 ms.
    assert (wf.steps, wf.step_hz) == (1000, 1e6)
    assert wf.steps / cfg.timing.sample_rate_hz == 0.1
    with Bench.open(cfg) as bench:
        result = bench.acquire(2, out_path=tmp_path / "r.h5")
        plan = bench_plan(bench)
    assert result.ok and result.invalid_frames == 0
    rows = result.targets_last_frame
    assert len(rows) == 1
    assert abs(rows["range_m"][0] - 15.0) < 0.02  # bin 0.15 m
    # Independent reference: the beat tone in time, from the recorded samples alone
    # (16x zero-padded FFT at the 10 kHz sample clock: 0.6 Hz grid).
    with open_recording(tmp_path / "r.h5") as rec:
        iq = np.asarray(rec.iq[1])
    fs = cfg.timing.sample_rate_hz
    n_fft = 16 * iq.size
    spec = np.abs(np.fft.fft(iq * np.hanning(iq.size), n_fft))
    fp = np.argmax(spec[: n_fft // 2]) * fs / n_fft
    exact = 2 * 15.0 / C * wf.step_hz * fs  # (n df / T) tau = 1000.7 Hz
    assert abs(fp - exact) < 1.0 and round(fp, -1) == 1000.0
    # The plan's Eq. 9 axis puts the reported range at that beat frequency.
    # 1000 MHz per 100 ms = 1e10 Hz/s (the seed writes "1000 MHz/sec" for 1000 MHz per FFT period)
    assert abs(plan.sweep_rate_hz_per_s / 1e10 - 1) < 1e-3
    beat = np.interp(rows["range_m"][0], plan.range_plan.range_m, plan.beat_hz)
    assert abs(beat - fp) < 2.0


def bench_plan(bench):
    from hil.methods import processing_plan

    return processing_plan(bench.schedule, **bench.config.processing.plan_options())
