"""Random scenes beyond the velocity fold for pn_stepped, band_hop and bitreversed.

Each scene: 1-3 point targets at 5-60 m (at least 2 m apart), uniform speeds within
``+-vmax`` (38 m/s, 20 m/s, and 3.6 m/s: within the fold, where the bank must add nothing), amplitudes 0.01-0.1 FS, noise 1e-3 FS, played through the RF world (the mock's
VCO, exact V-f table) with the examples' timing (128 steps of 2 MHz, 8 sweeps; band_hop 16
MHz hops at 0.5 MHz) and processed by the kind's plan. A scene is right when it gives
exactly its targets, each within 0.05 m (at the frame's mid time) and 0.1 m/s (every kind
with ``max_speed_mps = 40``, set here: the kinds' default is 0, no bank). Prints one line per case and, last,
a JSON object with the counts (docs/methods.md, "Beyond the velocity fold").

Usage: ``python bench/velocity_fold_003.py [--scenes 30] [--seed 100]``
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from hil.methods import processing_plan
from hil.schedule import compile_schedule
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

SWEEP = {"f_start_hz": 76.3e9, "step_hz": 2e6, "steps": 128, "sweeps": 8}
BANK = {"max_speed_mps": 40.0}  # the bank, opted in (the kinds' default is 0: no bank)
KINDS = {"pn_stepped": ({"kind": "pn_stepped", **SWEEP, "settle_ticks": 1, **BANK}, 1e6, 0.9e-6),
         "band_hop": ({"kind": "band_hop", **SWEEP, "max_hop_hz": 16e6, **BANK}, 5e5, 1.5e-6),
         "bitreversed": ({"kind": "bitreversed", **SWEEP, "settle_ticks": 1, **BANK}, 1e6, 0.9e-6)}
CASES = [(1, 38.0), (2, 20.0), (3, 38.0), (3, 3.6)]  # (targets, vmax); the last within the fold


def _setup(kind):
    wf, rate, gate = KINDS[kind]
    vco = VcoModel()
    codes = np.linspace(0, vco.max_code, 257).round()
    sched = compile_schedule(wf, vf_table=VfTable(codes, vco.static_frequency(codes)), sample_rate_hz=rate,
                             gate_delay_s=gate)
    tables = TickTables(tick_period_s=1 / rate, dac_code=sched.dac_code, element=sched.element,
                        sample_mask=sched.sample_mask, gate_delay_s=gate)
    return vco, sched, tables, processing_plan(sched, min_range_m=1.0)


def run_case(kind: str, n_targets: int, vmax: float, scenes: int, seed: int) -> dict:
    vco, sched, tables, plan = _setup(kind)
    rng = np.random.default_rng([seed, n_targets, int(vmax), sum(map(ord, kind))])
    t_mid = float(sched.t_s.mean())
    bad, worst_r, worst_v = 0, 0.0, 0.0
    for s in range(scenes):
        while True:
            r = np.sort(rng.uniform(5.0, 60.0, n_targets))
            if n_targets == 1 or np.min(np.diff(r)) > 2.0:
                break
        v = rng.uniform(-vmax, vmax, n_targets)
        a = rng.uniform(0.01, 0.1, n_targets)
        world = RfWorld(targets=[PointTarget(float(r[i]), float(v[i]), 0.0, float(a[i])) for i in range(n_targets)],
                        array=ArrayGeometry(np.array([0.0])), vco=vco, noise_rms=1e-3, seed=seed + s)
        rows = plan.process(world.synthesize_frame(tables, 0.0).iq, 0)
        ok, er, ev = rows.size == n_targets, 0.0, 0.0
        for i in range(n_targets if ok else 0):
            k = int(np.argmin(np.abs(rows["range_m"] - (r[i] + v[i] * t_mid))))
            er = max(er, abs(rows["range_m"][k] - (r[i] + v[i] * t_mid)))
            ev = max(ev, abs(rows["velocity_mps"][k] - v[i]))
        ok = bool(ok and er < 0.05 and ev < 0.1)
        if ok:
            worst_r, worst_v = max(worst_r, er), max(worst_v, ev)
        bad += not ok
    return {"kind": kind, "targets": n_targets, "vmax_mps": vmax, "scenes": scenes, "bad": bad,
            "worst_range_err_m": worst_r, "worst_rate_err_mps": worst_v}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=100)
    args = parser.parse_args()
    t0, out = time.perf_counter(), []
    for kind in KINDS:
        for n_targets, vmax in CASES:
            res = run_case(kind, n_targets, vmax, args.scenes, args.seed)
            out.append(res)
            print(f"{kind:12s} {n_targets} target(s) |v| <= {vmax:4.1f} m/s: {res['bad']:3d} of {args.scenes} scenes "
                  f"wrong (right ones within {res['worst_range_err_m']:.4f} m, {res['worst_rate_err_mps']:.4f} m/s)",
                  flush=True)
    print(f"elapsed {time.perf_counter() - t0:.1f} s")
    print(json.dumps({"cases": out}))


if __name__ == "__main__":
    main()
