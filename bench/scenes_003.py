"""The seed-003 kinds on seeded random scenes the tests do not use.

For every kind, ``--scenes`` seeded random scenes (1-3 point targets, ranges 5-60 m,
velocities of both signs over what the kind claims to measure, 0 and near the ends
included, amplitudes log-uniform over 0.01-0.2 FS) are played through the RF world of
the mock bench (the kind's example config: its nonlinear VCO with the step response, its
noise and ADC, an exact V-f table) and processed by the kind's own plan
(``processing_plan(schedule, **[processing])``: the live processing, nothing else).
``--session`` scenes per kind also go through the real session (``Bench.open`` on the
example with the targets replaced, mock inline and unpaced: counter calibration, table
upload, links, assembly), scored the same way.

``fmcw_pattern`` also gets constructed scenes: two targets whose readings in one period
(fp+ or fp-) coincide within a bin while the other period separates them.

Scoring per scene: rows are matched to targets (one-to-one, within ``max(1 m, 3 bins)``
in range, by range and 0.1 m per m/s of rate difference). A target with no row is *missed*; a row with no target is a
*ghost*; a matched row whose range (or rate, where the kind measures one) is off by more
than the tolerance is an *error*. The tolerance is the larger of the kind's stated one
(that of its example test) and 6 Cramér-Rao bounds at the target's SNR. Range-only kinds
are scored against the range they read, ``R + v c_b`` (``c_b`` the sweep's range-Doppler
coupling, which they cannot remove without a rate). A scene is *unresolvable* (counted
apart) when two of its targets' readings lie within ``RESOLUTION_BINS`` range bins of each
other in every look of the kind (period, sequence) -- no processing of those looks can
separate them -- and *masked* when a target is more than ``MASK_DB`` below a neighbour
whose window main lobe it lies in.

Prints a table and, last line, one JSON object with the counts per kind.

Usage: ``python bench/scenes_003.py [--scenes 100] [--session 2] [--seed 1] [--kinds ...] [--vmax V]``
(``--vmax 38``: the Doppler-bank kinds beyond their fold, with ``max_speed_mps = 40``).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import tomli_w
import tomllib
from scipy.optimize import linear_sum_assignment

from hil.config import load_config_text
from hil.methods import processing_plan
from hil.processing.crb import range_rate_crb
from hil.processing.doppler import coupling_s
from hil.schedule import compile_schedule
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
RESOLUTION_BINS = 2.0  # Hann main-lobe half width: closer readings merge into one peak
MASK_DB = 20.0  # a target this much weaker than a neighbour within its main lobe is masked


@dataclasses.dataclass(frozen=True)
class Kind:
    """A kind's scene family: its example, the rates it claims, its stated tolerances."""

    example: str
    vmax_mps: float  # |rate| drawn up to this (what the kind claims to measure)
    rate: bool  # the kind reports velocity_mps
    range_tol_m: float
    rate_tol_mps: float = float("nan")
    info: bool = False  # in the table as information only


KINDS = {
    # range-only; its example holds targets at 2 and -1 m/s
    "stepped": Kind("stepped", 2.0, False, 0.05),
    # the seed's worked example: 100 ms periods, 7.6 m of coupling per m/s: stationary scenes
    "stepped_seed": Kind("stepped_seed", 0.0, False, 0.05),
    "fmcw_sawtooth": Kind("fmcw", 15.0, True, 0.03, 0.05),
    "two_period": Kind("two_period", 15.0, True, 0.2, 0.4),
    "dual_cw": Kind("dual_cw", 15.0, True, 0.3, 0.6),
    "dual_cw_random": Kind("dual_cw_random", 1.8, True, 0.05, 0.1),
    "fmcw_pattern": Kind("fmcw_pattern", 38.0, True, 0.02, 0.05),  # max_speed_mps 40
    # their ghosts beyond +-3.8 m/s are being fixed on another branch: within it here
    "pn_stepped": Kind("pn_stepped", 3.6, True, 0.05, 0.1, info=True),
    "bitreversed": Kind("bitreversed", 3.6, True, 0.05, 0.1, info=True),
    "band_hop": Kind("band_hop", 3.6, True, 0.05, 0.1, info=True),
}


