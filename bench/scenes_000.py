"""two_phase (US 7,928,897 B2): seeded random scenes for every example and waveform variant.

For each example of the kind (``examples/two_phase*.toml``), the default with the
beamformer spectrum, and each waveform variant of FIG. 7 and FIG. 14-17 (the default
example with ``shape`` / ``interval_ticks`` / ``high_speed`` changed), random scenes of 1-3
point targets:

- ranges uniform in 5..80 m (a quarter of the targets within 1.5 m of an end);
- azimuths uniform over ``[azimuth_min, azimuth_max]`` (a third within the last 1 deg of
  either end, each sign);
- velocities uniform over ``[v_min, v_max]`` (a third within the last 3 % of the span at
  either end);
- amplitudes uniform in 0.05..0.1; the example's noise, VCO and 12-bit ADC.

Each scene is one frame of the example's schedule (its first table) synthesised by the
mock RF world (:class:`mocks.rf.RfWorld`) and processed by the kind's processing (what the
session does per frame, without the links). With ``--session N`` the first ``N`` scenes of
each example also run through the real session (:class:`hil.bench.Bench`: mock boards
inline and unpaced, calibration, upload, acquisition; the variable-dt example over 8
frames so that its tracker switches tables), judged on the last frame.

A target **passes** if one row (each row matched to at most one target, greedily by
normalised error) is within the tolerances: range 0.3 m (at the frame's centre time),
velocity 0.5 km/h and azimuth 0.5 deg, or 6 sigma of the target's Cramer-Rao bound where
that is larger (``bench/accuracy_000.py``'s bound for the example's array, cycles and dt,
per-sample SNR ``A^2 / (2 noise_rms^2)``; it matters for the short dt of
``two_phase_wide`` and the small aperture of ``two_phase_virtual``). A
target without a passing row is a failure of the largest normalised error of its best row
(``range``, ``velocity``, ``azimuth``; a NaN velocity counts as ``velocity``), or
``missed`` if no row is within 2 m in range; rows beyond the matched ones are ``ghost``.
An azimuth one period ``lambda / d`` of sine off (the other candidate of Eq. 12; range and
velocity right) is ``wrap``: not counted as a failure of the scene. With the examples'
``d = 1.46 lambda`` at Eq. 14's limit for +-20 deg, the candidates' period 0.6849 leaves
only 0.0006 of sine beyond the span (+-20.03 deg), so a target within the estimate's
error of an end of the span is reported at the other end; no processing of one frame can
tell (across frames the plan's ``wrap`` memory does, :mod:`hil.methods.two_phase_wrap`;
the scenes here are independent frames, so it is cleared before each).
Scenes with two targets whose beats lie within 3 m of range on a ramp direction (the
Doppler shifts the up beat by ``+k v`` and the down beat by ``-k v``, ``k`` = 0.065 m per
m/s here: targets 3 m apart in range may share a beat) are counted apart as ``close``
(``bench/close_targets_000.py`` studies them); those whose every close pair is more than
one Rayleigh cell apart in a beat or the apparent angle (:func:`pair_resolvable`) are
also counted as ``resolv.`` (``close_resolvable``, ``close_resolvable_failed``).

``--criterion pair`` (default): the targets of a close group (targets linked by beats
within ``CLOSE_M`` on a ramp direction; two, or all three) are judged against
``max(fixed, 6 sigma)`` of their *joint* bound (:func:`hil.processing.crb_pair.multi_target_crb`,
the worst over 8 relative phases, range included), lone targets against the single bound
as before. ``--criterion single``: every target against the single bound (the figures
before the pair bound). Both are counted in every run; the table shows the chosen one,
the JSON both (``by_criterion``).

Prints a table per example and one JSON object on the last line.

Usage: ``python bench/scenes_000.py [--scenes 40] [--seed 0] [--session 2] [--only NAME] [--verbose]
[--criterion pair|single]``
"""
from __future__ import annotations

import argparse
import copy
import json
import time
import tomllib
from pathlib import Path

import numpy as np

from hil.config import load_config_text
from hil.methods import processing_plan
from hil.processing.crb_pair import multi_target_crb, sample_model
from hil.table_select import compile_tables
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

