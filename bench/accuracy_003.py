"""Range and rate accuracy of the seed-003 kinds against the Cramér-Rao bound.

For every kind, a seeded Monte Carlo (``--trials`` per point, default 200) at per-sample SNR
10 and 20 dB: one target at a random range (uniform over 10-50 m, so over the bin) and, for
kinds that measure rate, a random rate (uniform +-4 m/s; slow kinds +-0.2 m/s), played
through the RF world (ideal VCO and exact V-f table, 16-bit ADC), detected by the kind's
own plan, whose estimate is the ML refinement of its detection (``hil.processing.ml``, the
live processing: nothing here but the plan); RMSE over trials (a trial with no target within 6 bounds (at least 1 m)
of the truth counts as a miss and is reported, not averaged; ``undetected`` counts the
trials with no target at all). The bound is ``hil.processing.crb.range_rate_crb`` for the
compiled schedule with one unknown phase per coherence group of the plan's estimator
(``plan.ml.groups``; docs/methods.md).

Prints a table and, last line, one JSON object with the worst ``range_rmse_over_crb`` and
``rate_rmse_over_crb`` over all kinds and both SNRs, and per-point details.

Usage: ``python bench/accuracy_003.py [--trials 200] [--seed 1]``
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from hil.methods import processing_plan
from hil.processing.crb import range_rate_crb
from hil.schedule import compile_schedule
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

SWEEP = {"f_start_hz": 76.3e9, "step_hz": 2e6, "steps": 128}
# kind -> (waveform, sample rate, gate delay, rate measured?, |rate| max)
KINDS = {
    "stepped": ({"kind": "stepped", **SWEEP, "sweeps": 1, "settle_ticks": 0}, 1e6, 0.9e-6, False, 0.0),
    "pn_stepped": ({"kind": "pn_stepped", **SWEEP, "sweeps": 1}, 1e6, 0.9e-6, False, 0.0),
    "bitreversed": ({"kind": "bitreversed", **SWEEP, "sweeps": 1}, 1e6, 0.9e-6, False, 0.0),
    "band_hop": ({"kind": "band_hop", **SWEEP, "max_hop_hz": 16e6, "sweeps": 1}, 5e5, 1.5e-6, False, 0.0),
    "two_period": ({"kind": "two_period", **SWEEP, "pairs": 2}, 1e5, 5e-6, True, 4.0),
    "fmcw_pattern": ({"kind": "fmcw_pattern", **SWEEP, "pairs": 1}, 1e5, 5e-6, True, 4.0),
    "dual_cw": ({"kind": "dual_cw", **SWEEP, "f_dev_hz": 300e3, "sweeps": 2}, 1e5, 5e-6, True, 4.0),
    "dual_cw_random": ({"kind": "dual_cw_random", **SWEEP, "f_dev_hz": 1e6, "sweeps": 8}, 1e6, 0.9e-6, True, 0.2),
    "fmcw_sawtooth": ({"kind": "fmcw_sawtooth", "f_start_hz": 76.2e9, "bandwidth_hz": 300e6, "samples_per_chirp": 256,
                       "chirps": 32, "elements": [0]}, 1e6, 0.6e-6, True, 4.0),
}
AMPLITUDE = 0.1


def run_point(name: str, snr_db: float, trials: int, seed: int) -> dict:
    wf, rate_hz, gate, measures_rate, vmax = KINDS[name]
    vco = VcoModel(ideal=True)
    table = VfTable.linear(vco.f_min_hz, vco.f_max_hz)
    sched = compile_schedule(wf, vf_table=table, sample_rate_hz=rate_hz, gate_delay_s=gate)
    plan = processing_plan(sched, min_range_m=1.0)
    snr = 10 ** (snr_db / 10)
    noise_rms = AMPLITUDE / np.sqrt(2 * snr)
    tables = TickTables(tick_period_s=1 / rate_hz, dac_code=sched.dac_code, element=sched.element,
                        sample_mask=sched.sample_mask, gate_delay_s=gate)
    groups = plan.ml.groups  # the plan's own coherence groups (hil.processing.ml.plan_refiner)
    crb_r, crb_v = range_rate_crb(sched.freq_hz, sched.t_s, groups, snr, rate=measures_rate)
    rng = np.random.default_rng([seed, int(snr_db), sum(map(ord, name))])
    dr, dv, misses, undetected = [], [], 0, 0
    # A report within 6 bounds (and 1 m) of the truth is the target: a fixed 1 m gate cut
    # the tails of kinds whose bound is ~1 m at 10 dB (two_period, dual_cw) and called
    # them misses, understating their RMSE.
    gate_m = max(1.0, 6.0 * crb_r)
    for k in range(trials):
        r0 = rng.uniform(10.0, 50.0)
        v = rng.uniform(-vmax, vmax) if measures_rate else 0.0
        world = RfWorld(targets=[PointTarget(r0, v, 0.0, AMPLITUDE)], array=ArrayGeometry(np.array([0.0])),
                        vco=vco, noise_rms=noise_rms, adc_bits=16, seed=seed * 100003 + k)
        iq = world.synthesize_frame(tables, 0.0).iq
        rows = plan.process(iq, 0)  # the kind's live processing: detection, then its ML estimate
        truth = r0 + v * float(sched.t_s.mean())
        if rows.size == 0:
            undetected += 1
            continue
        if np.min(np.abs(rows["range_m"] - truth)) > gate_m:
            misses += 1
            continue
        i = int(np.argmin(np.abs(rows["range_m"] - truth)))
        dr.append(rows["range_m"][i] - truth)
        if measures_rate:
            dv.append(rows["velocity_mps"][i] - v)
    dr, dv = np.array(dr), np.array(dv)
    out = {"kind": name, "snr_db": snr_db, "trials": trials, "misses": misses + undetected, "undetected": undetected,
           "gate_m": gate_m,
           "range_rmse_m": float(np.sqrt(np.mean(dr ** 2))), "range_bias_m": float(dr.mean()), "range_crb_m": crb_r}
    out["range_rmse_over_crb"] = out["range_rmse_m"] / crb_r
    if measures_rate:
        out.update(rate_rmse_mps=float(np.sqrt(np.mean(dv ** 2))), rate_crb_mps=crb_v)
        out["rate_rmse_over_crb"] = out["rate_rmse_mps"] / crb_v
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description="seed-003 kinds: range/rate RMSE vs the Cramér-Rao bound")
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--kinds", nargs="*", default=sorted(KINDS))
    args = parser.parse_args()
    t0 = time.perf_counter()
    rows = [run_point(k, s, args.trials, args.seed) for k in args.kinds for s in (10.0, 20.0)]
    print(f"{'kind':15s} {'SNR':>4s} {'miss':>4s} {'R rmse mm':>10s} {'R crb mm':>9s} {'ratio':>6s} "
          f"{'v rmse m/s':>10s} {'v crb m/s':>9s} {'ratio':>6s}")
    for r in rows:
        v = (f"{r['rate_rmse_mps']:10.4f} {r['rate_crb_mps']:9.4f} {r['rate_rmse_over_crb']:6.2f}"
             if "rate_crb_mps" in r else f"{'-':>10s} {'-':>9s} {'-':>6s}")
        print(f"{r['kind']:15s} {r['snr_db']:4.0f} {r['misses']:4d} {1e3 * r['range_rmse_m']:10.3f} "
              f"{1e3 * r['range_crb_m']:9.3f} {r['range_rmse_over_crb']:6.2f} {v}")
    worst_r = max(r["range_rmse_over_crb"] for r in rows)
    worst_v = max((r["rate_rmse_over_crb"] for r in rows if "rate_rmse_over_crb" in r), default=float("nan"))
    print(f"elapsed {time.perf_counter() - t0:.1f} s")
    # Points with misses are in the threshold region (RMSE over the hits only understates).
    missed = [f"{r['kind']}@{r['snr_db']:.0f}dB:{r['misses']}" for r in rows if r["misses"]]
    print(json.dumps({"range_rmse_over_crb": round(worst_r, 3), "rate_rmse_over_crb": round(worst_v, 3),
                      "trials": args.trials, "points_with_misses": missed, "points": rows}))


if __name__ == "__main__":
    main()
