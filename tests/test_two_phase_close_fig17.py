"""FIG. 17 (``shape = "triangle_gap"``: phase 1 on the up ramps, phase 2 on the down) with
two targets close in range: fixed scenes of bench/scenes_000.py that the processing got
wrong before the joint fit across the ramp directions (hil.methods.two_phase_close_split),
a target missed or its azimuth off; and the separated scenes it must leave alone."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fig17():
    spec = importlib.util.spec_from_file_location("scenes_000", ROOT / "bench" / "scenes_000.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod, mod.Example("fig17_triangle_gap")


# (seed, scene) -> what the processing reported before
MERGED_UP = [(0, 2), (0, 56), (0, 128), (1, 143)]  # up beats within a main lobe: one target missed
UNEXPLAINED_DOWN = [(0, 47), (1, 54)]  # ... and its down peak (apart) unpaired: missed
MASKED_DOWN = [(0, 80)]  # its down beat under the other's: a row without velocity
WRONG_RANGE = [(0, 176)]  # two targets at one up beat: a row 0.6 m off in range
AZIMUTH_OFF = [(0, 191), (1, 6)]  # both found, neighbour's leakage: azimuths 1.4 / 1 deg off


@pytest.mark.parametrize("where", MERGED_UP + UNEXPLAINED_DOWN + MASKED_DOWN + WRONG_RANGE + AZIMUTH_OFF, ids=lambda w: f"seed{w[0]}-scene{w[1]}")
def test_close_targets_of_fig17_are_measured(fig17, where):
    """Every target within the bench's tolerances (0.3 m, 0.5 km/h, 0.5 deg or 6 CRB
    sigmas), no extra row; the scenes are close (two beats within 3 m on a direction)."""
    bench, ex = fig17
    seed, i = where
    targets, rows, failures = ex.run_direct(i, seed)
    assert bench.close_scene(targets, ex.w)
    assert sum(v for k, v in failures.items() if k != "wrap") == 0, (targets, bench.fmt(targets, rows), failures)


def test_separated_scenes_are_left_alone(fig17):
    """Scenes without a close pair: the close-target handling changes no row (the rows
    equal the first pass's, computed with the handling switched off)."""
    from hil.methods import two_phase_close

    bench, ex = fig17
    checked = 0
    for i in range(12):
        targets, _ = ex.scene(i, 0)
        if bench.close_scene(targets, ex.w):
            continue
        _, rows, failures = ex.run_direct(i, 0)
        saved = two_phase_close.separate_close_split
        try:
            two_phase_close.separate_close_split = lambda plan, up, dn, r, u, vw: (r, u)
            _, first, _ = ex.run_direct(i, 0)
        finally:
            two_phase_close.separate_close_split = saved
        np.testing.assert_array_equal(rows, first)
        assert sum(v for k, v in failures.items() if k != "wrap") == 0
        checked += 1
    assert checked >= 8


def test_constants_match_the_other_shapes():
    """The split module's thresholds are the other shapes' (both take them from
    two_phase_close_tones; the split module once kept copies)."""
    from hil.methods import two_phase_close as a
    from hil.methods import two_phase_close_split as b
    from hil.methods import two_phase_close_tones as shared

    for name in ("CLOSE_BINS", "MIN_SPLIT_BINS", "COINCIDENT_BINS", "SHAPE_EXCESS", "_ONE_DIRECTION", "_WEAK_TONE",
                 "_LEFTOVER_BINS"):
        for module in (a, b):  # each threshold a module holds is the shared object, not a copy
            if hasattr(module, name):
                assert getattr(module, name) is getattr(shared, name), (module.__name__, name)
    assert b._close_bins is shared.close_bins and a.close_bins is shared.close_bins
