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
    d["mock"].update(realtime=False, process="inline", **mock)
    cfg = load_config_text(tomli_w.dumps(d), source=f"examples/{name}.toml")
    with Bench.open(cfg) as bench:
        result = bench.acquire(frames)
    return cfg, result


def check_scene(cfg, result, frames: int, *, range_tol_m: float, velocity_tol_mps: float = 0.1):
    assert result.ok and result.invalid_frames == 0
    # the last frame's centre: frames start every frame_interval_s (or back to back)
    period = cfg.bench.frame_interval_s or result.frame_duration_s
    check_rows(cfg, result.targets_last_frame, (frames - 1) * period + 0.5 * result.frame_duration_s,
               range_tol_m=range_tol_m, velocity_tol_mps=velocity_tol_mps)


def check_rows(cfg, rows, t_mid: float, *, range_tol_m: float, velocity_tol_mps: float = 0.1):
    """Exactly the scene's targets, at their range at ``t_mid`` (and rate, where measured)."""
    truth = [(t.range_m + t.velocity_mps * t_mid, t.velocity_mps) for t in cfg.mock.targets]
    assert len(rows) == len(truth), rows
    for r, v in truth:
        k = int(np.argmin(np.abs(rows["range_m"] - r)))
        assert abs(rows["range_m"][k] - r) < range_tol_m, (r, rows)
        if np.isfinite(rows["velocity_mps"][k]):
            assert abs(rows["velocity_mps"][k] - v) < velocity_tol_mps, (v, rows)


@pytest.mark.parametrize("name", sorted(NAMES))
def test_example_runs_with_hil_acquire_and_reports_its_scene(tmp_path, capsys, name):
    from hil.cli import main
    from hil.config import load_config
    from hil.recording import open_recording

    assert main(["acquire", str(EXAMPLES / f"{name}.toml"), "--frames", "2", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "Targets of the last valid frame" in out and "invalid frames  0" in out
    with open_recording(tmp_path / "recording.h5") as rec:
        assert rec.n_frames == 2 and rec.valid.all()
        rows = rec.targets_of(1)
        frame_s = rec.schedule.attrs["tick_period_s"] * rec.schedule.ticks["dac_code"].size
    range_tol, velocity_tol = NAMES[name]
    check_rows(load_config(EXAMPLES / f"{name}.toml"), rows, 1.5 * frame_s, range_tol_m=range_tol,
               velocity_tol_mps=velocity_tol)
