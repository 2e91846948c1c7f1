"""Scenes the examples' tests do not use, for the classes of fault ``bench/scenes_003.py``
found (seeded RF world of each kind's example, the kind's own plan; one through the
session): targets whose readings coincide in one ``fmcw_pattern`` period, weak targets
under a stronger one's motion sidelobes (``dual_cw_random``), an approaching target near
the radar whose reading falls below ``min_range_m`` (``dual_cw``), the Doppler fold of a
target next to another (``fmcw_sawtooth``), a weak target's readings next to a strong one
(``two_period``), a weaker target on a stronger one's main lobe (``stepped``, ``two_period``)."""
from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from hil.config import load_config_text
from hil.methods import processing_plan
from hil.processing.doppler import coupling_s
from hil.schedule import compile_schedule
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel
from test_seed003_examples import check_scene, run_example

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


class ExampleWorld:
    """A kind's example: its schedule (exact V-f table of its VCO), plan and RF world."""

    def __init__(self, name: str) -> None:
        cfg = load_config_text((EXAMPLES / f"{name}.toml").read_text(), source=f"examples/{name}.toml")
        self.cfg = cfg
        self.vco = VcoModel(ideal=cfg.mock.ideal_vco, **dict(cfg.mock.vco))
        codes = np.unique(np.round(np.linspace(0, self.vco.max_code, 4097))).astype(np.int64)
        vf = VfTable(codes, self.vco.static_frequency(codes))
        rate, gate = cfg.timing.sample_rate_hz, cfg.timing.gate_delay_s
        self.sched = s = compile_schedule(cfg.waveform, vf_table=vf, sample_rate_hz=rate, gate_delay_s=gate)
        self.plan = processing_plan(s, **cfg.processing.plan_options())
        self.tables = TickTables(tick_period_s=1 / rate, dac_code=s.dac_code, element=s.element,
                                 sample_mask=s.sample_mask, gate_delay_s=gate)

    def rows(self, targets, seed: int) -> np.ndarray:
        array = ArrayGeometry(np.asarray(self.cfg.array.positions_m, dtype=float))
        world = RfWorld(targets=[PointTarget(r, v, 0.0, a) for r, v, a in targets], array=array,
                        vco=self.vco, noise_rms=self.cfg.mock.noise_rms, adc_bits=self.cfg.mock.adc_bits, seed=seed)
        return self.plan.process(world.synthesize_frame(self.tables, 0.0).iq, 0)

    def check(self, targets, rows, *, range_tol_m: float, rate_tol_mps: float) -> None:
        """Exactly one row per target, at its range at the frame's mean sample time, and its rate."""
        t_mid = float(self.sched.t_s.mean())
        assert rows.size == len(targets), rows
        for r, v, _ in targets:
            k = int(np.argmin(np.abs(rows["range_m"] - (r + v * t_mid))))
            assert abs(rows["range_m"][k] - (r + v * t_mid)) < range_tol_m, ((r, v), rows)
            assert abs(rows["velocity_mps"][k] - v) < rate_tol_mps, ((r, v), rows)


@pytest.fixture(scope="module")
def pattern():
    return ExampleWorld("fmcw_pattern")


def _coincident(w: ExampleWorld, look: int, r1: float, v1: float, v2: float) -> float:
    """Range of a target at ``v2`` whose reading in period ``look`` is that of (r1, v1)."""
    rp = w.plan.range_plan
    t = w.sched.t_s[rp.index_map]
    t_mid = float(w.sched.t_s.mean())
    c = np.mean([coupling_s(row, rp.center_freq_hz, rp.step_hz) + row.mean() - t_mid
                 for row in t[rp.chirp_phase == look]])
    return r1 + (v1 - v2) * c


# The two targets' readings coincide in one period and lie 10-30 bins apart in the other:
# one peak there, two here. Before, one-to-one pairing reported one of the two.
@pytest.mark.parametrize("look, first, v2, a2", [(1, (20.0, 10.0, 0.05), -5.0, 0.03),
                                                 (0, (35.0, -20.0, 0.04), 6.0, 0.06),
                                                 (1, (50.0, 3.0, 0.1), 20.0, 0.02)])
