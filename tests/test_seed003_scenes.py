"""The rate-measuring seed-003 kinds on scenes of their own (not the examples'): several
targets, speeds across each method's unambiguous span, both signs, 5-60 m."""
from __future__ import annotations

import pytest

from test_seed003_examples import check_scene, run_example


def _scene(*targets):
    return [{"range_m": r, "velocity_mps": v, "amplitude": a} for r, v, a in targets]


@pytest.mark.parametrize("scene", [
    # Two equal targets at one speed: each period alone reads the crossed pairs as well
    # (same peaks); before the coherence across periods these came out as two targets at
    # 15.67 m moving at -6.95 and -3.05 m/s.
    _scene((15.0, -5.0, 0.01), (16.5, -5.0, 0.01)),
    _scene((30.0, 8.0, 0.005), (40.0, 8.0, 0.005), (50.0, -8.0, 0.005)),
    # Fast and near: 6 m at 30 m/s reads -5 m (the far end of the axis) in the descending
    # period. (Not 30 m at -30 m/s with it: both then read ~18 m in the ascending period,
    # one peak: no method can pair what one period cannot resolve.)
    _scene((6.0, 30.0, 0.1), (35.0, -30.0, 0.05), (59.0, 15.0, 0.03)),
])
def test_fmcw_pattern_pairs_equal_targets_and_fast_near_ones(scene):
    cfg, result = run_example("fmcw_pattern", targets=scene)
    check_scene(cfg, result, 2, range_tol_m=0.02, velocity_tol_mps=0.05)


@pytest.mark.parametrize("name, tol", [("two_period", (0.1, 0.2)), ("dual_cw", (0.15, 0.3))])
def test_two_look_kinds_see_a_fast_approaching_target_near_the_radar(name, tol):
    # 6 m at -15 m/s reads R + v c ~ 0 m (two_period: c ~ 0.38 s) or below (dual_cw): the
    # reading folds to the far end of the axis; the solved range is the target's.
    cfg, result = run_example(name, targets=_scene((6.0, -15.0, 0.1), (31.0, 15.0, 0.05), (59.0, -7.5, 0.03)))
    check_scene(cfg, result, 2, range_tol_m=tol[0], velocity_tol_mps=tol[1])


@pytest.mark.parametrize("speed", [0.6, 1.8])
def test_dual_cw_random_across_its_unambiguous_speeds(speed):
    # The sweep-to-sweep Doppler folds at +-1.9 m/s (PRI 513 us); both signs, 12-55 m.
    cfg, result = run_example("dual_cw_random", targets=_scene((12.0, speed, 0.1), (35.0, -speed, 0.05),
                                                                 (55.0, speed / 2, 0.03)))
    check_scene(cfg, result, 2, range_tol_m=0.05, velocity_tol_mps=0.05)