def load_example(name: str, targets=None, **mock):
    """The example's config, mock inline and unpaced, targets replaced if given."""
    d = tomllib.loads((EXAMPLES / f"{name}.toml").read_text())
    d["mock"].update(realtime=False, process="inline", **mock)
    d["bench"]["frame_interval_s"] = 0.0
    d.get("output", {}).get("can", {})["enabled"] = False
    if targets is not None:
        d["mock"]["targets"] = targets
    return load_config_text(tomli_w.dumps(d), source=f"examples/{name}.toml")


class KindBench:
    """Schedule, plan, RF-world tables and reading coefficients of one kind's example."""

    def __init__(self, name: str) -> None:
        self.name, self.spec = name, KINDS[name]
        self.cfg = cfg = load_example(self.spec.example)
        self.vco = VcoModel(ideal=cfg.mock.ideal_vco, **dict(cfg.mock.vco))
        codes = np.unique(np.round(np.linspace(0, self.vco.max_code, 4097))).astype(np.int64)
        self.vf = VfTable(codes, self.vco.static_frequency(codes))
        self.sched = compile_schedule(cfg.waveform, vf_table=self.vf, sample_rate_hz=cfg.timing.sample_rate_hz,
                                      gate_delay_s=cfg.timing.gate_delay_s)
        self.plan = processing_plan(self.sched, **cfg.processing.plan_options())
        s = self.sched
        self.tables = TickTables(tick_period_s=1 / cfg.timing.sample_rate_hz, dac_code=s.dac_code,
                                 element=s.element, sample_mask=s.sample_mask, gate_delay_s=cfg.timing.gate_delay_s)
        rp = self.plan.range_plan
        self.bin_m = float(rp.bin_m) * rp.zero_pad  # resolution bin c / (2 B), not the padded one
        self.t_mid = float(s.t_s.mean())
        t = s.t_s[rp.index_map]
        # Each look's reading R + v c (c relative to the frame's mean sample time).
        looks = np.unique(rp.chirp_phase)
        self.look_c = np.array([np.mean([coupling_s(row, rp.center_freq_hz, rp.step_hz) + row.mean() - self.t_mid
                                         for row in t[rp.chirp_phase == p]]) for p in looks])
        if name in ("dual_cw", "dual_cw_random", "two_period"):  # one peak position for all sequences
            self.look_c = np.array([self.look_c.mean()])
        if name == "fmcw_sawtooth":
            self.look_c = np.array([self.plan.coupling_s])
        self.c_b = float(self.look_c.mean())
        positions = np.asarray(cfg.array.positions_m, dtype=float)
        self.array = ArrayGeometry(positions)
        groups = self.plan.ml.groups
        self.crb1 = range_rate_crb(s.freq_hz, s.t_s, groups, 1.0, rate=self.spec.rate)  # at SNR 1

    def expected_range(self, r0: float, v: float, t_mid: float) -> float:
        """The range the kind should report: at ``t_mid``, plus the coupling if it has no rate."""
        return r0 + v * t_mid + (0.0 if self.spec.rate else v * self.c_b)

    def tolerances(self, amplitude: float) -> tuple[float, float]:
        snr = amplitude ** 2 / (2 * self.cfg.mock.noise_rms ** 2)
        tr = max(self.spec.range_tol_m, 6 * self.crb1[0] / np.sqrt(snr))
        tv = max(self.spec.rate_tol_mps, 6 * self.crb1[1] / np.sqrt(snr)) if self.spec.rate else np.nan
        return tr, tv

    def classify(self, targets, triples: bool = False) -> str:
        """"ok", "unresolvable" (readings within RESOLUTION_BINS in every look), "masked", or
        "coincident" (within RESOLUTION_BINS in some looks, not all). With ``triples``
        (``--triples``) also "unresolvable": three targets' readings pairwise within
        RESOLUTION_BINS in one look (one main lobe holding three; fmcw_pattern splits a
        peak into two tones at most)."""
        out = "ok"
        if triples and len(targets) >= 3:
            reading = np.array([[r + v * c for c in self.look_c] for r, v, _ in targets[:3]]) / self.bin_m
            gaps = np.abs(reading[:, None, :] - reading[None, :, :])  # (3, 3, looks)
            if np.any(np.all(gaps[np.triu_indices(3, 1)] < RESOLUTION_BINS, axis=0)):
                return "unresolvable"
        for i in range(len(targets)):
            for j in range(i + 1, len(targets)):
                (ri, vi, ai), (rj, vj, aj) = targets[i][:3], targets[j][:3]
                sep = np.abs((ri - rj) + (vi - vj) * self.look_c) / self.bin_m
                if np.all(sep < RESOLUTION_BINS):
                    return "unresolvable"
                weak_db = 20 * np.log10(max(ai, aj) / min(ai, aj))
                if weak_db > MASK_DB and np.any(sep < RESOLUTION_BINS):
                    return "masked"
                if np.any(sep < RESOLUTION_BINS):
                    out = "coincident"
        return out

    def run_direct(self, targets, seed: int) -> np.ndarray:
        world = RfWorld(targets=[PointTarget(r, v, 0.0, a) for r, v, a in targets], array=self.array,
                        vco=self.vco, noise_rms=self.cfg.mock.noise_rms, adc_bits=self.cfg.mock.adc_bits, seed=seed)
        iq = world.synthesize_frame(self.tables, 0.0).iq
        return self.plan.process(iq, 0)

    def run_session(self, targets, seed: int) -> tuple[np.ndarray, float]:
        from hil.bench import Bench

        cfg = load_example(self.spec.example, seed=seed,
                           targets=[{"range_m": r, "velocity_mps": v, "amplitude": a} for r, v, a in targets])
        with Bench.open(cfg) as bench:
            result = bench.acquire(2)
        if not (result.ok and result.invalid_frames == 0):
            raise RuntimeError(f"{self.name}: session not ok: {result}")
        return result.targets_last_frame, result.frame_duration_s + self.t_mid

    def score(self, targets, rows: np.ndarray, t_mid: float) -> dict:
        truth = np.array([self.expected_range(r, v, t_mid) for r, v, _ in targets])
        got = np.asarray(rows["range_m"], dtype=float)
        gate = max(1.0, 3 * self.bin_m)
        dist = np.abs(truth[:, None] - got[None, :])
        cost = dist.copy()
        if self.spec.rate:  # two targets at one range apart in rate: match the rates too
            dv = np.abs(np.array([t[1] for t in targets])[:, None] - np.asarray(rows["velocity_mps"])[None, :])
            cost += 0.1 * np.nan_to_num(dv, nan=10.0)
        cost = np.where(dist <= gate, cost, 1e6)
        ti, ri = linear_sum_assignment(cost) if got.size else (np.zeros(0, int), np.zeros(0, int))
        keep = cost[ti, ri] < 1e6
        ti, ri = ti[keep], ri[keep]
        out = {"missed": len(targets) - ti.size, "ghosts": got.size - ri.size, "range_err": 0, "rate_err": 0,
               "worst_dr_over_tol": 0.0, "worst_dv_over_tol": 0.0, "detail": [], "dr": [], "dv": []}
        for t, r in zip(ti, ri):
            tr, tv = self.tolerances(targets[t][2])
            dr = float(got[r] - truth[t])
            out["dr"].append(abs(dr))
            out["worst_dr_over_tol"] = max(out["worst_dr_over_tol"], abs(dr) / tr)
            if abs(dr) > tr:
                out["range_err"] += 1
                out["detail"].append(f"target {t}: range off {dr:+.3f} m (tol {tr:.3f})")
            if self.spec.rate:
                dv = float(rows["velocity_mps"][r] - targets[t][1])
                if not np.isfinite(dv) or abs(dv) > tv:
                    out["rate_err"] += 1
                    out["detail"].append(f"target {t}: rate off {dv:+.3f} m/s (tol {tv:.3f})")
                out["dv"].append(abs(dv) if np.isfinite(dv) else np.inf)
                if np.isfinite(dv):
                    out["worst_dv_over_tol"] = max(out["worst_dv_over_tol"], abs(dv) / tv)
        return out