def test_fmcw_pattern_reports_both_targets_of_a_shared_peak(pattern, look, first, v2, a2):
    r2 = _coincident(pattern, look, first[0], first[1], v2)
    scene = [first, (r2, v2, a2), (12.0, 0.0, 0.03)]
    rows = pattern.rows(scene, seed=11)
    # Both partners starting at the shared peak's reading left them 0.1-0.3 m / 0.3-0.8 m/s
    # off (the ML cannot split a peak from a symmetric start); from the split that best
    # explains the peak as two tones, within 0.006 m / 0.017 m/s here.
    pattern.check(scene, rows, range_tol_m=0.03, rate_tol_mps=0.08)


def test_dual_cw_random_finds_weak_targets_under_a_moving_ones_sidelobes():
    # A strong target moving at 0.65-1.8 m/s: the random order scrambles its Doppler phase
    # into spurs and a floor over the whole axis, which hid (or, by the motion-sidelobe
    # screen, dropped) targets 20 dB weaker; they are found in the residual.
    w = ExampleWorld("dual_cw_random")
    for scene, seed in (([(19.06, -0.65, 0.196), (26.01, -0.04, 0.018)], 3),
                        ([(42.4, 1.78, 0.13), (20.57, 0.04, 0.015), (57.59, 1.65, 0.029)], 4)):
        w.check(scene, w.rows(scene, seed), range_tol_m=0.05, rate_tol_mps=0.1)


def test_dual_cw_reports_an_approaching_target_whose_reading_is_below_min_range():
    # 10.5 m at -13 m/s reads R + v c_b = 0.4 m (c_b = 0.77 s): min_range_m = 1 applied to
    # the reading dropped it; it applies to the solved range. Through the session.
    scene = [{"range_m": 10.5, "velocity_mps": -13.0, "amplitude": 0.03},
             {"range_m": 52.6, "velocity_mps": 0.0, "amplitude": 0.036}]
    cfg, result = run_example("dual_cw", targets=scene)
    check_scene(cfg, result, 2, range_tol_m=0.3, velocity_tol_mps=0.6)


@pytest.mark.parametrize("seed", [1_000_081, 7])
def test_fmcw_sawtooth_fold_of_a_target_next_to_another(seed):
    # Peaks 2.5 bins apart, 11 dB: the stronger's leakage biased the range walk that picks
    # the weaker's Doppler fold, which read one fold (1.89 m/s) off and its range 0.074 m
    # off with it (12 seeds of 12). With the neighbour's fit subtracted the walk picks the
    # right fold (0 of 12 off).
    scene = [(32.64, -7.15, 0.02), (5.5, 5.12, 0.034), (33.64, -13.83, 0.071)]
    w = ExampleWorld("fmcw")
    w.check(scene, w.rows(scene, seed), range_tol_m=0.03, rate_tol_mps=0.05)


@pytest.mark.parametrize("seed", [3, 1_000_075])
def test_two_period_weak_target_next_to_a_strong_fast_one(seed):
    # 42.3 m at -1.7 m/s (0.021 FS) reads 1.1 m (3.8 bins) from a 0.147 FS target at
    # 11.6 m/s: its leakage biased the readings, and the refinement, started 5 m/s off,
    # ended at 44.4 m, -7.2 m/s (12 seeds of 12). Read again with the neighbour's fit
    # subtracted, it is within the kind's tolerances (0 of 12 off).
    scene = [(42.32, -1.69, 0.021), (31.6, 14.51, 0.022), (36.22, 11.63, 0.147)]
    w = ExampleWorld("two_period")
    w.check(scene, w.rows(scene, seed), range_tol_m=0.2, rate_tol_mps=0.4)


@pytest.mark.parametrize("scene", [[(40.0, 0.0, 0.05), (38.6, 0.0, 0.02)], [(5.73, 0.0, 0.104), (7.31, 0.0, 0.023)]])
def test_stepped_reports_a_weaker_target_on_a_stronger_ones_main_lobe(scene):
    # 2.4-2.7 bins apart, 8-13 dB weaker: on the Hann main lobe of the stronger, no local
    # maximum of its own on the 128-bin grid, so never detected (12 seeds of 12); it is a
    # peak of the residual once the stronger one's fit is subtracted.
    w = ExampleWorld("stepped")
    rows = w.rows(scene, seed=5)
    assert rows.size == 2, rows
    for r, _, _ in scene:
        assert np.min(np.abs(rows["range_m"] - r)) < 0.05, (r, rows)