ROOT = Path(__file__).resolve().parents[1]
KMH = 1 / 3.6
TOL = (0.3, 0.5 * KMH, 0.5)  # range m, velocity m/s, azimuth deg at dt = 50 us
CLOSE_M = 3.0
CRB_SIGMAS = 6.0
PAIR_PHASES = 8  # relative phases the joint bound is maximised over
CRITERIA = ("pair", "single")
KINDS = ("range", "velocity", "azimuth", "missed", "ghost", "wrap")

# name -> (example file, waveform overrides)
EXAMPLES = {
    "two_phase": ("two_phase.toml", {}),
    "two_phase_wide": ("two_phase_wide.toml", {}),
    "two_phase_unequal": ("two_phase_unequal.toml", {}),
    "two_phase_virtual": ("two_phase_virtual.toml", {}),
    "two_phase_variable": ("two_phase_variable.toml", {}),
    "fig7_high_speed": ("two_phase.toml", {"high_speed": 3}),
    "fig14_sawtooth": ("two_phase.toml", {"shape": "sawtooth"}),
    "fig15_no_gap_phase1": ("two_phase.toml", {"interval_ticks": 4 + 512}),
    "fig16_sawtooth_pair": ("two_phase.toml", {"shape": "sawtooth_pair"}),
    "fig17_triangle_gap": ("two_phase.toml", {"shape": "triangle_gap"}),
    "two_phase_beamformer": ("two_phase.toml", {"spectrum": "beamformer"}),  # last: the others keep their seeds
}


def example_dict(name: str) -> dict:
    """The example's config as a dict, overrides applied, the mock inline and unpaced."""
    path, overrides = EXAMPLES[name]
    d = tomllib.loads((ROOT / "examples" / path).read_text())
    d["waveform"].update(overrides)
    d["mock"].update({"realtime": False, "process": "inline"})
    return d


def draw_scene(rng: np.random.Generator, w: dict) -> list[tuple[float, float, float, float]]:
    """1-3 targets (range, velocity, azimuth, amplitude) across the example's ranges."""
    out = []
    for _ in range(int(rng.integers(1, 4))):
        r = rng.uniform(5.0, 6.5) if rng.random() < 0.125 else (
            rng.uniform(78.5, 80.0) if rng.random() < 0.143 else rng.uniform(5.0, 80.0))
        lo, hi = w["azimuth_min_deg"], w["azimuth_max_deg"]
        az = rng.uniform(lo, hi)
        if rng.random() < 1 / 3:
            az = rng.uniform(hi - 1.0, hi) if rng.random() < 0.5 else rng.uniform(lo, lo + 1.0)
        vlo, vhi = w["v_min_mps"], w["v_max_mps"]
        v = rng.uniform(vlo, vhi)
        if rng.random() < 1 / 3:
            edge = 0.03 * (vhi - vlo)
            v = rng.uniform(vhi - edge, vhi) if rng.random() < 0.5 else rng.uniform(vlo, vlo + edge)
        out.append((float(r), float(v), float(az), float(rng.uniform(0.05, 0.1))))
    return out


def crb_sigmas(wf, positions_m: np.ndarray, amplitude: float, noise_rms: float, azimuth_deg: float):
    """(sigma_velocity_mps, sigma_azimuth_deg) of the Cramer-Rao bound of one target
    alone (``bench/accuracy_000.py``, docs/methods.md), per-sample SNR ``A^2 / (2 noise^2)``."""
    lam, d = wf.wavelength_m, wf.element_spacing_m
    x = np.asarray(positions_m)[list(wf.active_elements)]
    sxx = float(np.sum((x - x.mean()) ** 2))
    k = wf.cycles * wf.ramps_per_section
    var_u = (2 * noise_rms**2 / amplitude**2) * lam**2 / (8 * np.pi**2 * k * wf.samples_per_ramp * sxx)
    t1, dt = wf.interval_ticks * 1e-6, wf.delta_ticks * 1e-6
    var_v = (d / (2 * dt)) ** 2 * 2 * var_u
    var_s = ((t1 + dt) ** 2 + t1**2) * var_u / dt**2
    return float(np.sqrt(var_v)), float(np.degrees(np.sqrt(var_s)) / np.cos(np.radians(azimuth_deg)))


