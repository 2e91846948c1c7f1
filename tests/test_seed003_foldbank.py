"""The Doppler bank's target search (hil.processing.foldclean) with the bank on: weaker targets
kept, several fast targets each at its own fold, no ghosts within the fold, and no fold guessed.

Run on main before this search (8e54891: the bank's global floor 30 dB under each target, one
target's spread biasing another's fold choice), 21 of these 47 fail: every weak-target case
(not reported), 6 of the 8 three-target scenes (3-24 rows, or a fold off), 2 of the 4
within-fold scenes (ghosts, a fold off), one same-speed pair (band_hop at -20 m/s), the
low-SNR fold test (docs/reviews/2026-12-16-session7-review.md 4.0, 4.1, 4.1b); the others
guard what main already did right (the last one, which main gets right, failed on this
search's first pick of the 8 strongest peaks only). The last 3 (review 8, 1.1: band_hop, a
strong target and a weak one near it, the example's set-up) fail on main 21752a0 (the strong
one a fold off; 8 and 16 rows)."""
from __future__ import annotations

import numpy as np
import pytest

from hil.processing.foldclean import MODEL_ERROR
from mocks.rf import PointTarget

from test_seed003_velocity_fold import KINDS, _rows

BANK = {"max_speed_mps": 40.0}


def _check(rows, t_mid, truth, range_tol=0.05, rate_tol=0.1):
    """Exactly the scene's targets, each within the tolerances (range at the frame's mid time)."""
    assert rows.size == len(truth), rows[["range_m", "velocity_mps", "power_db"]]
    for r0, v in truth:
        k = int(np.argmin(np.abs(rows["range_m"] - (r0 + v * t_mid))))
        assert abs(rows["range_m"][k] - (r0 + v * t_mid)) < range_tol, (r0, v, rows[["range_m", "velocity_mps"]])
        assert abs(rows["velocity_mps"][k] - v) < rate_tol, (r0, v, rows[["range_m", "velocity_mps"]])


@pytest.mark.parametrize("kind", sorted(KINDS))
@pytest.mark.parametrize("speeds", [(0.0, 0.0), (12.0, 12.0), (0.0, -15.0)])
def test_a_target_35_db_under_a_strong_one_is_reported_with_the_bank_on(kind, speeds):
    strong, weak = 0.5, 0.5 * 10 ** (-35 / 20)  # the weak one still ~40 dB over the noise
    plan, rows, t_mid = _rows(kind, [PointTarget(10.0, speeds[0], 0.0, strong), PointTarget(50.0, speeds[1], 0.0, weak)],
                              **BANK)
    assert plan.bank is not None and plan.bank.n_hyp == 11
    _check(rows, t_mid, [(10.0, speeds[0]), (50.0, speeds[1])], range_tol=0.02, rate_tol=0.05)
    assert rows["power_db"][0] - rows["power_db"][1] == pytest.approx(35.0, abs=1.5)


# Three targets at random speeds within +-38 m/s (bench/velocity_fold_003.py's draw, seeds 7
# and 8, which the search was not developed on): noise seed, [(range at t = 0, rate, amplitude)].
THREE = {
    "pn_stepped": [(43, [(41.68, 32.20, 0.026), (48.99, 30.25, 0.070), (56.14, 18.97, 0.081)]),  # main: 16 rows
                   (14, [(6.43, 29.97, 0.053), (33.60, 26.44, 0.085), (45.07, -18.13, 0.020)])],  # main: right
    "band_hop": [(14, [(8.57, 29.60, 0.054), (23.42, 22.39, 0.067), (47.44, -28.13, 0.031)]),  # main: a fold off
                 (27, [(29.16, 4.94, 0.040), (31.41, -19.18, 0.038), (44.50, 33.42, 0.061)]),  # main: 4 rows
                 (34, [(7.36, 4.23, 0.028), (28.07, 15.66, 0.034), (42.48, 16.28, 0.089)])],  # main: right here
    "bitreversed": [(14, [(6.43, 29.97, 0.053), (33.60, 26.44, 0.085), (45.07, -18.13, 0.020)]),  # main: 24 rows
                    (21, [(20.16, -13.38, 0.044), (34.33, 23.75, 0.060), (43.80, 26.67, 0.027)]),  # main: 17 rows
                    (43, [(14.29, 9.15, 0.074), (23.36, -19.77, 0.070), (28.18, 24.79, 0.059)])],  # main: 5 rows
}