@pytest.mark.parametrize("scene", [[(35.89, -12.89, 0.197), (31.96, -4.96, 0.012)],
                                   [(30.0, -12.0, 0.2), (26.4, -4.0, 0.014)]])
def test_two_period_finds_a_weak_target_on_a_strong_ones_main_lobe(scene):
    # Readings 3.2 bins apart, 23-24 dB weaker: no peak of its own (12 seeds of 12 missed);
    # a peak of the residual. Tolerances: 6 Cramér-Rao bounds at its SNR (0.012 FS over
    # 0.001 RMS), as bench/scenes_003.py scores.
    w = ExampleWorld("two_period")
    w.check(scene, w.rows(scene, seed=2), range_tol_m=0.3, rate_tol_mps=0.8)


def test_joint_fit_removes_overlapping_targets_and_only_them():
    # Noise-free closed form on the two_period schedule (4 periods, one amplitude each per
    # target): two targets 0.3 bin apart, whose matched sums would each hold the other's
    # share, and a third far away. The joint fit at the true (R, v) leaves < -80 dB; at a
    # third's wrong rate it leaves that target's energy.
    from hil.constants import C

    w = ExampleWorld("two_period")
    s, ml = w.sched, w.plan.ml
    rng = np.random.default_rng(4)
    truth = [(30.0, 2.0, 0.1), (30.09, -1.0, 0.05), (50.0, 0.0, 0.02)]
    t = s.t_s - ml.t_ref_s
    x = np.zeros(s.freq_hz.size, dtype=np.complex128)
    for r, v, a in truth:  # an amplitude of its own per period
        amp = a * np.exp(1j * rng.uniform(0, 2 * np.pi, s.chirp.max() + 1))[s.chirp]
        x += amp * np.exp(1j * 4 * np.pi * s.freq_hz * (r + v * t) / C)
    r, v = np.array([p[0] for p in truth]), np.array([p[1] for p in truth])
    residual = x - ml.fitted(x, r, v)
    assert np.sum(np.abs(residual) ** 2) < 1e-8 * np.sum(np.abs(x) ** 2)
    v_wrong = v + np.array([0.0, 0.0, 5.0])
    left = x - ml.fitted(x, r[:2], v[:2])
    assert np.sum(np.abs(x - ml.fitted(x, r, v_wrong)) ** 2) > 0.5 * np.sum(np.abs(left) ** 2)


@pytest.mark.parametrize("name, rates", [("stepped", False), ("two_period", True), ("dual_cw_random", True)])
def test_layout_fit_is_the_joint_fit_and_a_frame_gets_alone_what_it_gets_in_a_batch(name, rates):
    # LayoutFit (the residual searches' fit on the range plan's layout: one group per sweep
    # for stepped, per period for two_period, all 16 sequences in one for dual_cw_random)
    # against joint_fit in acquisition order (the reference: per group, in double where it
    # solves), on noisy frames of three targets, one of them 0.3 bin from another; and the
    # batched stepped search's promise: each frame's residual is bit for bit its own.
    from hil.constants import C

    w = ExampleWorld(name)
    ml, rp = w.plan.ml, w.plan.range_plan
    fit = ml.layout_fit(rp)
    rng = np.random.default_rng(7)
    n = w.sched.n_samples
    x = (0.01 * (rng.standard_normal((4, n)) + 1j * rng.standard_normal((4, n)))).astype(np.complex64)
    r = np.array([[12.0, 12.0 + 0.3 * rp.bin_m, 40.0]]) + rng.uniform(0, 5, (4, 1))
    v = rng.uniform(-3, 3, (4, 3)) if rates else None
    t = w.sched.t_s - ml.t_ref_s
    for f in range(4):
        for i in range(3):
            phase = 4 * np.pi * w.sched.freq_hz * (r[f, i] + (0 if v is None else v[f, i]) * t) / C
            x[f] += (0.1 / (i + 1) * np.exp(1j * (phase + i))).astype(np.complex64)
    got = fit.acquisition(fit.residual(x, r, v))
    for f in range(4):
        want = x[f] - ml.fitted(x[f], r[f], None if v is None else v[f])
        assert np.max(np.abs(got[f] - want)) < 2e-6, name  # single-precision sums of ~1e3 samples
        alone = fit.acquisition(fit.residual(x[f:f + 1], r[f:f + 1], None if v is None else v[f:f + 1]))
        assert alone.tobytes() == got[f:f + 1].tobytes()
    assert np.sum(np.abs(got) ** 2) < 1.05 * 0.01 ** 2 * 2 * x.size  # the targets are gone, the noise stays



