"""Two close pairs of bench/pair_accuracy_000.py that failed in every trial on the default
``two_phase`` schedule (hil.methods.two_phase_close; docs/methods.md "Close pairs: the
remaining classes, per variant", class 7): each target of the pair has a row within the
bench's fixed tolerances in every noise trial, its azimuth at the pair's bound."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

# (pair of pair_accuracy_000.PAIRS, what main did in 100 of 100 trials)
CASES = [
    (1, "one target missed, the other 9.8 deg off: the split refused, phase-1 sines 0.01 apart (velocities 1.4 m/s)"),
    (3, "both 2.6-6 deg off: the right split refused as a duplicate of a cross-pairing of its own beat"),
]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("pair_accuracy_000", ROOT / "bench" / "pair_accuracy_000.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod, mod.Example("two_phase")


@pytest.mark.parametrize("pair,why", CASES, ids=[f"pair{p}" for p, _ in CASES])
def test_close_pair_is_measured_in_every_trial(bench, pair, why):
    mod, ex = bench
    targets = mod.PAIRS[pair]
    trials = 4
    errs = mod.run(ex, targets, trials, 7 + 1000 * pair)  # (target, trial, (range, velocity, azimuth))
    assert np.isfinite(errs).all(), (why, errs)
    assert (np.abs(errs) <= np.array(mod.TOL)).all(), (why, errs)
    # the azimuth errors at the pair's bound, not merely within the bench's tolerance
    noise = float(ex.dict["mock"]["noise_rms"])
    bound = mod.multi_target_crb(ex.model, targets, 2 * noise**2, phases=8)[:, 2]
    assert (np.abs(errs[:, :, 2]) <= 5.0 * bound[:, None]).all(), (why, errs[:, :, 2], bound)
