"""Reception gate (US 8,232,914, ninth embodiment, FIG. 17, claims 10-11): with the mock
VCO's overshoot (damping 0.45: 20 % overshoot, 1e-3 settling 0.83 us), sampling at the
step instant spoils the spectrum of a sweep whose steps jump; blanking past the settling
time restores it."""
from __future__ import annotations

import numpy as np
import pytest

import test_seed003_pn_stepped as pn
from hil.methods import processing_plan
from mocks.rf import PointTarget, VcoModel


def _spectrum_quality(kind, gate_delay_s, settle_ticks, extra):
    old = pn.GATE
    pn.GATE = gate_delay_s
    try:
        wf = {"kind": kind, **pn.SWEEP, "sweeps": 2, "settle_ticks": settle_ticks, **extra}
        sched, world, tables = pn._world_and_plan(wf, [PointTarget(30.0, 0.0, 0.0, 0.3)])
    finally:
        pn.GATE = old
    world.noise_rms = 1e-5
    plan = processing_plan(sched, min_range_m=1.0)
    world.synthesize_frame(tables, 0.0)  # the VCO in its steady frame-to-frame state
    rows = plan.process(world.synthesize_frame(tables, tables.duration_s).iq, 1)
    p = plan.last_profile.power
    b = int(np.argmax(p))
    outside = np.ones(p.size, bool)
    outside[(b + np.arange(-3, 4)) % p.size] = False
    psl_db = 10 * np.log10(p[outside].max() / p[b])
    error = np.min(np.abs(rows["range_m"] - 30.0)) if rows.size else np.inf
    return psl_db, rows.size, error


def test_the_mock_vco_overshoots_and_settles_as_assumed():
    vco = VcoModel()
    assert vco.settling_time_s(1e-3) == pytest.approx(0.83e-6, abs=0.01e-6)


@pytest.mark.parametrize("kind, extra, open_gate, closed", [
    # full-band pseudo-random jumps: gate closed for a blank tick plus 0.9 us (1.9 us, past settling)
    ("pn_stepped", {}, (0.0, 0), (0.9e-6, 1)),
    # hops of at most 16 MHz: 0.9 us (past the 0.83 us settling time) is enough
    ("band_hop", {"max_hop_hz": 16e6, "flyback_ticks": 1}, (0.0, 0), (0.9e-6, 0)),
])
def test_the_gate_restores_sidelobes_and_range(kind, extra, open_gate, closed):
    psl_open, n_open, err_open = _spectrum_quality(kind, *open_gate, extra)
    psl_gated, n_gated, err_gated = _spectrum_quality(kind, *closed, extra)
    # measured: pn_stepped -0.4 dB, no target; band_hop -2.4 dB, target 38 m off
    assert psl_open > -10.0 and (n_open != 1 or err_open > 1.0), (psl_open, n_open, err_open)
    # measured: -49.0 / -49.8 dB (the Hann sidelobes at 4 bins), range within 0.2 mm
    assert psl_gated < -45.0 and n_gated == 1 and err_gated < 0.005, (psl_gated, n_gated, err_gated)