@pytest.mark.parametrize("name, pad", [("stepped", 1), ("stepped", 2), ("two_period", 1)])
def test_the_residual_screen_passes_every_profile_that_holds_a_new_target(name, pad):
    # may_hold_new_targets lets the searches skip the detector on a residual that cannot
    # hold a new target; the reference is the detector and new_targets themselves, on the
    # residuals of seeded scenes: single targets (nothing new: what the fit leaves sits on
    # the target), pairs on each other's main lobe (something new) and noise alone.
    from hil.processing import make_targets
    from hil.processing.residual import may_hold_new_targets, new_targets

    w = ExampleWorld(name)
    plan = w.plan
    if pad > 1:  # zero padding: FFT bins finer than the resolution the distance rule counts in
        plan = processing_plan(w.sched, **{**w.cfg.processing.plan_options(),
                                           "n_fft": pad * plan.range_plan.samples_per_chirp})
    rp = plan.range_plan
    rng = np.random.default_rng(12)
    fit = plan.ml.layout_fit(rp)
    resolution = rp.bin_m * rp.zero_pad
    screened, held = 0, 0
    for trial in range(30):
        r1 = rng.uniform(8, 50)
        scene = [(r1, 0.0, 10 ** rng.uniform(-2, -0.8) if trial % 3 < 2 else 0.15)]
        if trial % 3 == 1:  # a weaker one 2.2-3 bins away, 6-25 dB down: a shoulder
            scene.append((r1 + rng.choice([-1, 1]) * rng.uniform(2.2, 3.0) * resolution, 0.0,
                          scene[0][2] * 10 ** (-rng.uniform(6, 25) / 20)))
        if trial % 3 == 2:  # one 3.5-8 bins away, 34-42 dB down: near the level rule's edge
            scene.append((r1 + rng.choice([-1, 1]) * rng.uniform(3.5, 8.0) * resolution, 0.0,
                          scene[0][2] * 10 ** (-rng.uniform(34, 42) / 20)))
        array = ArrayGeometry(np.asarray(w.cfg.array.positions_m, dtype=float))
        world = RfWorld(targets=[PointTarget(r, v, 0.0, a) for r, v, a in scene], array=array, vco=w.vco,
                        noise_rms=w.cfg.mock.noise_rms, adc_bits=w.cfg.mock.adc_bits, seed=trial)
        x = world.synthesize_frame(w.tables, 0.0).iq
        rows = plan.ml.refine_rows(x, plan._detect(x, 0) if name == "two_period" else plan.process(x, 0)[:1])
        v = rows["velocity_mps"][None] if name == "two_period" else None
        residual = fit.residual(x[None], rows["range_m"][None], v)
        power = plan.detector.integrate(fit.spectra(rp, residual))
        may = may_hold_new_targets(power, [rows], plan.detector, resolution, readings=name == "stepped")[0]
        if name == "stepped":
            d = plan.detector.peaks(power[0])
            more = make_targets(0, d.range_m, d.power_db)
        else:
            more = plan._detect(fit.acquisition(residual)[0], 0)
        new = new_targets(rows, more, resolution).size > 0
        assert may or not new, (scene, rows)
        screened += not may
        held += new
    assert screened >= 6 and held >= 2, (screened, held)  # the screen screens, and new targets occur
