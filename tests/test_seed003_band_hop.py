"""band_hop (US 8,232,914, claim 9): hops restricted to a sub-band / a largest step; a
restriction that cannot be met is a ConfigError naming the key; short hops settle."""
from __future__ import annotations

import numpy as np
import pytest

import test_seed003_pn_stepped as pn
from hil.errors import ConfigError
from hil.methods import processing_plan
from hil.methods.band_hop import BandHop
from mocks.rf import PointTarget

BASE = {"f_start_hz": 76.3e9, "step_hz": 2e6, "steps": 128}


@pytest.mark.parametrize("max_hop_hz", [2e6, 4e6, 10e6, 16e6, 40e6, 100e6])
def test_every_hop_is_within_the_limit_and_the_pattern_is_a_permutation(max_hop_hz):
    order = BandHop(**BASE, max_hop_hz=max_hop_hz).order()
    assert np.array_equal(np.sort(order), np.arange(128))
    assert np.max(np.abs(np.diff(order))) * 2e6 <= max_hop_hz


@pytest.mark.parametrize("sub_periods", [1, 4, 8, 32])
def test_each_sub_period_hops_only_within_its_sub_band(sub_periods):
    order = BandHop(**BASE, sub_periods=sub_periods).order()
    b = 128 // sub_periods
    for j in range(sub_periods):
        assert set(order[j * b:(j + 1) * b]) == set(range(j * b, (j + 1) * b))


@pytest.mark.parametrize("fields, key", [
    ({"max_hop_hz": 1e6}, "waveform.max_hop_hz"),                      # below one step
    ({"sub_periods": 3}, "waveform.sub_periods"),                      # does not divide 128
    ({"sub_periods": 2, "max_hop_hz": 16e6}, "waveform.max_hop_hz"),   # 64-step sub-bands hop further
    ({}, "waveform.sub_periods"),                                      # no restriction given
])
def test_a_restriction_that_cannot_be_met_names_the_key(fields, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        BandHop(**BASE, **fields)


def _psl_and_rows(kind, extra):
    wf = {"kind": kind, **BASE, "sweeps": 1, "settle_ticks": 0, **extra}
    sched, world, tables = pn._world_and_plan(wf, [PointTarget(30.0, 0.0, 0.0, 0.3)])  # gate delay 0.9 us
    world.noise_rms = 1e-5
    plan = processing_plan(sched, min_range_m=1.0)
    rows = plan.process(world.synthesize_frame(tables, 0.0).iq, 0)
    p = plan.last_profile.power
    b = int(np.argmax(p))
    outside = np.ones(p.size, bool)
    outside[(b + np.arange(-3, 4)) % p.size] = False
    return 10 * np.log10(p[outside].max() / p[b]), rows


def test_short_hops_settle_where_full_band_jumps_do_not():
    # No blank tick, sample 0.9 us after each hop: a full-band pseudo-random jump (up to
    # 254 MHz) still rings (~1e-3 of it), a hop of at most 16 MHz leaves 16x less.
    psl_pn, rows_pn = _psl_and_rows("pn_stepped", {})
    psl_hop, rows_hop = _psl_and_rows("band_hop", {"max_hop_hz": 16e6, "flyback_ticks": 2})
    assert psl_hop < -45.0 and psl_pn > -38.0, (psl_hop, psl_pn)
    assert rows_hop.size == 1 and abs(rows_hop["range_m"][0] - 30.0) < 0.005
    assert abs(rows_pn["range_m"][0] - 30.0) > 0.01  # the ringing also biases the range (0.015 m seen)


def test_band_hop_gives_the_same_ranges_as_stepped():
    targets = [PointTarget(10.0, 0.0, 0.0, 0.1), PointTarget(33.3, 0.0, 0.0, 0.05), PointTarget(58.0, 0.0, 0.0, 0.03)]
    sched, world, tables = pn._world_and_plan({"kind": "band_hop", **BASE, "max_hop_hz": 16e6}, targets)
    rows = processing_plan(sched, min_range_m=1.0).process(world.synthesize_frame(tables, 0.0).iq, 0)
    np.testing.assert_allclose(rows["range_m"], [10.0, 33.3, 58.0], atol=0.03)
