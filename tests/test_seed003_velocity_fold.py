"""pn_stepped, bitreversed and band_hop beyond the sweep-to-sweep velocity fold (+-3.8 m/s in
the examples): the Doppler hypothesis bank (hil.processing.foldbank) keeps each target's peak,
unfolds its rate and drops the sidelobes its scrambled Doppler phase makes. Before the bank a
target at 5-20 m/s gave 0 rows or 2-9 (ghosts at the aliased rate)."""
from __future__ import annotations

import numpy as np
import pytest

from hil.errors import ConfigError
from hil.methods import processing_plan
from hil.schedule import compile_schedule
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

from test_seed003_examples import check_scene, run_example

SWEEP = {"f_start_hz": 76.3e9, "step_hz": 2e6, "steps": 128, "sweeps": 8}
# The examples' timing: 2 ticks per step at 1 MHz (band_hop: 1 tick at 0.5 MHz, gate 1.5 us).
KINDS = {"pn_stepped": ({"kind": "pn_stepped", **SWEEP, "settle_ticks": 1}, 1e6, 0.9e-6),
         "bitreversed": ({"kind": "bitreversed", **SWEEP, "settle_ticks": 1}, 1e6, 0.9e-6),
         "band_hop": ({"kind": "band_hop", **SWEEP, "max_hop_hz": 16e6}, 5e5, 1.5e-6)}


def _rows(kind, targets, seed=3, **fields):
    wf, rate, gate = KINDS[kind]
    vco = VcoModel()
    codes = np.linspace(0, vco.max_code, 257).round()
    table = VfTable(codes, vco.static_frequency(codes))
    sched = compile_schedule({**wf, **fields}, vf_table=table, sample_rate_hz=rate, gate_delay_s=gate)
    world = RfWorld(targets=targets, array=ArrayGeometry(np.array([0.0])), vco=vco, noise_rms=1e-3, seed=seed)
    tables = TickTables(tick_period_s=1 / rate, dac_code=sched.dac_code, element=sched.element,
                        sample_mask=sched.sample_mask, gate_delay_s=gate)
    plan = processing_plan(sched, min_range_m=1.0)
    return plan, plan.process(world.synthesize_frame(tables, 0.0).iq, 0), float(sched.t_s.mean())


@pytest.mark.parametrize("kind", sorted(KINDS))
@pytest.mark.parametrize("speed", [-20.0, -12.0, -5.0, 0.0, 5.0, 8.0, 12.0, 20.0])
def test_one_target_at_any_speed_in_the_span_is_one_row_at_its_range_and_rate(kind, speed):
    plan, rows, t_mid = _rows(kind, [PointTarget(30.0, speed, 0.0, 0.05)], max_speed_mps=40.0)  # the bank, opted in
    assert plan.fold_mps == pytest.approx(7.66, abs=0.15)  # c / (2 f_c T_sweep): 256-260 us sweeps
    assert rows.size == 1, rows
    assert abs(rows["range_m"][0] - (30.0 + speed * t_mid)) < 0.02, rows
    assert abs(rows["velocity_mps"][0] - speed) < 0.05, rows


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_two_targets_in_different_folds_are_both_found_through_the_bench(kind):
    scene = [{"range_m": 12.0, "velocity_mps": -15.0, "amplitude": 0.08},
             {"range_m": 41.0, "velocity_mps": 9.0, "amplitude": 0.04}]
    cfg, result = run_example(kind, targets=scene)
    check_scene(cfg, result, 2, range_tol_m=0.05, velocity_tol_mps=0.1)


def test_within_half_a_fold_there_is_no_bank_and_the_rows_are_the_same():
    # max_speed_mps below the fold's edge: one hypothesis, the plan of before (bit for bit).
    target = [PointTarget(30.0, 2.0, 0.0, 0.05)]
    plan_a, rows_a, _ = _rows("pn_stepped", target, max_speed_mps=3.0)
    plan_b, rows_b, _ = _rows("pn_stepped", target, max_speed_mps=40.0)
    assert plan_a.bank is None and plan_b.bank.n_hyp == 11  # 2 ceil(40 / 7.66 - 1/2) + 1
    np.testing.assert_allclose(rows_b["range_m"], rows_a["range_m"], atol=2e-3)
    np.testing.assert_allclose(rows_b["velocity_mps"], rows_a["velocity_mps"], atol=2e-3)


def test_a_target_beyond_a_small_max_speed_is_not_unfolded():
    # What the bank is for: with max_speed_mps = 3 (no bank) a 12 m/s target is not one row at its rate.
    _, rows, _ = _rows("pn_stepped", [PointTarget(30.0, 12.0, 0.0, 0.05)], max_speed_mps=3.0)
    assert not (rows.size == 1 and abs(rows["velocity_mps"][0] - 12.0) < 0.05), rows


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_negative_max_speed_is_refused_naming_the_key(kind):
    wf = {**KINDS[kind][0], "max_speed_mps": -1.0}
    with pytest.raises(ConfigError, match="max_speed_mps"):
        compile_schedule(wf, vf_table=VfTable.linear(76e9, 77e9), sample_rate_hz=1e6, gate_delay_s=0.9e-6)


