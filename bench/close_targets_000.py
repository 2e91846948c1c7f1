"""Two targets close in range (US 7,928,897 B2, 5th embodiment): random scenes, failure counts.

Each scene is one frame of the seed's schedule (``examples/two_phase.toml``: five elements
at d = 1.46 lambda, dt = 50 us, 6 cycles per phase) in the mock RF world (its VCO, 12-bit
ADC, noise_rms 1e-3), processed by the kind's processing. Two targets: the first at a
uniform range in 10..70 m, the second ``gap`` farther (uniform in the bin's interval),
azimuths uniform in -18..18 deg at least 4 deg apart, velocities uniform in -35..95 km/h,
amplitudes uniform in 0.05..0.1. A scene **fails** if a target has no row within
its tolerances, or if the frame has more rows than targets. Seeds fixed (scene ``i`` of
a bin: ``default_rng([seed, bin, i])``). Tolerances (``--criterion``): ``fixed`` 0.3 m in
range, 0.5 km/h in velocity and 0.5 deg in azimuth (the figures before the pair bound);
``pair`` (default) the larger of those and 6 sigma of the pair's joint Cramer-Rao bound
(:func:`hil.processing.crb_pair.multi_target_crb`, worst of 8 relative phases) when the
two beats are within 3 m on a ramp direction (``bench/scenes_000``'s close scenes; every
scene of the first two bins), else the fixed ones. Both are counted in every run.

Each scene is also classed by the resolution criterion (:func:`separations`,
:func:`resolvable`): *resolvable* if the two targets are more than one Rayleigh cell apart
in the up beat, the down beat (the Hann window's 2 bins, 1.0 m: range and velocity
together, the beats being ``r +- k v``) or the apparent angle of phase 1 (the beamwidth
``lambda / (M d)``, 0.137 in sine), *unresolvable* otherwise.

Prints per bin the failures (resolvable and unresolvable apart) and the worst errors of
the matched rows, and one JSON object on the last line:
``{"bins": {"0-1.5": failures, ...}, "by_criterion": {"0-1.5": {"resolvable": n,
"resolvable_failed": n, ...}}, "scenes_per_bin": n, ...}``.

Usage: ``python bench/close_targets_000.py [--scenes 30] [--seed 0] [--verbose] [--criterion pair|fixed]``
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from hil.config import load_config
from hil.constants import C
from hil.methods import processing_plan
from hil.processing.crb_pair import multi_target_crb, sample_model
from hil.schedule import compile_schedule
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

ROOT = Path(__file__).resolve().parents[1]
KMH = 1 / 3.6
BINS = ((0.0, 1.5), (1.5, 3.0), (3.0, 6.0))
TOL = (0.3, 0.5 * KMH, 0.5)  # range m, velocity m/s, azimuth deg
NOISE_RMS = 1e-3
CLOSE_M, CRB_SIGMAS, PAIR_PHASES = 3.0, 6.0, 8  # as bench/scenes_000.py
CRITERIA = ("pair", "fixed")


def scene(rng: np.random.Generator, gap: tuple[float, float]) -> list[tuple[float, float, float, float]]:
    r0 = rng.uniform(10.0, 70.0)
    r1 = r0 + rng.uniform(*gap)
    while True:
        az = rng.uniform(-18.0, 18.0, 2)
        if abs(az[0] - az[1]) >= 4.0:
            break
    v = rng.uniform(-35.0, 95.0, 2) * KMH
    amp = rng.uniform(0.05, 0.1, 2)
    return [(r0, v[0], az[0], amp[0]), (r1, v[1], az[1], amp[1])]


def separations(targets, w) -> dict[str, float]:
    """The pair's distances in the three measured coordinates, each over its Rayleigh cell.

    - ``up``, ``down``: beat distances on the up and the (reversed) down ramps, in units
      of the Hann window's Rayleigh resolution, 2 FFT bins of the unpadded ramp
      (``2 c / (2 B)`` = 1.0 m of range): the beats are ``r + k v`` and ``r - k v``
      (``k = f_c N t_tick / B``, the Doppler shift's range equivalent, 0.065 m per m/s), so
      a difference in velocity separates them as a difference in range does;
    - ``angle``: distance of the apparent sines of phase 1,
      ``sin(theta) - 2 V T1 / d`` folded into one period ``lambda / d``, in units of the
      array's Rayleigh beamwidth ``lambda / (M d)`` in sine (0.137 here; the two phases'
      distances differ by ``2 dV dt / d``, a few per cent of it).
    """
    (r0, v0, a0, _), (r1, v1, a1, _) = targets
    f_c = w.f_start_hz + 0.5 * w.bandwidth_hz
    k = f_c * w.samples_per_ramp * 1e-6 / w.bandwidth_hz
    cell_m = 2.0 * C / (2.0 * w.bandwidth_hz)
    lam, d = w.wavelength_m, w.element_spacing_m
    period = lam / d
    du = (np.sin(np.radians(a0)) - np.sin(np.radians(a1))) - 2.0 * (v0 - v1) * w.interval_ticks * 1e-6 / d
    du = abs((du + 0.5 * period) % period - 0.5 * period)
    beam = lam / (len(w.active_elements) * d)
    return {"up": abs((r0 - r1) + k * (v0 - v1)) / cell_m, "down": abs((r0 - r1) - k * (v0 - v1)) / cell_m,
            "angle": du / beam}


def resolvable(sep: dict[str, float]) -> bool:
    """More than one Rayleigh cell apart in the up beat, the down beat or the apparent angle."""
    return max(sep.values()) > 1.0


def tolerances(targets, criterion: str = "pair") -> np.ndarray:
    """Per target (range m, velocity m/s, azimuth deg): ``TOL``, or with ``pair`` and the
    beats within ``CLOSE_M`` on a direction, ``max(TOL, 6 sigma)`` of the pair's joint bound."""
    tol = np.tile(np.array(TOL), (len(targets), 1))
    if criterion == "fixed" or len(targets) != 2:  # run_targets also takes one target (tests)
        return tol
    global _SETUP
    if _SETUP is None:
        _SETUP = _Setup()
    w = _SETUP.plan.waveform
    (r0, v0, _, _), (r1, v1, _, _) = targets
    k = (w.f_start_hz + 0.5 * w.bandwidth_hz) * w.samples_per_ramp * 1e-6 / w.bandwidth_hz
    if min(abs((r0 - r1) + k * (v0 - v1)), abs((r0 - r1) - k * (v0 - v1))) < CLOSE_M:
        sig = multi_target_crb(_SETUP.model, targets, 2 * NOISE_RMS**2, phases=PAIR_PHASES)
        tol = np.maximum(tol, CRB_SIGMAS * sig)
    return tol


