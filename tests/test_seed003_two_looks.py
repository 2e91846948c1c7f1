"""two_period (Eqs. 10-15) and fmcw_pattern (Eqs. 16-19): the two-look solution is the
seed's formulas; other scenes than the examples'; pattern errors name the key."""
from __future__ import annotations

import pytest

from hil.constants import C
from hil.errors import ConfigError
from hil.methods.fmcw_pattern import FmcwPattern
from hil.processing.twolook import solve_looks, solve_two_looks
from test_seed003_examples import check_scene, run_example

N, DF, T, FC = 256, 2e6, 2.57e-3, 76.555e9


def test_two_periods_solution_is_eqs_14_and_15():
    r, v = 33.0, 4.0
    k = FC * T / (N * DF)  # Doppler part of fp, as a range per unit rate (Eq. 10)
    fp = lambda rng: (N * DF / T) * 2 * (rng + v * k) / C  # noqa: E731  (Eq. 10)
    fp1, fp2 = fp(r), fp(r + v * T)  # Eq. 12: the range moved by Rate T
    rate_14 = C / (2 * N * DF) * (fp2 - fp1)
    range_15 = C * T / (2 * N * DF) * (fp1 - FC / (N * DF) * (fp2 - fp1))
    assert rate_14 == pytest.approx(v, rel=1e-9) and range_15 == pytest.approx(r, rel=1e-9)
    # readings R_i = fp_i c T / (2 n df), coefficients c_i = k + t_i (t_1 = 0, t_2 = T)
    got_r, got_v = solve_two_looks(fp1 * C * T / (2 * N * DF), fp2 * C * T / (2 * N * DF), k, k + T)
    assert got_v == pytest.approx(rate_14, rel=1e-9) and got_r == pytest.approx(range_15, rel=1e-9)


def test_triangle_solution_is_eqs_18_and_19():
    r, v = 41.0, -6.0
    fp_up = (N * DF / T) * 2 * r / C - 2 * v * FC / C  # Eq. 16 (fp+)
    fp_dn = (N * DF / T) * 2 * r / C + 2 * v * FC / C  # Eq. 17 (fp-)
    range_18 = (fp_up + fp_dn) * C * T / (4 * N * DF)
    rate_19 = (fp_dn - fp_up) * C / (4 * FC)
    assert range_18 == pytest.approx(r) and rate_19 == pytest.approx(v)
    k = FC * T / (N * DF)
    # Eq. 16's sign is the seed's; in our convention (v > 0 receding) fp- reads R - v k.
    got_r, got_v = solve_two_looks(fp_up * C * T / (2 * N * DF), fp_dn * C * T / (2 * N * DF), -k, k)
    assert got_r == pytest.approx(range_18) and abs(got_v) == pytest.approx(abs(rate_19))
    r3, v3 = solve_looks([[10.0], [10.4], [10.8]], [0.0, 0.1, 0.2])
    assert r3[0] == pytest.approx(10.0) and v3[0] == pytest.approx(4.0)


SCENES = [
    [{"range_m": 5.5, "velocity_mps": 1.0, "amplitude": 0.2}, {"range_m": 60.0, "velocity_mps": 12.0, "amplitude": 0.05}],
    # same speed, different ranges (levels 3 dB apart: the triangle pairs peaks by level)
    [{"range_m": 20.0, "velocity_mps": -4.0, "amplitude": 0.05}, {"range_m": 25.0, "velocity_mps": -4.0, "amplitude": 0.035},
     {"range_m": 44.0, "velocity_mps": 0.0, "amplitude": 0.03}],
]


@pytest.mark.parametrize("scene", SCENES, ids=["near-far", "same-speed"])
@pytest.mark.parametrize("name, tol", [("fmcw_pattern", (0.03, 0.05)), ("two_period", (0.25, 0.5))])
def test_two_look_kinds_on_other_scenes(name, tol, scene):
    cfg, result = run_example(name, targets=scene)
    check_scene(cfg, result, 2, range_tol_m=tol[0], velocity_tol_mps=tol[1])


def test_custom_pattern_must_be_permutations_named_by_key():
    with pytest.raises(ConfigError, match=r"waveform\.order_1"):
        FmcwPattern(76.3e9, 2e6, 4, pattern="custom", order_1=(0, 1, 1, 3), order_2=(0, 1, 2, 3))
    with pytest.raises(ConfigError, match=r"waveform\.order_2"):
        FmcwPattern(76.3e9, 2e6, 4, pattern="triangle", order_2=(0, 1, 2, 3))
    w = FmcwPattern(76.3e9, 2e6, 4, pattern="custom", order_1=(3, 1, 2, 0), order_2=(0, 2, 1, 3))
    assert [o.tolist() for o in w.orders()] == [[3, 1, 2, 0], [0, 2, 1, 3]]