def draw_scene(rng: np.random.Generator, kind: Kind) -> list[tuple[float, float, float]]:
    """1-3 targets: range 5-60 m, rate 0 / near +-vmax / uniform, amplitude log-uniform 0.01-0.2."""
    out = []
    for _ in range(int(rng.integers(1, 4))):
        u = rng.uniform()
        if kind.vmax_mps == 0 or u < 0.2:
            v = 0.0
        elif u < 0.4:
            v = float(rng.choice([-1, 1]) * rng.uniform(0.9, 1.0) * kind.vmax_mps)
        else:
            v = float(rng.uniform(-kind.vmax_mps, kind.vmax_mps))
        out.append((float(rng.uniform(5.0, 60.0)), v, float(np.exp(rng.uniform(np.log(0.01), np.log(0.2))))))
    return out


def draw_coincident(rng: np.random.Generator, kb: KindBench) -> list[tuple[float, float, float]] | None:
    """Two targets whose readings coincide within a bin in one look (fp+ or fp-), apart in the other."""
    vmax = kb.spec.vmax_mps
    for _ in range(100):
        look = int(rng.integers(0, kb.look_c.size))
        r1, v1, v2 = rng.uniform(5, 60), rng.uniform(-vmax, vmax), rng.uniform(-vmax, vmax)
        r2 = r1 + (v1 - v2) * kb.look_c[look] + rng.uniform(-0.5, 0.5) * kb.bin_m
        other = np.abs((r1 - r2) + (v1 - v2) * kb.look_c) / kb.bin_m
        if 5 <= r2 <= 60 and np.max(other) > 2 * RESOLUTION_BINS:
            a1, a2 = np.exp(rng.uniform(np.log(0.01), np.log(0.2), 2))
            scene = [(float(r1), float(v1), float(a1)), (float(r2), float(v2), float(a2))]
            if rng.uniform() < 0.5:  # and sometimes a third, anywhere
                scene.append(draw_scene(rng, kb.spec)[0])
            return scene
    return None


