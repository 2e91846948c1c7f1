"""two_phase (US 7,928,897 B2): azimuth and velocity of two close targets against their joint bound.

Seeded Monte Carlo: for each pair geometry (four of two targets 0.5-1.5 m apart in range,
beats within one or two cells on both ramp directions; two taken from the "angle fit"
failures of docs/methods.md, "Close pairs: the remaining classes") and each example
(``bench/scenes_000.EXAMPLES``: the default, the virtual spacing), ``--trials`` frames of
the mock RF world (the example's VCO, noise, 12-bit ADC; the noise seed changes, the
targets do not), processed by the kind's processing. Each target takes its nearest row
(normalised by the bench's fixed tolerances, each row to one target). RMSE of azimuth
and velocity over the trials in which the target had a row within 2 m, against the joint
Cramer-Rao bound of the pair (:func:`hil.processing.crb_pair.multi_target_crb`, the worst
of 8 relative phases: the largest bound, so the smallest ratio) and the single-target
bound. ``fail``: trials in which the target is outside the fixed tolerances (0.3 m,
0.5 km/h, 0.5 deg); ``miss``: no row within 2 m.

Prints a table and one JSON object on the last line (``worst``/``best`` ratio of RMSE to
the pair bound).

Usage: ``python bench/pair_accuracy_000.py [--trials 100] [--seed 7] [--only two_phase]``
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scenes_000 import KMH, TOL, Example, crb_sigmas  # noqa: E402

from hil.processing.crb_pair import multi_target_crb  # noqa: E402
from mocks.rf import ArrayGeometry, PointTarget, RfWorld  # noqa: E402

# (range m, velocity m/s, azimuth deg, amplitude) x 2
PAIRS = [
    [(30.0, 20 * KMH, 5.0, 0.08), (30.5, 22 * KMH, -2.0, 0.06)],
    [(40.0, 50 * KMH, -8.0, 0.07), (41.0, 45 * KMH, 4.0, 0.07)],
    [(25.0, -10 * KMH, 10.0, 0.09), (26.5, -5 * KMH, 2.0, 0.06)],
    [(50.0, 80 * KMH, 0.0, 0.06), (50.8, 80 * KMH, 8.0, 0.08)],
    # two "angle fit" failures of bench/scenes_000.py (two_phase_virtual, seed 3, scenes 41
    # and 190: beats 0.2-0.9 m apart, velocities right, an azimuth 0.5-0.95 deg off)
    [(79.3918, 17.5778, -15.6216, 0.072), (79.2132, 6.7097, -11.3688, 0.0961)],
    [(23.0359, 26.7277, -13.4798, 0.0983), (22.9794, 24.0339, -10.9234, 0.0889)],
]


def run(ex: Example, targets, trials: int, seed: int):
    """Per target: arrays of (d_range, d_velocity, d_azimuth) of its row in each trial (NaN: missed)."""
    noise = float(ex.dict["mock"]["noise_rms"])
    errs = np.full((len(targets), trials, 3), np.nan)
    truth = np.array([(r + v * ex.t_mid, v, az) for r, v, az, _ in targets])
    for k in range(trials):
        world = RfWorld(targets=[PointTarget(*t) for t in targets], array=ArrayGeometry(ex.positions), vco=ex.vco,
                        noise_rms=noise, adc_bits=int(ex.dict["mock"].get("adc_bits", 12)), seed=seed + k)
        ex.plan.wrap.clear()
        rows = ex.plan.process(world.synthesize_frame(ex.tables, 0.0).iq, k)
        if not rows.size:
            continue
        got = np.stack([rows["range_m"], rows["velocity_mps"], rows["azimuth_deg"]], axis=1)
        d = got[None] - truth[:, None]  # (targets, rows, 3)
        score = np.nan_to_num(np.max(np.abs(d) / np.array(TOL), axis=2), nan=np.inf)
        used: set[int] = set()
        for t, r in sorted(np.ndindex(score.shape), key=lambda tr: score[tr]):
            if np.isnan(errs[t, k, 0]) and r not in used and abs(d[t, r, 0]) < 2.0 and np.isfinite(d[t, r]).all():
                errs[t, k] = d[t, r]
                used.add(r)
    return errs


def main() -> None:
    parser = argparse.ArgumentParser(description="two_phase: close pairs' RMSE against the pair bound")
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--only", action="append", help="example name (default: two_phase, two_phase_virtual)")
    args = parser.parse_args()
    names = args.only or ["two_phase", "two_phase_virtual"]
    t0 = time.perf_counter()
    results = []
    print(f"{args.trials} trials per pair; bounds: the pair's joint (worst of 8 relative phases) and one target's alone")
    print(f"{'example':18s} {'pair':>4s} {'tgt':>3s} | {'az RMSE':>8s} {'az CRB2':>8s} {'az CRB1':>8s} {'ratio':>6s} | "
          f"{'v RMSE km/h':>11s} {'v CRB2':>8s} {'ratio':>6s} | {'fail':>4s} {'miss':>4s} | {'az med.':>7s}")
    for name in names:
        ex = Example(name)
        noise = float(ex.dict["mock"]["noise_rms"])
        for p, targets in enumerate(PAIRS):
            errs = run(ex, targets, args.trials, args.seed + 1000 * p)
            pair = multi_target_crb(ex.model, targets, 2 * noise**2, phases=8)
            for t, (r, v, az, amp) in enumerate(targets):
                e = errs[t][np.isfinite(errs[t, :, 0])]
                miss = args.trials - len(e)
                fail = miss + int(np.sum(np.any(np.abs(e) > np.array(TOL), axis=1)))
                rmse_v, rmse_az = (float(np.sqrt(np.mean(e[:, i] ** 2))) if len(e) else float("nan") for i in (1, 2))
                sv1, saz1 = crb_sigmas(ex.cfg.waveform, ex.positions, amp, noise, az)
                res = {"example": name, "pair": p, "target": t, "azimuth_rmse_deg": rmse_az,
                       "azimuth_crb_pair_deg": float(pair[t, 2]), "azimuth_crb_single_deg": saz1,
                       "velocity_rmse_mps": rmse_v, "velocity_crb_pair_mps": float(pair[t, 1]),
                       "azimuth_ratio": rmse_az / pair[t, 2], "velocity_ratio": rmse_v / pair[t, 1],
                       "failed": fail, "missed": miss,
                       "azimuth_median_abs_deg": float(np.median(np.abs(e[:, 2]))) if len(e) else float("nan")}
                # the median |error| over its value for a Gaussian of the bound's sigma (0.6745 sigma):
                # near 1 when most trials are at the bound and a few gross errors make the RMSE
                res["azimuth_median_ratio"] = res["azimuth_median_abs_deg"] / (0.6745 * pair[t, 2])
                results.append(res)
                print(f"{name:18s} {p:4d} {t:3d} | {rmse_az:8.4f} {pair[t, 2]:8.4f} {saz1:8.4f} "
                      f"{res['azimuth_ratio']:6.1f} | {rmse_v / KMH:11.4f} {pair[t, 1] / KMH:8.4f} "
                      f"{res['velocity_ratio']:6.1f} | {fail:4d} {miss:4d} | {res['azimuth_median_ratio']:7.1f}")
    elapsed = time.perf_counter() - t0
    ok = [r for r in results if np.isfinite(r["azimuth_ratio"])]
    print(f"elapsed {elapsed:.0f} s; ratio = RMSE / pair bound (the Hann window alone would give 1.22);"
          " az med. = median |azimuth error| / (0.6745 sigma of the pair bound)")
    print(json.dumps({"trials_per_point": args.trials, "seed": args.seed, "examples": names,
                      "worst_azimuth_ratio": round(max(r["azimuth_ratio"] for r in ok), 2),
                      "best_azimuth_ratio": round(min(r["azimuth_ratio"] for r in ok), 2),
                      "worst_velocity_ratio": round(max(r["velocity_ratio"] for r in ok), 2),
                      "best_velocity_ratio": round(min(r["velocity_ratio"] for r in ok), 2),
                      "failed": sum(r["failed"] for r in results), "elapsed_s": round(elapsed, 1),
                      "results": [{k: (round(v, 5) if isinstance(v, float) else v) for k, v in r.items()}
                                  for r in results]}))


if __name__ == "__main__":
    main()