@pytest.mark.parametrize("kind, seed, scene", [(k, s, sc) for k, cases in THREE.items() for s, sc in cases])
def test_three_fast_targets_are_three_rows_each_at_its_range_and_fold(kind, seed, scene):
    _, rows, t_mid = _rows(kind, [PointTarget(r, v, 0.0, a) for r, v, a in scene], seed=seed, **BANK)
    _check(rows, t_mid, [(r, v) for r, v, _ in scene])


# Within the fold (|v| <= 3.6 m/s), bench/scenes_003.py --seed 3 scenes on which main's bank
# added ghosts (bitreversed: 11-13 rows) or took a fold off (band_hop: 32.04 m, 0 m/s read at
# 31.46 m, +7.60 m/s), every noise seed (the review's reproduction); main gets the last two
# right in this set-up (in scenes_003's, the third had a fold off).
WITHIN = [("bitreversed", [(22.98, 1.58, 0.073), (51.67, 2.65, 0.116), (13.43, -1.63, 0.087)]),
          ("band_hop", [(29.89, -2.58, 0.017), (21.77, 0.01, 0.017), (32.04, 0.0, 0.019)]),
          ("band_hop", [(13.64, 3.03, 0.01), (38.35, -0.93, 0.068), (28.21, 2.82, 0.107)]),
          ("pn_stepped", [(22.98, 1.58, 0.073), (51.67, 2.65, 0.116), (13.43, -1.63, 0.087)])]


@pytest.mark.parametrize("seed", [3, 4])
@pytest.mark.parametrize("kind, scene", WITHIN)
def test_within_the_fold_the_bank_adds_no_ghost_and_no_fold_error(kind, scene, seed):
    _, rows, t_mid = _rows(kind, [PointTarget(r, v, 0.0, a) for r, v, a in scene], seed=seed, **BANK)
    _check(rows, t_mid, [(r, v) for r, v, _ in scene])


# The seed's stated advantages (issue 6 item 11), with the bank on: a target at zero relative
# speed is detected, and two targets at the same speed at different ranges are separated.
@pytest.mark.parametrize("kind", sorted(KINDS))
@pytest.mark.parametrize("scene", [[(30.0, 0.0, 0.05)], [(20.0, 0.0, 0.05), (45.0, 0.0, 0.03)],
                                   [(15.0, 8.0, 0.05), (40.0, 8.0, 0.03)], [(12.0, -20.0, 0.04), (35.0, -20.0, 0.04)]])
def test_zero_speed_and_same_speed_targets_are_reported_with_the_bank_on(kind, scene):
    _, rows, t_mid = _rows(kind, [PointTarget(r, v, 0.0, a) for r, v, a in scene], **BANK)
    _check(rows, t_mid, [(r, v) for r, v, _ in scene], range_tol=0.02, rate_tol=0.05)


def test_band_hop_at_a_low_snr_reports_no_wrong_fold():
    # Its fold contrast is 0.7 %: at 0.0012 FS (-2.4 dB per sample) the likelihood cannot always
    # tell one fold from the next; then the velocity is NaN, never a fold off (main: 5 of 16 off).
    rng = np.random.default_rng(11)
    nan = 0
    for s in range(12):
        r0, v0 = rng.uniform(8, 60), rng.uniform(-20, 20)
        _, rows, t_mid = _rows("band_hop", [PointTarget(r0, v0, 0.0, 0.0012)], seed=100 + s, **BANK)
        assert rows.size == 1, rows
        assert abs(rows["range_m"][0] - (r0 + v0 * t_mid)) < 1.0  # a fold moves it 0.58 m
        v = rows["velocity_mps"][0]
        if np.isnan(v):
            nan += 1
        else:
            assert abs(v - v0) < 0.3, (r0, v0, v)
            assert abs(rows["range_m"][0] - (r0 + v0 * t_mid)) < 0.1
    assert nan < 12  # and not every fold withheld


@pytest.mark.parametrize("kind", sorted(KINDS))
@pytest.mark.parametrize("speed", [0.0, 12.0, -20.0])
def test_a_fitted_target_leaves_less_than_the_model_error_floor(kind, speed):
    # The floor a further target must clear is MODEL_ERROR times the fitted model's own power per
    # hypothesis and bin (docs/methods.md): a 0.5 FS target's fit leaves at least 10 dB less
    # than that wherever the model is 50 dB over the noise (measured: -48 to -53 dB).
    plan, rows, _ = _rows(kind, [PointTarget(14.0, speed, 0.0, 0.5)], **BANK)
    assert rows.size == 1
    x = plan._bank_frames[0]
    model = plan._bank_ml.fitted(x, rows["range_m"], rows["velocity_mps"]).astype(np.complex64)
    left = plan.detector.integrate(plan._bank_of(x - model))
    own = plan.detector.integrate(plan._bank_of(model))
    noise = np.median(left)
    cells = own > 1e5 * noise
    assert cells.sum() >= 20  # the main lobes and, where scrambled, the spread
    assert np.max((left[cells] - noise) / own[cells]) < 0.1 * MODEL_ERROR


