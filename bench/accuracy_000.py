"""Accuracy of the two_phase method (US 7,928,897 B2) against the Cramer-Rao bound.

Seeded Monte Carlo on the seed's array, schedule and dt (``examples/two_phase.toml``: five
elements at d = 1.46 lambda, T1 = 1 ms, dt = 50 us, 6 cycles per phase, up and down ramps
of 256 samples). Each trial is one frame of the mock RF world (exact delay phase with the
element positions, moving target, ideal VCO, 12-bit ADC, seeded thermal noise) processed
by the kind's own processing (Capon by default). Per-sample SNR ``A^2 / sigma^2`` with
``sigma^2 = 2 noise_rms^2`` the complex noise power. RMSE of the true azimuth and of the
velocity against the bound of docs/methods.md ("Accuracy against the Cramer-Rao bound"):

    var(u_p) >= sigma^2 lambda^2 / (8 pi^2 K N A^2 sum (x_m - mean x)^2)   (each phase)
    var(V)   >= (d / (2 dt))^2 (var u1 + var u2)
    var(sin theta) >= (T2^2 var u1 + T1^2 var u2) / dt^2,  var(theta) = that / cos^2 theta

(K snapshots per phase = cycles x ramps per section, N samples per ramp). The last line is
a JSON object with the worst ``azimuth_rmse_over_crb`` and ``velocity_rmse_over_crb``.

This script drives the RF world (``mocks.rf``) directly, as the tests do.

Usage: ``python bench/accuracy_000.py [--trials 200] [--spectrum capon] [--window boxcar]``
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from hil.config import load_config
from hil.methods import processing_plan
from hil.schedule import compile_schedule
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

ROOT = Path(__file__).resolve().parents[1]
KMH = 1 / 3.6
AMPLITUDE = 0.1
SCENES = [  # (range m, velocity m/s, azimuth deg)
    (30.0, 30 * KMH, 5.0),
    (50.0, -25 * KMH, -15.0),
]


def crb(waveform, positions_m, tick_s, snr_db, azimuth_deg):
    """(sigma_azimuth_deg, sigma_velocity_mps) of the bound for one target."""
    lam, d = waveform.wavelength_m, waveform.element_spacing_m
    x = np.asarray(positions_m)[list(waveform.active_elements)]
    sxx = float(np.sum((x - x.mean()) ** 2))
    k = waveform.cycles * waveform.ramps_per_section
    n = waveform.samples_per_ramp
    noise_over_signal = 10 ** (-snr_db / 10)  # sigma^2 / A^2
    var_u = noise_over_signal * lam**2 / (8 * math.pi**2 * k * n * sxx)
    t1 = waveform.interval_ticks * tick_s
    dt = waveform.delta_ticks * tick_s
    t2 = t1 + dt
    var_v = (d / (2 * dt)) ** 2 * 2 * var_u
    var_s = (t2**2 + t1**2) * var_u / dt**2
    var_theta = var_s / math.cos(math.radians(azimuth_deg)) ** 2
    return math.degrees(math.sqrt(var_theta)), math.sqrt(var_v)


def main() -> None:
    parser = argparse.ArgumentParser(description="two_phase azimuth/velocity RMSE against the CRB")
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--spectrum", default="capon", choices=["capon", "beamformer"])
    parser.add_argument("--seed", type=int, default=2024)
    parser.add_argument("--window", default=None, help="range window (default: the example's, Hann)")
    args = parser.parse_args()

    cfg = load_config(ROOT / "examples" / "two_phase.toml")
    wf_dict = {**cfg.waveform.to_dict(), "spectrum": args.spectrum}
    vco = VcoModel(ideal=True)
    codes = np.linspace(0, vco.max_code, 257).round()
    vf = VfTable(codes, vco.static_frequency(codes))
    sched = compile_schedule(wf_dict, vf_table=vf, sample_rate_hz=cfg.timing.sample_rate_hz,
                             gate_delay_s=cfg.timing.gate_delay_s)
    options = {**cfg.processing.plan_options(), "min_range_m": 2.0}
    if args.window:
        options["window"] = args.window
    plan = processing_plan(sched, **options)
    waveform = plan.waveform
    tables = TickTables(sched.tick_period_s, sched.dac_code, sched.element, sched.sample_mask, sched.gate_delay_s)
    geometry = ArrayGeometry(cfg.array.positions_m)
    t_mid = sched.t_s.mean()

    t0 = time.perf_counter()
    results = []
    print(f"two_phase ({args.spectrum}, window {options['window']}), {args.trials} trials per point, amplitude {AMPLITUDE}, "
          f"{waveform.cycles} cycles x {waveform.ramps_per_section} ramps x {waveform.samples_per_ramp} samples "
          "per phase")
    header = (f"{'R m':>5} {'v km/h':>7} {'az deg':>7} {'SNR dB':>6} | {'az RMSE':>8} {'az CRB':>8} {'ratio':>5} | "
              f"{'v RMSE m/s':>10} {'v CRB':>8} {'ratio':>5} | miss")
    print(header)
    for i, (r0, v0, az0) in enumerate(SCENES):
        for snr_db in (10.0, 20.0):
            noise_rms = AMPLITUDE / math.sqrt(2 * 10 ** (snr_db / 10))
            err_az, err_v, missed = [], [], 0
            for trial in range(args.trials):
                world = RfWorld(targets=[PointTarget(r0, v0, az0, AMPLITUDE)], array=geometry, vco=vco,
                                noise_rms=noise_rms, adc_bits=12,
                                seed=args.seed + 100_000 * i + 1000 * int(snr_db) + trial)
                rows = plan.process(world.synthesize_frame(tables, 0.0).iq, 0)
                near = rows[np.abs(rows["range_m"] - (r0 + v0 * t_mid)) < 1.0] if rows.size else rows
                if near.size == 0 or np.isnan(near["velocity_mps"]).all():
                    missed += 1
                    continue
                row = near[np.argmax(near["power_db"])]
                err_az.append(row["azimuth_deg"] - az0)
                err_v.append(row["velocity_mps"] - v0)
            rmse_az = float(np.sqrt(np.mean(np.square(err_az))))
            rmse_v = float(np.sqrt(np.mean(np.square(err_v))))
            crb_az, crb_v = crb(waveform, cfg.array.positions_m, sched.tick_period_s, snr_db, az0)
            results.append({"range_m": r0, "velocity_kmh": v0 / KMH, "azimuth_deg": az0, "snr_db": snr_db,
                            "azimuth_rmse_deg": rmse_az, "azimuth_crb_deg": crb_az,
                            "velocity_rmse_mps": rmse_v, "velocity_crb_mps": crb_v, "missed": missed,
                            "azimuth_bias_deg": float(np.mean(err_az)), "velocity_bias_mps": float(np.mean(err_v))})
            print(f"{r0:5.1f} {v0 / KMH:7.1f} {az0:7.1f} {snr_db:6.1f} | {rmse_az:8.4f} {crb_az:8.4f} "
                  f"{rmse_az / crb_az:5.2f} | {rmse_v:10.5f} {crb_v:8.5f} {rmse_v / crb_v:5.2f} | {missed}")
    elapsed = time.perf_counter() - t0
    worst_az = max(r["azimuth_rmse_deg"] / r["azimuth_crb_deg"] for r in results)
    worst_v = max(r["velocity_rmse_mps"] / r["velocity_crb_mps"] for r in results)
    print(f"elapsed {elapsed:.1f} s; the Hann range window alone costs sqrt(1.5) = 1.22 in RMSE")
    print(json.dumps({"trials_per_point": args.trials, "spectrum": args.spectrum, "window": options["window"],
                      "azimuth_rmse_over_crb": round(worst_az, 4), "velocity_rmse_over_crb": round(worst_v, 4),
                      "missed": sum(r["missed"] for r in results), "elapsed_s": round(elapsed, 1)}))


if __name__ == "__main__":
    main()
