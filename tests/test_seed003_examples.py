"""Every example of the seed-003 kinds reports exactly its scene's targets on the mock bench."""
from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from hil.bench import Bench
from hil.config import load_config_text

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
# Tolerances (range m, velocity m/s): two_period's rate is a range difference over 2.6 ms
# (measured spread 0.03-0.11 m/s over 12 frames at these levels) and its range carries
# f_c T / (n df) = 0.38 s times that error; dual_cw's rate is (R_peak - R_phase) / 1.8 s,
# R_phase from the phase at 80 m per radian.
NAMES = {"stepped_seed": (0.05, 0.1), "pn_stepped": (0.05, 0.1), "bitreversed": (0.05, 0.1),
         "band_hop": (0.05, 0.1), "two_period": (0.2, 0.4), "fmcw_pattern": (0.02, 0.05),
         "dual_cw": (0.3, 0.6), "dual_cw_random": (0.05, 0.1)}


def run_example(name: str, frames: int = 2, **mock):
    d = tomllib.loads((EXAMPLES / f"{name}.toml").read_text())
    d["mock"].update(realtime=False, **mock)
    cfg = load_config_text(tomli_w.dumps(d), source=f"examples/{name}.toml")
    with Bench.open(cfg) as bench:
        result = bench.acquire(frames)
    return cfg, result


def check_scene(cfg, result, frames: int, *, range_tol_m: float, velocity_tol_mps: float = 0.1):
    assert result.ok and result.invalid_frames == 0
    rows = result.targets_last_frame
    t_mid = (frames - 0.5) * result.frame_duration_s
    truth = [(t.range_m + t.velocity_mps * t_mid, t.velocity_mps) for t in cfg.mock.targets]
    assert len(rows) == len(truth), rows
    for r, v in truth:
        k = int(np.argmin(np.abs(rows["range_m"] - r)))
        assert abs(rows["range_m"][k] - r) < range_tol_m, (r, rows)
        if np.isfinite(rows["velocity_mps"][k]):
            assert abs(rows["velocity_mps"][k] - v) < velocity_tol_mps, (v, rows)


@pytest.mark.parametrize("name", sorted(NAMES))
def test_example_reports_its_scene(name):
    cfg, result = run_example(name)
    range_tol, velocity_tol = NAMES[name]
    check_scene(cfg, result, 2, range_tol_m=range_tol, velocity_tol_mps=velocity_tol)