def evaluate(rows: np.ndarray, targets, t_mid: float, tol=None):
    """(failed, [(dr, dv, daz) of each target's best row]); ``tol`` per target (rows of
    :func:`tolerances`), default the fixed ``TOL``."""
    errs, failed = [], rows.size > len(targets)
    tol = np.broadcast_to(np.array(TOL) if tol is None else np.asarray(tol), (len(targets), 3))
    for (r, v, az, _), t_tol in zip(targets, tol):
        if rows.size == 0:
            errs.append((np.inf, np.inf, np.inf))
            failed = True
            continue
        d = np.stack([rows["range_m"] - (r + v * t_mid), rows["velocity_mps"] - v, rows["azimuth_deg"] - az], axis=1)
        score = np.nan_to_num(np.max(np.abs(d) / t_tol, axis=1), nan=np.inf)
        k = int(np.argmin(score))
        errs.append(tuple(d[k]))
        failed |= not score[k] <= 1.0
    return failed, errs


class _Setup:
    """The seed's schedule, the mock VCO and the processing plan, built once."""

    def __init__(self) -> None:
        cfg = load_config(ROOT / "examples" / "two_phase.toml")
        self.positions = cfg.array.positions_m
        self.vco = VcoModel(ideal=False)
        codes = np.linspace(0, self.vco.max_code, 257).round()
        vf = VfTable(codes, self.vco.static_frequency(codes))
        sched = compile_schedule(cfg.waveform, vf_table=vf, sample_rate_hz=cfg.timing.sample_rate_hz,
                                 gate_delay_s=cfg.timing.gate_delay_s)
        self.tables = TickTables(sched.tick_period_s, sched.dac_code, sched.element, sched.sample_mask,
                                 sched.gate_delay_s)
        self.plan = processing_plan(sched, **cfg.processing.plan_options())
        self.model = sample_model(self.plan.waveform, self.positions, sched.tick_period_s)
        self.t_mid = float(sched.t_s.mean())
        self.t_proc, self.n_proc = 0.0, 0


_SETUP: _Setup | None = None
CRITERION = "pair"  # the criterion run_targets reports (main's --criterion)
LAST: dict[str, bool] = {}  # the last scene's failure under each criterion


def run_scene(b: int, i: int, *, seed: int = 0):
    """(targets, rows, failed, errors) of scene ``i`` of bin ``b``."""
    rng = np.random.default_rng([seed, b, i])
    targets = scene(rng, BINS[b])
    return run_targets(targets, int(rng.integers(1 << 30)), i)