def test_a_bitreversed_target_outnumbered_by_its_copies_is_one_row():
    # bench/accuracy_003.py's 8-sweep bank variant, 20 dB per sample, trial 55 of seed 1: the
    # copies one fold off (N / 2^m bins away, near the target's level) were 8 of the strongest
    # peaks, the target's own not among them; a copy was fitted and the frame gave 16 rows.
    from hil.methods import processing_plan
    from hil.schedule import compile_schedule
    from hil.vf_table import VfTable
    from mocks.rf import ArrayGeometry, RfWorld, TickTables, VcoModel

    vco = VcoModel(ideal=True)
    wf = {"kind": "bitreversed", "f_start_hz": 76.3e9, "step_hz": 2e6, "steps": 128, "sweeps": 8, **BANK}
    sched = compile_schedule(wf, vf_table=VfTable.linear(vco.f_min_hz, vco.f_max_hz), sample_rate_hz=1e6,
                             gate_delay_s=0.9e-6)
    tables = TickTables(tick_period_s=1e-6, dac_code=sched.dac_code, element=sched.element,
                        sample_mask=sched.sample_mask, gate_delay_s=0.9e-6)
    r0, v = 22.054711919595896, -11.543606521234832
    world = RfWorld(targets=[PointTarget(r0, v, 0.0, 0.1)], array=ArrayGeometry(np.array([0.0])), vco=vco,
                    noise_rms=0.1 / np.sqrt(200.0), adc_bits=16, seed=100003 + 55)
    rows = processing_plan(sched, min_range_m=1.0).process(world.synthesize_frame(tables, 0.0).iq, 0)
    _check(rows, float(sched.t_s.mean()), [(r0, v)], range_tol=0.02, rate_tol=0.05)


@pytest.fixture(scope="module")
def band_hop_example():
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "bench" / "scenes_003.py"
    spec = importlib.util.spec_from_file_location("scenes_003", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("scenes_003", mod)  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod.KindBench("band_hop")  # the example: max_speed_mps = 40, the mock's noise and ADC


# A strong band_hop target with a weak one 30-35 dB under it 2.5-8 bins away (review 8, 1.1:
# its fold_weak.py draws, written out): (targets (range at t = 0 m, rate m/s, amplitude FS), noise seed).
NEAR_WEAK = [
    # seed 47 scene 11: main (21752a0) reads the strong one a fold off (-39.73 m/s): a later
    # re-decision with the weak one fitted a fold off subtracted flipped it.
    ([(30.73567, -32.13099, 0.17315), (27.51398, 13.61624, 0.00372)], 285959402),
    # seed 41 scene 2: main gives 8 rows (16 on 2f01ee7), ghosts in band_hop's range sidelobes.
    ([(14.63685, -34.02606, 0.26602), (12.25847, -3.48589, 0.00722)], 1051884526),
    # seed 41 scene 54: main gives 16 rows, the weak one's fit started 0.6 bin off.
    ([(36.06234, -1.37775, 0.2412), (39.65049, -36.50804, 0.0052)], 835641211),
]


@pytest.mark.parametrize("scene, seed", NEAR_WEAK)
def test_band_hop_strong_target_keeps_its_fold_next_to_a_weak_one(band_hop_example, scene, seed):
    kb = band_hop_example
    rows = kb.run_direct(scene, seed)
    (r0, v0, _), (r1, v1, _) = scene
    k = int(np.argmin(np.abs(rows["range_m"] - kb.expected_range(r0, v0, kb.t_mid))))
    assert abs(rows["range_m"][k] - kb.expected_range(r0, v0, kb.t_mid)) < 0.05, rows
    assert abs(rows["velocity_mps"][k] - v0) < 0.1, rows  # a fold is 7.6 m/s
    # The cascade bounded (at most _UNDECIDED_STOP = 4 picks whose fold is undecided).
    assert rows.size <= 5, rows[["range_m", "velocity_mps", "power_db"]]
