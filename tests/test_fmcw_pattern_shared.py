"""fmcw_pattern with two targets in one peak: the split kept only when it is real.

Pinned scenes (targets and noise seed fixed; drawn by ``bench/scenes_003.py`` on seeds 1
and 2, the seeds looked at while the rules were made) that failed on the code before this
work (8e54891: a shared reading taken in two folds of the axis, a leftover doubled onto the
wrong peak, a split refined 0.1-0.3 m off, a chain of three targets crossed), a count over
the bench's scenes on seed 3 (not looked at before the rules were fixed), and the split's
statistics against closed forms (:mod:`hil.processing.pairing`).
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.special import gammaincc

from hil.processing.pairing import coherence, noise_variance, period_amplitudes, split_threshold

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("scenes_003", ROOT / "bench" / "scenes_003.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("scenes_003", mod)  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def bench():
    return _bench()


@pytest.fixture(scope="module")
def kb(bench):
    return bench.KindBench("fmcw_pattern")


# (targets (range m, rate m/s, amplitude FS), noise seed): on 8e54891 each missed a target,
# reported a ghost or was off by more than the tolerance (bench scene number and then).
# Each passes here with 6 noise seeds of 6 (the pin is not a lucky draw; seed 1's #111, a
# chain whose leftover's own peak also blends a third target, passed with 1 of 6: left out).
PINNED = [
    ([(12.4916, 36.1117, 0.1196), (33.2476, -18.186, 0.0131)], 1000147),  # #144: 2 missed, 2 ghosts
    ([(28.144, -20.6067, 0.0214), (39.8575, 10.1381, 0.0134), (54.4908, 36.7709, 0.0249)], 1000129),  # 1 + 1 ghost
    ([(49.7019, -3.8229, 0.1755), (46.7786, 4.1054, 0.0991), (13.2045, 17.4451, 0.14)], 1000119),  # 1 + 1 ghost
    ([(46.3581, -32.5031, 0.1192), (42.8203, -23.263, 0.0342)], 1000166),  # #163: 0.04 m / 0.1 m/s off
    ([(42.6965, -15.8836, 0.0143), (46.8007, -4.8806, 0.1912), (39.4089, 0.0, 0.0822)], 1000154),  # 1 + 1 ghost
    ([(34.8112, -32.6416, 0.0115), (46.5978, 0.0, 0.016)], 1000062),  # #59: 0.23 m / 0.6 m/s off
    ([(39.0156, -9.0291, 0.0229), (45.8325, 8.4496, 0.1762), (53.9064, -34.5151, 0.1043)], 1000146),  # 0.1 m off
    ([(41.8706, -34.5562, 0.0569), (48.0331, -18.3486, 0.0271), (26.6025, 0.0, 0.0441)], 1000132),  # 0.16 m off
    # chains: two peaks each holding two of three targets (2 missed + 1 ghost; 1 missed)
    ([(23.5, -11.1501, 0.105), (33.8204, 16.0118, 0.0326), (19.4388, 0.0, 0.0468)], 1000191),
    ([(28.0743, -28.6568, 0.1921), (31.5163, -19.8995, 0.0231), (5.55, 29.3152, 0.0776)], 1000105),
    # a shared peak more than 3 dB below its leftover (two tones near antiphase): 1 missed
    ([(29.1736, 15.5415, 0.1008), (26.371, 22.4791, 0.082)], 1000186),
    ([(49.5217, 18.0823, 0.0247), (52.8363, 9.7387, 0.0228)], 2000116),
    # a weak target 0.2 bin from a strong one's reading: 0.1 m off (the split's grid too coarse)
    ([(45.84, 1.166, 0.0205), (33.7137, 32.9028, 0.1827)], 2000160),
    # a weak leftover placed on the wrong peak: 1 missed + 1 ghost
    ([(45.1029, 24.3556, 0.0105), (50.7955, 9.2542, 0.0269), (52.0393, 31.533, 0.1492)], 2000175),
]


@pytest.mark.parametrize("scene, seed", PINNED)
def test_pinned_scene_every_target_once_within_tolerance(kb, scene, seed):
    rows = kb.run_direct(scene, seed)
    s = kb.score(scene, rows, kb.t_mid)
    assert (s["missed"], s["ghosts"], s["range_err"], s["rate_err"]) == (0, 0, 0, 0), (rows, s["detail"])


def test_scene_counts_on_an_untuned_seed(bench, kb):
    """The bench's 100 random and 100 coincident scenes of seed 3 (scenes_003 --seed 3
    --triples), ok and coincident classes together: on 8e54891 27 missed / 22 ghost rows /
    34 range errors (this test fails there), here 1 / 0 / 2. Unresolvable scenes (readings
    within 2 bins in both periods, or three in one period's main lobe) are not counted."""
    seed = 3
    rng = np.random.default_rng([seed, sum(map(ord, "fmcw_pattern"))])
    jobs = [bench.draw_scene(rng, kb.spec) for _ in range(100)]
    jobs += [s for s in (bench.draw_coincident(rng, kb) for _ in range(100)) if s]
    total = {"missed": 0, "ghosts": 0, "range_err": 0}
    counted = 0
    for k, scene in enumerate(jobs):
        if kb.classify(scene, triples=True) not in ("ok", "coincident"):
            continue
        counted += 1
        s = kb.score(scene, kb.run_direct(scene, seed * 1_000_003 + k), kb.t_mid)
        for key in total:
            total[key] += s[key]
    assert counted >= 190
    assert total["ghosts"] <= 1, total
    assert total["missed"] <= 3, total
    assert total["range_err"] <= 4, total


def test_split_threshold_is_the_gamma_quantile():
    # P(Gamma(2) > t) = exp(-t) (1 + t), closed form
    t = split_threshold(2, 1e-6, 4.0)
    assert np.exp(-t) * (1 + t) == pytest.approx(1e-6 / 4.0, rel=1e-9)
    assert gammaincc(4.0, split_threshold(4, 1e-3, 1.0)) == pytest.approx(1e-3, rel=1e-9)


def test_noise_variance_of_windowed_noise():
    rng = np.random.default_rng(5)
    sigma = 0.003
    n, chirps = 256, 8
    w = np.hanning(n + 1)[:-1]
    x = sigma * (rng.standard_normal((chirps, n)) + 1j * rng.standard_normal((chirps, n))) / np.sqrt(2)
    x[:, :] += 0.2 * np.exp(2j * np.pi * 17.3 * np.arange(n) / n)  # a target: a few cells only
    spectrum = np.fft.fft(x * w, axis=-1) / w.sum()
    # median of 8 x 256 exponential cells: within 10 % (its spread ~ 1 / sqrt(2048 f(m)^2))
    assert noise_variance(spectrum, w) == pytest.approx(sigma ** 2, rel=0.1)


def test_period_amplitudes_part_two_targets_of_one_periods_peak():
    """Two targets whose phases coincide in period 0 and differ in period 1: each one's
    amplitude found in both periods (coherence 1), a wrong rate's not (coherence < 0.8)."""
    rng = np.random.default_rng(7)
    n = 256
    k = 4 * np.pi * (76e9 + 2e6 * np.arange(n)) / 3e8
    k = np.concatenate([k[::-1], k, k[::-1], k])
    t = (np.arange(4 * n) - 2 * n) * 1e-5
    g = np.repeat(np.arange(4), n)
    truth = ([20.0, 20.0 + 0.3], [5.0, 5.0 - 0.3 / 0.38])  # readings near in the descending periods
    a = np.array([0.1, 0.05 * np.exp(1j)])
    steer = np.exp(1j * k[None, :] * (np.array(truth[0])[:, None] + np.array(truth[1])[:, None] * t[None, :]))
    x = a @ steer + 1e-3 * (rng.standard_normal(4 * n) + 1j * rng.standard_normal(4 * n)) / np.sqrt(2)
    amp = period_amplitudes(x, k, t, g, *truth)
    assert np.abs(amp - a[:, None]).max() < 2e-3
    assert np.all(coherence(amp) > 0.99)
    wrong = period_amplitudes(x, k, t, g, truth[0], [5.0, 5.0 - 0.3 / 0.38 + 0.35])
    assert coherence(wrong)[1] < 0.8
