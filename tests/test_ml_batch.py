"""The ML refinement vectorised over a batch's frames (MlRefiner.refine_batch) gives each
frame what it gave before, and what it gives one frame at a time.

Reference values: the estimates of the previous, frame-by-frame implementation (commit
b393c2d, double-precision phases) on the same seeded frames, printed by running this file
as a script on that commit. The present one forms phases in single precision and sums in
another order, so the tolerance is 2e-5 m and 2e-5 m/s: 1/50 of the Cramér-Rao bound's
standard deviation at these SNRs (bench/accuracy_003.py checks the bound itself) and 1/15,000
of a range bin.

The frames are the closed form of docs/conventions.md (moving point targets, seeded noise);
nothing of the processing is mocked.
"""
from __future__ import annotations

import numpy as np
import pytest

from hil.constants import C
from hil.methods import processing_plan
from hil.methods.fmcw_sawtooth import FmcwSawtooth
from hil.methods.stepped import SteppedSweep
from hil.schedule import compile_schedule
from hil.vf_table import VfTable

VF = VfTable(np.array([0.0, 65535.0]), np.array([76.0e9, 77.0e9]))
# The shipped examples' waveforms (examples/stepped.toml, examples/fmcw.toml) and scenes.
CASES = {
    "stepped": (SteppedSweep(76.3e9, 2e6, 128, sweeps=8, settle_ticks=0, flyback_ticks=2), 1e6, 0.9e-6,
                [(10.0, 0.0, 0.1), (33.0, 2.0, 0.05), (58.0, -1.0, 0.03)], 0.001, {"window": "hann", "pfa": 1e-6}),
    "fmcw": (FmcwSawtooth(76.2e9, 500e6, 512, 32, flyback_ticks=4, elements=(0, 1, 2, 3)), 2e6, 0.3e-6,
             [(8.0, 0.0, 0.2), (45.0, 3.0, 0.05), (90.0, -12.0, 0.02)], 0.002,
             {"window": "hann", "n_fft": 1024, "pfa": 1e-6, "min_range_m": 1.0, "max_range_m": 120.0,
              "max_targets": 16}),
}
# Previous implementation's (range_m, velocity_mps) per frame, NaN velocity: not measured.
NAN = float("nan")
REFERENCE = {
    "stepped": [[(9.999912913115157, NAN), (33.07744064542902, NAN), (57.961441758664286, NAN)],
                [(10.000003056768355, NAN), (33.07747726651946, NAN), (57.96079092171007, NAN)],
                [(9.999925999158673, NAN), (33.07759287510688, NAN), (57.960837566024175, NAN)],
                [(10.000035049942612, NAN), (33.077461363108, NAN), (57.96090859705062, NAN)]],
    "fmcw": [[(7.99999732693557, -2.9104371000359434e-06), (45.012361886290904, 2.9999965053182236),
              (89.95067372441059, -12.000095404623988)],
             [(7.999999554135064, -1.7252759995355036e-05), (45.01239990553742, 2.999989665473315),
              (89.9504955654787, -12.000043683529583)],
             [(8.000004342824427, -5.237016845352187e-07), (45.012377930837914, 2.9999935343932598),
              (89.95049906509085, -12.000034962741353)],
             [(8.000001649581327, 5.765741343969197e-06), (45.01239651362986, 2.9999371537294297),
              (89.95056235230004, -12.000001698599833)]],
}
TOL = 2e-5


def _case(name, n_frames=4, seed=5):
    waveform, rate, gate, targets, noise, options = CASES[name]
    schedule = compile_schedule(waveform, vf_table=VF, sample_rate_hz=rate, gate_delay_s=gate)
    rng = np.random.default_rng(seed)
    iq = np.zeros((n_frames, schedule.n_samples), dtype=np.complex128)
    for range_m, velocity_mps, amplitude in targets:
        iq += amplitude * np.exp(4j * np.pi * schedule.freq_hz * (range_m + velocity_mps * schedule.t_s) / C)
    iq += (rng.standard_normal(iq.shape) + 1j * rng.standard_normal(iq.shape)) * noise / np.sqrt(2)
    return schedule, iq.astype(np.complex64), options


@pytest.mark.parametrize("name", sorted(CASES))
def test_batch_estimates_match_the_previous_implementation(name):
    schedule, frames, options = _case(name)
    rows = processing_plan(schedule, **options).process_batch(frames, 0)
    got = np.array([[(r["range_m"], r["velocity_mps"]) for r in frame] for frame in rows])
    expected = np.array(REFERENCE[name])
    assert got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=0, atol=TOL)
    assert np.array_equal(np.isnan(got), np.isnan(expected))


@pytest.mark.parametrize("name", sorted(CASES))
def test_refine_batch_equals_frame_by_frame_bit_for_bit(name):
    schedule, frames, options = _case(name, n_frames=5, seed=9)
    ml = processing_plan(schedule, **options).ml
    truth = np.array([t[0] for t in CASES[name][3]])
    rates = np.array([t[1] for t in CASES[name][3]])
    rng = np.random.default_rng(2)
    # frames with 3, 1, 0, 2 and 3 targets, given out of frame order
    frame = np.array([4, 0, 3, 0, 1, 4, 3, 0, 4])
    pick = np.array([0, 1, 2, 0, 1, 2, 1, 2, 1])
    start_r = truth[pick] + rng.uniform(-0.05, 0.05, pick.size)
    start_v = rates[pick] + rng.uniform(-0.05, 0.05, pick.size) if ml.with_rate else None
    r, v = ml.refine_batch(frames, start_r, frame, start_v)
    for k in np.unique(frame):
        mine = frame == k
        r1, v1 = ml.refine(frames[k], start_r[mine], None if start_v is None else start_v[mine])
        assert r[mine].tobytes() == r1.tobytes() and v[mine].tobytes() == v1.tobytes()
    # the three targets of frame 4 converge to the likelihood's maxima the plan finds from its detections
    plan_rows = processing_plan(schedule, **options).process(frames[4], 4)
    np.testing.assert_allclose(np.sort(r[frame == 4]), plan_rows["range_m"], rtol=0, atol=1e-4)


def test_refine_batch_refuses_mismatched_lengths():
    schedule, frames, options = _case("stepped", n_frames=2)
    ml = processing_plan(schedule, **options).ml
    with pytest.raises(ValueError, match="differ in shape"):
        ml.refine_batch(frames, [10.0, 33.0], [0])


if __name__ == "__main__":  # print the reference values of the implementation at hand
    for case in sorted(CASES):
        sched, iq, opts = _case(case)
        print(case, [[(float(r["range_m"]), float(r["velocity_mps"])) for r in rows]
                     for rows in [processing_plan(sched, **opts).process(f, k) for k, f in enumerate(iq)]])