def tolerances(wf, positions_m, targets, noise_rms: float) -> np.ndarray:
    """Per target (range, velocity, azimuth): ``TOL``, or 6 sigma of the bound if larger."""
    out = []
    for _, _, az, amp in targets:
        sv, sa = crb_sigmas(wf, positions_m, amp, noise_rms, az)
        out.append((TOL[0], max(TOL[1], CRB_SIGMAS * sv), max(TOL[2], CRB_SIGMAS * sa)))
    return np.array(out)


def close_groups(targets, w: dict) -> list[list[int]]:
    """Indices of the targets linked by beats within ``CLOSE_M`` on a ramp direction
    (connected groups of two or more)."""
    beats = beats_m(targets, w)
    n = len(targets)
    label = list(range(n))
    for i in range(n):
        for k in range(i + 1, n):
            if any(abs(b[i] - b[k]) < CLOSE_M for b in beats):
                old, new = label[k], label[i]
                label = [new if x == old else x for x in label]
    groups = [[i for i in range(n) if label[i] == g] for g in sorted(set(label))]
    return [g for g in groups if len(g) > 1]


def tolerances_pair(wf, model, positions_m, targets, noise_rms: float, w: dict) -> np.ndarray:
    """:func:`tolerances`, but the targets of a close group get ``max(TOL, 6 sigma)`` of
    the group's joint bound (:func:`hil.processing.crb_pair.multi_target_crb`, the worst
    of ``PAIR_PHASES`` relative phases; range, velocity and azimuth)."""
    tol = tolerances(wf, positions_m, targets, noise_rms)
    for group in close_groups(targets, w):
        sig = multi_target_crb(model, [targets[i] for i in group], 2 * noise_rms**2, phases=PAIR_PHASES)
        for i, row in zip(group, sig):
            tol[i] = np.maximum(TOL, CRB_SIGMAS * row)
    return tol


def evaluate(rows: np.ndarray, targets, t_mid: float, tol: np.ndarray, period: float = 0.0) -> dict[str, int]:
    """Failures of one frame's rows by kind (module docstring); ``period``: ``lambda / d``,
    the spacing of Eq. 12's candidates of sin(theta) (a row one period off is ``wrap``)."""
    fails = dict.fromkeys(KINDS, 0)
    truth = np.array([(r + v * t_mid, v, az) for r, v, az, _ in targets])
    got = np.stack([rows["range_m"], rows["velocity_mps"], rows["azimuth_deg"]], axis=1) if rows.size else np.zeros((0, 3))
    err = got[None, :, :] - truth[:, None, :]  # (targets, rows, 3)
    tol = np.broadcast_to(tol, truth.shape)[:, None, :]
    score = np.nan_to_num(np.max(np.abs(err) / tol, axis=2), nan=np.inf)
    free_t, free_r = set(range(len(targets))), set(range(len(rows)))
    for t, r in sorted(np.ndindex(score.shape), key=lambda tr: score[tr]):
        if t in free_t and r in free_r and score[t, r] <= 1.0:
            free_t.discard(t)
            free_r.discard(r)
    for t in sorted(free_t):
        near = [r for r in free_r if abs(err[t, r, 0]) < 2.0]
        if not near:
            fails["missed"] += 1
            continue
        r = min(near, key=lambda r: score[t, r])
        e = np.nan_to_num(np.abs(err[t, r]) / tol[t, 0], nan=np.inf)
        kind = ("range", "velocity", "azimuth")[int(np.argmax(e))]
        if kind == "azimuth" and period and max(e[0], e[1]) <= 1.0:
            ds = np.sin(np.radians(got[r, 2])) - np.sin(np.radians(truth[t, 2]))
            if abs(abs(ds) - period) < 0.02:  # the other candidate of Eq. 12
                kind = "wrap"
        fails[kind] += 1
        free_r.discard(r)
    fails["ghost"] = len(free_r)
    return fails