def draw_near(rng: np.random.Generator, kb: KindBench) -> list[tuple[float, float, float]] | None:
    """Two targets whose readings lie 2-6 bins apart in every look (resolvable, each in
    the other's near sidelobes), rates drawn independently; half with a third anywhere."""
    vmax = kb.spec.vmax_mps
    for _ in range(100):
        r1 = rng.uniform(5, 60)
        v1, v2 = (rng.uniform(-vmax, vmax, 2) if vmax else (0.0, 0.0))
        look = int(rng.integers(0, kb.look_c.size))
        r2 = r1 + (v1 - v2) * kb.look_c[look] + rng.choice([-1, 1]) * rng.uniform(2.0, 6.0) * kb.bin_m
        sep = np.abs((r1 - r2) + (v1 - v2) * kb.look_c) / kb.bin_m
        if 5 <= r2 <= 60 and np.all(sep >= RESOLUTION_BINS) and np.all(sep <= 6.0):
            a1, a2 = np.exp(rng.uniform(np.log(0.01), np.log(0.2), 2))
            scene = [(float(r1), float(v1), float(a1)), (float(r2), float(v2), float(a2))]
            if rng.uniform() < 0.5:
                scene.append(draw_scene(rng, kb.spec)[0])
            return scene
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description="seed-003 kinds on random scenes")
    parser.add_argument("--scenes", type=int, default=100)
    parser.add_argument("--coincident", type=int, default=60, help="constructed fmcw_pattern scenes")
    parser.add_argument("--session", type=int, default=2, help="scenes per kind through the real session")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--kinds", nargs="*", default=list(KINDS))
    parser.add_argument("--verbose", action="store_true", help="print every failing scene")
    parser.add_argument("--near", type=int, default=0,
                        help="scenes per kind with two targets 2-6 bins apart in every look (class 'near')")
    parser.add_argument("--triples", action="store_true",
                        help="class three readings within RESOLUTION_BINS in one look as unresolvable")
    parser.add_argument("--vmax", type=float, default=None,
                        help="draw rates up to this |v|, m/s, for every kind run (default: each kind's own)")
    args = parser.parse_args()
    if args.vmax is not None:
        for name in args.kinds:
            KINDS[name] = dataclasses.replace(KINDS[name], vmax_mps=float(args.vmax))
    t0 = time.perf_counter()
    summary = {}
    for name in args.kinds:
        kb = KindBench(name)
        rng = np.random.default_rng([args.seed, sum(map(ord, name))])
        tally = {c: {"scenes": 0, "targets": 0, "missed": 0, "ghosts": 0, "range_err": 0, "rate_err": 0,
                     "failed_scenes": 0, "dr": [], "dv": []} for c in ("ok", "coincident", "near", "unresolvable", "masked", "session")}
        worst = {"dr_over_tol": 0.0, "dv_over_tol": 0.0}
        jobs = [("random", draw_scene(rng, kb.spec)) for _ in range(args.scenes)]
        if name == "fmcw_pattern":
            jobs += [("coincident", s) for s in (draw_coincident(rng, kb) for _ in range(args.coincident)) if s]
        jobs += [("session", draw_scene(rng, kb.spec)) for _ in range(args.session)]
        if args.near:  # after the default jobs, from their own stream: the default scenes unchanged
            near_rng = np.random.default_rng([args.seed, sum(map(ord, name)), 7])
            jobs += [("near", s) for s in (draw_near(near_rng, kb) for _ in range(args.near)) if s]
        for k, (family, scene) in enumerate(jobs):
            seed = args.seed * 1_000_003 + k
            cls = kb.classify(scene, triples=args.triples)
            if family == "session":
                rows, t_mid = kb.run_session(scene, seed)
                cls = "session" if cls == "ok" else cls
            else:
                rows, t_mid = kb.run_direct(scene, seed), kb.t_mid
                if family == "coincident" and cls == "ok":  # the draw's coincidence was more than RESOLUTION_BINS
                    cls = "coincident"
                if family == "near" and cls == "ok":
                    cls = "near"
            s = kb.score(scene, rows, t_mid)
            tl = tally[cls]
            tl["scenes"] += 1
            tl["targets"] += len(scene)
            for key in ("missed", "ghosts", "range_err", "rate_err", "dr", "dv"):
                tl[key] += s[key]
            bad = s["missed"] or s["ghosts"] or s["range_err"] or s["rate_err"]
            tl["failed_scenes"] += bool(bad)
            if cls in ("ok", "coincident", "near", "session"):
                worst["dr_over_tol"] = max(worst["dr_over_tol"], s["worst_dr_over_tol"])
                worst["dv_over_tol"] = max(worst["dv_over_tol"], s["worst_dv_over_tol"])
            if bad and args.verbose:
                got = [(round(float(r), 3), round(float(v), 3)) for r, v in zip(rows["range_m"], rows["velocity_mps"])]
                print(f"  {name} {family}/{cls} #{k}: scene {[(round(r, 2), round(v, 2), round(a, 3)) for r, v, a in scene]}"
                      f" -> {got}; missed {s['missed']} ghosts {s['ghosts']} {s['detail']}", file=sys.stderr)
        for tl in tally.values():  # matched targets' |error|: 95th percentile and worst
            for key in ("dr", "dv"):
                e = np.array(tl.pop(key), dtype=float)
                tl[f"{key}_p95"] = float(np.percentile(e, 95)) if e.size else float("nan")
                tl[f"{key}_max"] = float(e.max()) if e.size else float("nan")
        summary[name] = {"info_only": kb.spec.info, "vmax_mps": kb.spec.vmax_mps, **worst,
                         **{c: v for c, v in tally.items() if v["scenes"]}}
    print(f"{'kind':18s} {'class':13s} {'scenes':>6s} {'tgts':>5s} {'miss':>5s} {'ghost':>5s} {'R err':>5s} "
          f"{'v err':>5s} {'failed':>6s} {'dR p95/max m':>13s} {'dv p95/max m/s':>15s}")
    for name, s in summary.items():
        for c in ("ok", "coincident", "near", "session", "unresolvable", "masked"):
            if c in s:
                t = s[c]
                tag = f"{name}{' (info)' if s['info_only'] else ''}"
                print(f"{tag:18s} {c:13s} {t['scenes']:6d} {t['targets']:5d} {t['missed']:5d} {t['ghosts']:5d} "
                      f"{t['range_err']:5d} {t['rate_err']:5d} {t['failed_scenes']:6d} "
                      f"{t['dr_p95']:6.3f}/{t['dr_max']:6.3f} {t['dv_p95']:7.3f}/{t['dv_max']:7.3f}")
    print(f"elapsed {time.perf_counter() - t0:.1f} s")
    print(json.dumps({"seed": args.seed, "scenes": args.scenes, "kinds": summary}))


if __name__ == "__main__":
    main()
