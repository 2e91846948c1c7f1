"""Variable dt with tracking (US 7,928,897 B2, claims 4 and 12): the gain in accuracy.

Two targets at constant velocity in the mock RF world; three preloaded two_phase schedules
of the seed's array (dt = 50 us, 250 us, 1 ms; 4 cycles per phase). The controller
(:class:`hil.methods.two_phase_variable.VariableDeltaT`, with the project's tracker) starts
with dt = 50 us (Eq. 9 for -40..100 km/h) and, once both targets are confirmed tracks, uses
the largest dt with dt < lambda / (2 (alpha + beta) tau). Prints per-frame errors, the
RMSE of velocity and azimuth of the same scene and noise with dt fixed at 50 us and with
the tracked choice (frames at the largest dt), and one JSON object on the last line with
the gains (fixed RMSE / tracked RMSE).

The script drives the RF world (``mocks.rf``) directly. Usage:
``python bench/variable_dt_000.py [--frames 40] [--noise 0.01]``
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from hil.constants import C
from hil.methods.two_phase_variable import VariableDeltaT
from hil.schedule import compile_schedule, waveform_from_dict
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

KMH = 1 / 3.6
LAM = C / 76.5e9
TARGETS = [(25.0, 40 * KMH, 6.0, 0.05), (70.0, -20 * KMH, -12.0, 0.05)]  # 2.4 s: they never meet


def main() -> None:
    parser = argparse.ArgumentParser(description="variable dt with tracking")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--noise", type=float, default=0.03, help="noise_rms per I/Q (amplitude 0.05)")
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    vco = VcoModel(ideal=False)
    codes = np.linspace(0, vco.max_code, 257).round()
    vf = VfTable(codes, vco.static_frequency(codes))
    d = 1.46 * LAM
    base = dict(kind="two_phase", f_start_hz=76.35e9, bandwidth_hz=300e6, samples_per_ramp=256,
                interval_ticks=1000, element_spacing_m=d, cycles=4)
    schedules = [compile_schedule(waveform_from_dict({**base, "delta_ticks": dt}), vf_table=vf, sample_rate_hz=1e6,
                                  gate_delay_s=0.6e-6) for dt in (50, 250, 1000)]
    fixed = run(schedules[:1], vco, d, args, quiet=True)
    variable = run(schedules, vco, d, args)
    rm = {}
    for name, errs in (("fixed", fixed), ("variable", variable)):
        e = np.array([x for x in errs if x[0] == max(y[0] for y in errs)])  # the largest dt used
        rm[name] = (float(np.sqrt(np.nanmean(e[:, 1] ** 2))), float(np.sqrt(np.nanmean(e[:, 2] ** 2))),
                    len(e), float(e[0, 0]))
        print(f"{name:8s}: dt {rm[name][3] * 1e6:6.0f} us, velocity RMSE {rm[name][0]:.5f} m/s, azimuth RMSE "
              f"{rm[name][1]:.4f} deg over {rm[name][2]} detections")
    print(json.dumps({"frames": args.frames, "noise_rms": args.noise, "dt_fixed_s": rm["fixed"][3],
                      "dt_tracked_s": rm["variable"][3],
                      "velocity_rmse_gain": round(rm["fixed"][0] / rm["variable"][0], 2),
                      "azimuth_rmse_gain": round(rm["fixed"][1] / rm["variable"][1], 2),
                      "frames_before_switch": sum(1 for x in variable if x[0] != rm["variable"][3]) // 2}))


def run(schedules, vco, d, args, *, quiet=False):
    """Play the chosen schedule of each frame in the RF world; errors (dt, dv, daz) per detection."""
    world = RfWorld(targets=[PointTarget(*t) for t in TARGETS], array=ArrayGeometry(np.arange(5) * d), vco=vco,
                    noise_rms=args.noise, adc_bits=12, seed=args.seed)
    ctl = VariableDeltaT(schedules, min_range_m=2.0)
    if not quiet:
        print(f"dt limit with alpha + beta = 15 m/s^2: {ctl.dt_limit_s(schedules[-1].frame_duration_s) * 1e3:.2f} ms "
              f"at tau = {schedules[-1].frame_duration_s * 1e3:.0f} ms")
    t0 = 0.0
    errors = []
    for k in range(args.frames):
        s = schedules[ctl.current]
        tables = TickTables(s.tick_period_s, s.dac_code, s.element, s.sample_mask, s.gate_delay_s)
        t_mid = t0 + s.t_s.mean()
        choice = ctl.process(world.synthesize_frame(tables, t0).iq, k, t_mid)
        t0 += s.frame_duration_s
        line = []
        for r0, v0, az0, _ in TARGETS:
            if choice.rows.size == 0:
                continue
            row = choice.rows[np.argmin(np.abs(choice.rows["range_m"] - (r0 + v0 * t_mid)))]
            ev, ea = row["velocity_mps"] - v0, row["azimuth_deg"] - az0
            errors.append((choice.delta_t_s, ev, ea))
            line.append(f"dv {ev:+.4f} m/s daz {ea:+.3f} deg")
        if not quiet:
            print(f"frame {k:3d} dt {choice.delta_t_s * 1e6:6.0f} us  ids {[int(i) for i in choice.track_ids]}  "
                  + "; ".join(line))
    return errors


if __name__ == "__main__":
    main()