def _config(name, **waveform):
    import tomllib

    import tomli_w

    from hil.config import load_config_text
    from test_seed003_examples import EXAMPLES

    d = tomllib.loads((EXAMPLES / f"{name}.toml").read_text())
    d["waveform"].update(waveform)
    return load_config_text(tomli_w.dumps(d), source=f"examples/{name}.toml")


def test_config_show_states_the_fold_the_span_searched_and_the_fold_contrast():
    from hil.derived import derive

    rows = {q.key: q for q in derive(_config("pn_stepped"))}
    assert rows["unambiguous_velocity_mps"].value == pytest.approx(7.661 / 2, abs=1e-3)  # lambda / (4 T_rep)
    assert rows["max_speed_mps"].value == 40.0 and "11 hypotheses" in rows["max_speed_mps"].formula
    assert rows["fold_contrast"].value > 0.99  # a pseudo-random order loses its peak one fold off
    hop = {q.key: q for q in derive(_config("band_hop"))}
    assert 0.001 < hop["fold_contrast"].value < 0.02  # band-restricted hops: nearly time order (0.0072)
    flat = {q.key: q for q in derive(_config("bitreversed", max_speed_mps=0.0))}  # no bank
    assert flat["max_speed_mps"].value == pytest.approx(flat["unambiguous_velocity_mps"].value)


def test_a_span_the_bank_cannot_handle_is_refused_naming_the_key():
    with pytest.raises(ConfigError, match=r"waveform.max_speed_mps = 300.0 .*walks more than a range bin"):
        _config("pn_stepped", max_speed_mps=300.0)
    # Hops of one step: the order is time order, its scramble cannot show the fold.
    with pytest.raises(ConfigError, match=r"waveform.max_speed_mps = 40.0 .*fold contrast 0 < 1e-3.*<= 3.8"):
        _config("band_hop", max_hop_hz=2e6)
    assert _config("band_hop", max_hop_hz=2e6, max_speed_mps=3.0).waveform.max_speed_mps == 3.0


def test_bank_response_is_the_closed_form_sum_and_compensation_refocuses_a_moving_target():
    from hil.constants import C
    from hil.processing.foldbank import DopplerBank, bank_velocities, residual_response, scramble_offsets_s
    from hil.schedule.pn import pn_order

    n, fold = 64, 7.66
    rng = np.random.default_rng(5)
    order = pn_order(n)
    t = np.empty(n)
    t[order] = np.arange(n) * 2e-6  # step order[p] sampled at position p
    f = 76.3e9 + np.arange(n) * 2e6
    assert np.allclose(scramble_offsets_s(np.arange(n) * 2e-6), 0.0, atol=1e-18)  # time order: no scramble
    bank = DopplerBank(f[None], t[None], np.arange(n)[None], n, bank_velocities(20.0, fold))
    w = np.hanning(n)
    v, delta = 15.3, 0.3  # one fold c / (2 f_c T) of this 128 us sweep
    got = bank.response(v, delta, w, n)
    e = scramble_offsets_s(t)
    k = np.arange(n)
    for h, vh in enumerate(bank.velocities):  # direct sum, no FFT
        ref = np.array([np.sum(w * np.exp(1j * (4 * np.pi * f * (v - vh) * e / C + 2 * np.pi * k * (delta - d) / n)))
                        for d in range(n)]) / w.sum()
        np.testing.assert_allclose(got[h], ref, atol=1e-12)
        np.testing.assert_allclose(residual_response(e, f, w, v - vh, delta, n)[0], ref, atol=1e-12)  # (1, n): one rho
    # A target at 15.3 m/s: its phase over the steps scrambled; compensated at 15.3 m/s, only
    # the range tone is left (a window's main lobe of full height at its bin).
    x = np.exp(1j * (2 * np.pi * (20 + delta) * k / n + 4 * np.pi * f * v * e / C)) * np.exp(1j * rng.uniform(0, 6))
    exact = DopplerBank(f[None], t[None], np.arange(n)[None], n, np.array([0.0, v]))
    peak = lambda y: abs(np.sum(w * y * np.exp(-2j * np.pi * 20 * k / n))) / w.sum()
    assert peak(exact.compensate(x.astype(np.complex64), 1)) == pytest.approx(abs(residual_response(
        e, f, w, 0.0, delta, n)[0, 0]), rel=1e-5)
    assert peak(x) < 0.15  # uncompensated, one fold off: the peak is gone


def test_fold_is_chosen_by_the_pattern_of_hypothesis_powers():
    from hil.processing.foldbank import choose_fold

    rng = np.random.default_rng(2)
    gains = rng.uniform(0.0, 1.0, (4, 5, 9))  # 4 peaks, 5 candidates, 9 hypotheses
    truth = np.array([0, 2, 4, 1])
    power = 3.0 * gains[np.arange(4), truth] + 0.01 + 1e-3 * rng.standard_normal((4, 9))
    assert np.array_equal(choose_fold(power, gains), truth)
    gains[0, 0] = np.nan  # a candidate left out is never chosen
    assert choose_fold(power, gains)[0] != 0