def beats_m(targets, w: dict) -> list[np.ndarray]:
    """Beat positions of the targets on each ramp direction the shape has, in metres of
    range: ``r + k v`` on the up ramps, ``r - k v`` on the (reversed) down ramps, with
    ``k = f_c N t_tick / B`` the Doppler shift's range equivalent (m per m/s)."""
    f_c = w["f_start_hz"] + 0.5 * w["bandwidth_hz"]
    k = f_c * w["samples_per_ramp"] * 1e-6 / w["bandwidth_hz"]  # 1 tick = 1 us in every example
    r = np.array([t[0] for t in targets])
    v = np.array([t[1] for t in targets])
    sides = [r + k * v]
    if w.get("shape", "triangle") in ("triangle", "triangle_gap"):
        sides.append(r - k * v)
    return sides


def pair_resolvable(a, b, wf, w: dict) -> bool:
    """Whether two targets are more than one Rayleigh cell apart in the up beat, the down
    beat (shapes with down ramps) or the apparent angle of phase 1
    (``bench/close_targets_000.separations``, generalised): the Hann window's cell is
    2 bins of the unpadded ramp, ``2 c / (2 B)`` of range; the apparent sine
    ``sin(theta) - 2 V T1 / d`` folded into one period ``lambda / d``, over the array's
    beamwidth ``lambda / D`` with ``D = (x_last - x_first) M / (M - 1)`` (``M d`` for
    equal spacing; the real spacing, not a virtual one)."""
    beats = beats_m([a, b], w)
    cell_m = 2.0 * 299792458.0 / (2.0 * w["bandwidth_hz"])
    sep = [abs(x[0] - x[1]) / cell_m for x in beats]
    lam, d = wf.wavelength_m, wf.element_spacing_m
    period = lam / d
    du = (np.sin(np.radians(a[2])) - np.sin(np.radians(b[2]))) - 2.0 * (a[1] - b[1]) * wf.interval_ticks * 1e-6 / d
    du = abs((du + 0.5 * period) % period - 0.5 * period)
    slots = wf.active_slots
    m = len(slots)
    beam = lam / ((slots[-1] - slots[0]) * d * m / (m - 1))
    return max(sep + [du / beam]) > 1.0


def close_resolvable(targets, w: dict, wf) -> bool:
    """A close scene whose every close pair (:func:`close_scene`) is resolvable (:func:`pair_resolvable`)."""
    beats = beats_m(targets, w)
    for i in range(len(targets)):
        for k in range(i + 1, len(targets)):
            if any(abs(b[i] - b[k]) < CLOSE_M for b in beats) and not pair_resolvable(targets[i], targets[k], wf, w):
                return False
    return True


def close_scene(targets, w: dict) -> bool:
    """Two targets whose beats are within ``CLOSE_M`` on a ramp direction."""
    if len(targets) < 2:
        return False
    return any(np.min(np.abs(b[:, None] - b[None, :])[np.triu_indices(len(b), 1)]) < CLOSE_M
               for b in beats_m(targets, w))