def run_targets(targets, noise_seed: int, index: int = 0):
    """(targets, rows, failed, errors) of one frame of ``targets`` (range, velocity,
    azimuth, amplitude) with noise seed ``noise_seed``: what :func:`run_scene` runs, for
    tests that pin a scene by its targets rather than by the generator's indices."""
    global _SETUP
    if _SETUP is None:
        _SETUP = _Setup()
    s = _SETUP
    world = RfWorld(targets=[PointTarget(*t) for t in targets], array=ArrayGeometry(s.positions),
                    vco=s.vco, noise_rms=NOISE_RMS, adc_bits=12, seed=noise_seed)
    iq = world.synthesize_frame(s.tables, 0.0).iq
    s.plan.wrap.clear()  # scenes are independent frames (no previous frame's targets)
    t0 = time.perf_counter()
    rows = s.plan.process(iq, index)
    s.t_proc += time.perf_counter() - t0
    s.n_proc += 1
    judged = {c: evaluate(rows, targets, s.t_mid, tolerances(targets, c)) for c in CRITERIA}
    LAST.clear()
    LAST.update({c: j[0] for c, j in judged.items()})
    failed, errs = judged[CRITERION]
    return targets, rows, failed, errs


CRITERION_TEXT = {"fixed": "0.3 m, 0.5 km/h, 0.5 deg",
                  "pair": "0.3 m, 0.5 km/h, 0.5 deg or 6 sigma of the pair's joint bound if larger (beats < 3 m apart)"}


def run_bin(b: int, scenes: int, *, seed: int = 0) -> list[int]:
    """Indices of the failed scenes of bin ``b``."""
    return [i for i in range(scenes) if run_scene(b, i, seed=seed)[2]]


def main() -> None:
    parser = argparse.ArgumentParser(description="two_phase: two targets close in range")
    parser.add_argument("--scenes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--verbose", action="store_true")
    parser.add_argument("--criterion", choices=CRITERIA, default="pair",
                        help="tolerances: max(fixed, 6 sigma of the pair bound) for close pairs (default), or the "
                             "fixed ones (the figures before it); both are counted")
    args = parser.parse_args()
    global CRITERION
    CRITERION = args.criterion
    other = [c for c in CRITERIA if c != args.criterion][0]
    out, by_cell = {}, {}
    for b, gap in enumerate(BINS):
        fails, worst = 0, np.zeros(3)
        counts = {"resolvable": 0, "resolvable_failed": 0, "unresolvable": 0, "unresolvable_failed": 0,
                  f"resolvable_failed_{other}": 0, f"unresolvable_failed_{other}": 0}
        for i in range(args.scenes):
            targets, rows, failed, errs = run_scene(b, i, seed=args.seed)
            sep = separations(targets, _SETUP.plan.waveform)
            kind = "resolvable" if resolvable(sep) else "unresolvable"
            counts[kind] += 1
            counts[kind + "_failed"] += failed
            counts[f"{kind}_failed_{other}"] += LAST[other]
            fails += failed
            good = np.array([e for e in errs if np.all(np.isfinite(e))]).reshape(-1, 3)
            if not failed and good.size:
                worst = np.maximum(worst, np.abs(good).max(axis=0))
            if args.verbose and failed:
                print(f"  bin {gap} scene {i} ({kind}: up {sep['up']:.2f}, down {sep['down']:.2f}, angle "
                      f"{sep['angle']:.2f} cells): targets "
                      f"{[(round(t[0], 2), round(float(t[1]) / KMH, 1), round(float(t[2]), 1)) for t in targets]} rows "
                      f"{[(round(float(r['range_m']), 2), round(float(r['velocity_mps']) / KMH, 1), round(float(r['azimuth_deg']), 1)) for r in rows]}")
        key = f"{gap[0]:g}-{gap[1]:g}"
        out[key] = fails
        by_cell[key] = counts
        print(f"gap {key:>7s} m: {fails:2d} of {args.scenes} failed (resolvable: {counts['resolvable_failed']} of "
              f"{counts['resolvable']}, unresolvable: {counts['unresolvable_failed']} of {counts['unresolvable']}; "
              f"'{other}': {counts[f'resolvable_failed_{other}']} and {counts[f'unresolvable_failed_{other}']}); "
              f"worst errors of the passing scenes: range {worst[0]:.3f} m, velocity {worst[1] / KMH:.3f} km/h, "
              f"azimuth {worst[2]:.3f} deg")
    ms = 1e3 * _SETUP.t_proc / _SETUP.n_proc
    print("resolvable = more than one Rayleigh cell apart in the up beat, the down beat (2 bins = 1.0 m) or the "
          "apparent angle of phase 1 (lambda / (M d) = 0.137 in sine)")
    print(f"processing {ms:.2f} ms per frame")
    print(f"criterion {args.criterion}: {CRITERION_TEXT[args.criterion]}")
    print(json.dumps({"bins": out, "by_criterion": by_cell, "scenes_per_bin": args.scenes, "seed": args.seed,
                      "criterion": args.criterion,
                      "tolerance": {"range_m": TOL[0], "velocity_kmh": 0.5, "azimuth_deg": TOL[2]},
                      "processing_ms_per_frame": round(ms, 3)}))


if __name__ == "__main__":
    main()
