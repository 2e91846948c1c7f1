"""pn_stepped (US 8,232,914, claims 6-7): LFSR step orders, rearrangement, same range as
stepped, and a CW interferer switched on mid-sweep spread below the detection threshold."""
from __future__ import annotations

import numpy as np
import pytest

from hil.errors import ConfigError
from hil.methods import processing_plan
from hil.processing.rearrange import rearrange, rearrangement_index
from hil.schedule import compile_schedule
from hil.schedule.pn import gold_sequence, m_sequence, pn_order
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, CwInterferer, PointTarget, RfWorld, TickTables, VcoModel

RATE, GATE = 1e6, 0.9e-6


@pytest.mark.parametrize("degree", [3, 5, 7, 9, 10])
def test_m_sequence_has_the_m_sequence_properties(degree):
    u = m_sequence(degree).astype(int)
    n = 2**degree - 1
    assert u.size == n and u.sum() == 2 ** (degree - 1)  # balance
    s = 1 - 2 * u
    corr = np.array([s @ np.roll(s, k) for k in range(n)])
    assert corr[0] == n and np.all(corr[1:] == -1)  # two-valued autocorrelation


@pytest.mark.parametrize("degree", [5, 7, 9, 10])
def test_gold_pair_cross_correlation_is_three_valued(degree):
    # Gold sequences u ^ roll(v, -k): their cross-correlation with u is that of u and v,
    # which for a preferred pair takes only -1, -t(m), t(m) - 2 (Gold 1967).
    u = 1 - 2 * m_sequence(degree).astype(int)
    v = 1 - 2 * (gold_sequence(degree) ^ m_sequence(degree)).astype(int)  # the decimated sequence
    n = u.size
    cross = {int(u @ np.roll(v, k)) for k in range(n)}
    t = 1 + 2 ** ((degree + 2) // 2)
    assert cross <= {-1, -t, t - 2}, cross


def test_orders_are_permutations_and_rearrangement_inverts_them():
    for code in ("m_sequence", "gold"):
        for n in (7, 100, 128, 255, 1000):
            order = pn_order(n, code=code)
            assert np.array_equal(np.sort(order), np.arange(n))
            x = np.arange(n) * 10
            y = rearrange(x, order)  # y[order[p]] = x[p]
            assert np.array_equal(y[order], x)
    with pytest.raises(ConfigError, match="permutation"):
        rearrangement_index([0, 2, 2])


def _world_and_plan(waveform, targets, interferer=None, seed=3):
    vco = VcoModel()
    codes = np.linspace(0, vco.max_code, 257).round()
    table = VfTable(codes, vco.static_frequency(codes))  # exact calibration
    sched = compile_schedule(waveform, vf_table=table, sample_rate_hz=RATE, gate_delay_s=GATE)
    world = RfWorld(targets=targets, array=ArrayGeometry(np.array([0.0])), vco=vco, noise_rms=1e-3,
                    seed=seed, interferer=interferer)
    tables = TickTables(tick_period_s=1 / RATE, dac_code=sched.dac_code, element=sched.element,
                        sample_mask=sched.sample_mask, gate_delay_s=GATE)
    return sched, world, tables


SWEEP = {"f_start_hz": 76.3e9, "step_hz": 2e6, "steps": 128, "sweeps": 1, "settle_ticks": 1}


@pytest.mark.parametrize("code", ["m_sequence", "gold"])
def test_pn_stepped_gives_the_same_ranges_as_stepped(code):
    targets = [PointTarget(10.0, 0.0, 0.0, 0.1), PointTarget(33.3, 0.0, 0.0, 0.05), PointTarget(58.0, 0.0, 0.0, 0.03)]
    found = {}
    for kind, extra in (("stepped", {}), ("pn_stepped", {"code": code})):
        sched, world, tables = _world_and_plan({"kind": kind, **SWEEP, **extra}, targets)
        rows = processing_plan(sched, min_range_m=1.0).process(world.synthesize_frame(tables, 0.0).iq, 0)
        found[kind] = rows["range_m"]
    assert found["stepped"].size == 3 and found["pn_stepped"].size == 3
    np.testing.assert_allclose(found["pn_stepped"], found["stepped"], atol=0.01)
    np.testing.assert_allclose(found["pn_stepped"], [10.0, 33.3, 58.0], atol=0.03)


@pytest.mark.parametrize("code", ["m_sequence", "gold"])
def test_interferer_switched_on_mid_sweep_is_a_ghost_for_stepped_only(code):
    # Sweep = 128 steps x 2 ticks = 256 us; the tone appears at 128 us (half-way). In time
    # order it is a tone over the samples: 50 kHz x 2 us = 0.1 cycle a step, bin 12.8, 7.5 m.
    target = [PointTarget(30.0, 0.0, 0.0, 0.05)]
    tone = CwInterferer(offset_hz=50e3, amplitude=0.05, on_s=128e-6)
    ghost_m = 0.1 * 128 * 299_792_458.0 / (2 * 128 * 2e6)
    out = {}
    for kind, extra in (("stepped", {}), ("pn_stepped", {"code": code})):
        sched, world, tables = _world_and_plan({"kind": kind, **SWEEP, **extra}, target, tone)
        rows = processing_plan(sched, min_range_m=1.0).process(world.synthesize_frame(tables, 0.0).iq, 0)
        out[kind] = rows["range_m"]
    assert np.min(np.abs(out["stepped"] - ghost_m)) < 0.3, out["stepped"]
    assert out["pn_stepped"].size == 1 and abs(out["pn_stepped"][0] - 30.0) < 0.05, out["pn_stepped"]