class Example:
    """One example's schedule (first table), mock VCO and processing plan, built once."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.dict = d = example_dict(name)
        self.cfg = cfg = load_config_text(__import__("tomli_w").dumps(d), source=f"<{name}>")
        self.w = d["waveform"]
        self.vco = VcoModel(ideal=bool(d["mock"].get("ideal_vco", False)))
        codes = np.linspace(0, self.vco.max_code, 257).round()
        vf = VfTable(codes, self.vco.static_frequency(codes))
        schedules, base = compile_tables(cfg.waveform, vf_table=vf, sample_rate_hz=cfg.timing.sample_rate_hz,
                                         gate_delay_s=cfg.timing.gate_delay_s)
        sched = schedules[base]
        self.tables = TickTables(sched.tick_period_s, sched.dac_code, sched.element, sched.sample_mask,
                                 sched.gate_delay_s)
        self.plan = processing_plan(sched, **cfg.processing.plan_options())
        self.t_mid = float(sched.t_s.mean())
        self.positions = cfg.array.positions_m
        self.period = cfg.waveform.wavelength_m / cfg.waveform.element_spacing_m
        self.model = sample_model(self.plan.waveform, self.positions, sched.tick_period_s)
        self.criterion = "pair"
        self.last: dict[str, dict[str, int]] = {}  # the last scene's failures under each criterion
        self.t_proc, self.n_proc = 0.0, 0

    def tol(self, targets, criterion: str | None = None) -> np.ndarray:
        noise = float(self.dict["mock"]["noise_rms"])
        if (criterion or self.criterion) == "single":
            return tolerances(self.cfg.waveform, self.positions, targets, noise)
        return tolerances_pair(self.cfg.waveform, self.model, self.positions, targets, noise, self.w)

    def judge(self, rows, targets, t_mid: float) -> dict[str, int]:
        """Failures under :attr:`criterion`; both criteria's in :attr:`last`."""
        self.last = {c: evaluate(rows, targets, t_mid, self.tol(targets, c), self.period) for c in CRITERIA}
        return self.last[self.criterion]

    def scene(self, i: int, seed: int):
        rng = np.random.default_rng([seed, list(EXAMPLES).index(self.name), i])
        return draw_scene(rng, self.w), int(rng.integers(1 << 30))

    def run_direct(self, i: int, seed: int = 0):
        """(targets, rows, failures) of scene ``i`` through the RF world and the plan."""
        targets, world_seed = self.scene(i, seed)
        world = RfWorld(targets=[PointTarget(*t) for t in targets], array=ArrayGeometry(self.positions),
                        vco=self.vco, noise_rms=float(self.dict["mock"]["noise_rms"]),
                        adc_bits=int(self.dict["mock"].get("adc_bits", 12)), seed=world_seed)
        iq = world.synthesize_frame(self.tables, 0.0).iq
        self.plan.wrap.clear()  # scenes are independent frames (no previous frame's targets)
        t0 = time.process_time()
        rows = self.plan.process(iq, i)
        self.t_proc += time.process_time() - t0
        self.n_proc += 1
        return targets, rows, self.judge(rows, targets, self.t_mid)

    def run_session(self, i: int, seed: int = 0):
        """(targets, rows, failures) of scene ``i`` through a real session on the mock bench."""
        import tomli_w

        from hil.bench import Bench

        targets, world_seed = self.scene(i, seed)
        d = copy.deepcopy(self.dict)
        d["mock"]["targets"] = [{"range_m": r, "velocity_mps": v, "azimuth_deg": az, "amplitude": a}
                                for r, v, az, a in targets]
        d["mock"]["seed"] = world_seed
        n = 8 if self.w.get("table_delta_ticks") else 2
        cfg = load_config_text(tomli_w.dumps(d), source=f"<{self.name} scene {i}>")
        with Bench.open(cfg) as bench:
            result = bench.acquire(n)
        rows = result.targets_last_frame
        t_mid = (n - 0.5) * result.frame_duration_s
        if not result.ok or result.invalid_frames:
            return targets, rows, dict.fromkeys(KINDS, 0) | {"missed": len(targets)}
        return targets, rows, self.judge(rows, targets, t_mid)


def fmt(targets, rows) -> str:
    t = [(round(r, 2), round(v / KMH, 1), round(az, 2)) for r, v, az, _ in targets]
    g = [(round(float(x["range_m"]), 2), round(float(x["velocity_mps"]) / KMH, 1), round(float(x["azimuth_deg"]), 2))
         for x in rows]
    return f"targets {t} rows {g}"


