"""dual_cw (Eqs. 2 and 10) and dual_cw_random: range from the phase of two interleaved
sequences f_dev apart, rate from the peak; other scenes than the examples'."""
from __future__ import annotations

import numpy as np
import pytest

from hil.constants import C
from hil.errors import ConfigError
from hil.methods import processing_plan
from hil.schedule import compile_schedule
from hil.vf_table import VfTable
from test_seed003_examples import check_scene, run_example


def test_dual_cw_schedule_alternates_lower_and_upper_tick_by_tick():
    wf = {"kind": "dual_cw", "f_start_hz": 76.3e9, "step_hz": 2e6, "steps": 64, "f_dev_hz": 300e3}
    sched = compile_schedule(wf, vf_table=VfTable.linear(76e9, 77e9), sample_rate_hz=1e5, gate_delay_s=5e-6)
    want = [76.3e9, 76.3003e9, 76.302e9, 76.3023e9, 76.304e9, 76.3043e9, 76.306e9, 76.3063e9]
    np.testing.assert_allclose(sched.freq_hz[:8], want, atol=8e3)  # DAC LSB
    assert sched.phase.tolist() == [0, 1] * 64
    plan = processing_plan(sched)
    assert plan.f_dev_hz == pytest.approx(300e3, abs=16e3)
    assert plan.ambiguity_m == pytest.approx(C / (2 * plan.f_dev_hz))


def test_phase_difference_gives_range_by_eq_2():
    # Noise-free closed-form samples s = exp(j 2 pi f tau) on the compiled schedule.
    wf = {"kind": "dual_cw", "f_start_hz": 76.3e9, "step_hz": 2e6, "steps": 256, "f_dev_hz": 300e3}
    sched = compile_schedule(wf, vf_table=VfTable.linear(76e9, 77e9), sample_rate_hz=1e5, gate_delay_s=5e-6)
    plan = processing_plan(sched, min_range_m=1.0)
    for r in (7.0, 23.4, 58.9):
        iq = (0.1 * np.exp(2j * np.pi * sched.freq_hz * 2 * r / C)).astype(np.complex64)
        rows = plan.process(iq, 0)
        assert rows.size == 1 and abs(rows["range_m"][0] - r) < 0.01 and abs(rows["velocity_mps"][0]) < 0.01


SCENES = {
    "dual_cw": [{"range_m": 6.0, "velocity_mps": -2.0, "amplitude": 0.2},
                {"range_m": 30.0, "velocity_mps": 5.0, "amplitude": 0.05},
                {"range_m": 48.0, "velocity_mps": 5.0, "amplitude": 0.07}],
    "dual_cw_random": [{"range_m": 5.5, "velocity_mps": 0.05, "amplitude": 0.2},
                       {"range_m": 40.0, "velocity_mps": -0.2, "amplitude": 0.05},
                       {"range_m": 60.0, "velocity_mps": 0.0, "amplitude": 0.03}],
}


# dual_cw_random: a neighbour's Doppler phase, scrambled by the order, leaks into a weaker
# target's bins (0.11 m seen at 0.03 FS next to 0.2 and 0.05 FS moving targets; alone it
# reads within 0.013 m).
@pytest.mark.parametrize("name, tol", [("dual_cw", (0.3, 0.6)), ("dual_cw_random", (0.15, 0.1))])
def test_dual_cw_kinds_on_other_scenes(name, tol):
    cfg, result = run_example(name, targets=SCENES[name])
    check_scene(cfg, result, 2, range_tol_m=tol[0], velocity_tol_mps=tol[1])


def test_dual_cw_refuses_a_bad_deviation():
    with pytest.raises(ConfigError, match=r"waveform\.f_dev_hz"):
        compile_schedule({"kind": "dual_cw", "f_start_hz": 76.3e9, "step_hz": 2e6, "steps": 8, "f_dev_hz": -1.0},
                         vf_table=VfTable.linear(76e9, 77e9), sample_rate_hz=1e5, gate_delay_s=5e-6)