def main() -> None:
    parser = argparse.ArgumentParser(description="two_phase: random scenes for every example")
    parser.add_argument("--scenes", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--session", type=int, default=0, help="scenes per example also run as a real session")
    parser.add_argument("--only", action="append", help="example name (repeatable)")
    parser.add_argument("--verbose", action="store_true")
    parser.add_argument("--criterion", choices=CRITERIA, default="pair",
                        help="tolerance of close targets: 6 sigma of the pair's joint bound (default) or the "
                             "single-target bound (the figures before it); both are counted")
    args = parser.parse_args()
    names = args.only or list(EXAMPLES)
    out: dict[str, dict] = {}
    other = [c for c in CRITERIA if c != args.criterion][0]
    header = (f"{'example':22s} {'scenes':>6s} {'failed':>6s} {'close':>9s} {'resolv.':>9s} "
              + " ".join(f"{k:>8s}" for k in KINDS))
    print(f"criterion {args.criterion} (the last column: close and resolvable failures under '{other}')")
    print(header + f" {'ms/frame':>8s} {'session':>8s} {other:>9s}")
    for name in names:
        ex = Example(name)
        ex.criterion = args.criterion
        n_close = wraps = n_res = 0
        count = {c: {"failed": 0, "close_failed": 0, "close_resolvable_failed": 0} for c in CRITERIA}
        kinds = dict.fromkeys(KINDS, 0)
        for i in range(args.scenes):
            targets, rows, f = ex.run_direct(i, args.seed)
            wraps += f["wrap"]
            close = close_scene(targets, ex.w)
            n_close += close
            res = close and close_resolvable(targets, ex.w, ex.cfg.waveform)
            n_res += res
            for c, fc in ex.last.items():
                bad_c = sum(v for k, v in fc.items() if k != "wrap") > 0
                count[c]["failed"] += bad_c and not close
                count[c]["close_failed"] += bad_c and close
                count[c]["close_resolvable_failed"] += bad_c and res
            bad = sum(v for k, v in f.items() if k != "wrap") > 0
            if not close:
                for k in KINDS:
                    kinds[k] += f[k]
            if args.verbose and (bad or f["wrap"]):
                tag = (' (close, resolvable)' if res else ' (close)') if close else ''
                print(f"  {name} scene {i}{tag}: {f} {fmt(targets, rows)}")
        sess_failed = 0
        for i in range(args.session):
            targets, rows, f = ex.run_session(i, args.seed)
            bad = sum(v for k, v in f.items() if k != "wrap") > 0 and not close_scene(targets, ex.w)
            sess_failed += bad
            if args.verbose and sum(f.values()):
                print(f"  {name} session scene {i}: {f} {fmt(targets, rows)}")
        ms = 1e3 * ex.t_proc / max(ex.n_proc, 1)
        cc, co = count[args.criterion], count[other]
        print(f"{name:22s} {args.scenes - n_close:6d} {cc['failed']:6d} {cc['close_failed']:4d}/{n_close:<4d} "
              f"{cc['close_resolvable_failed']:4d}/{n_res:<4d} "
              + " ".join(f"{kinds[k]:8d}" for k in KINDS)
              + f" {ms:8.2f} {f'{sess_failed}/{args.session}' if args.session else '-':>8s}"
              + f" {co['close_failed']:4d} {co['close_resolvable_failed']:4d}")
        out[name] = {"scenes": args.scenes - n_close, "failed": cc["failed"], "close_scenes": n_close,
                     "wrap_all": wraps, "close_failed": cc["close_failed"],
                     "close_resolvable": n_res, "close_resolvable_failed": cc["close_resolvable_failed"], **kinds,
                     "cpu_ms_per_frame": round(ms, 2), "session_scenes": args.session, "session_failed": sess_failed,
                     "by_criterion": count}
    print(f"tolerances: range 0.3 m; velocity 0.5 km/h, azimuth 0.5 deg or {CRB_SIGMAS:g} sigma of the CRB if larger"
          " (criterion 'pair': the joint bound of a close group's targets, range included; 'single': each target's"
          f" own bound); 'close' = scenes with two beats < {CLOSE_M:g} m apart on a ramp direction (failed/count),"
          " not in the other columns; 'resolv.' = the close scenes whose close pairs are more than one Rayleigh"
          " cell apart in a beat or the apparent angle (failed/count)")
    totals = {c: {k: sum(v["by_criterion"][c][k] for v in out.values())
                  for k in ("failed", "close_failed", "close_resolvable_failed")} for c in CRITERIA}
    print(json.dumps({"examples": out, "scenes_per_example": args.scenes, "seed": args.seed,
                      "criterion": args.criterion,
                      "tolerance": {"range_m": TOL[0], "velocity_kmh": 0.5, "azimuth_deg": TOL[2],
                                    "or_crb_sigmas": CRB_SIGMAS},
                      "total_failed": totals[args.criterion]["failed"],
                      "total_close_resolvable_failed": totals[args.criterion]["close_resolvable_failed"],
                      "totals_by_criterion": totals,
                      "total_session_failed": sum(v["session_failed"] for v in out.values())}))


if __name__ == "__main__":
    main()
