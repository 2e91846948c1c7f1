"""Close pairs of bench/scenes_000.py (seed 1, the seed tuned on) that each fix of
docs/methods.md "Close pairs: the remaining classes, per variant" put right, one class
each (hil.methods.two_phase_close, two_phase_close_split): every target of the scene has a
row within the bench's tolerances and there is no extra row."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# (example, scene of seed 1, what failed on main)
SCENES = [
    ("two_phase_virtual", 0, "azimuths 0.8 deg off: a neighbour 2.6 m away on the up ramps, beyond the 4-bin refit"),
    ("two_phase_virtual", 33, "azimuth 1.5 deg off: the merged direction's fitted snapshots in the final sines"),
    ("fig17_triangle_gap", 149, "an extra row: a cross-pairing of two targets' up and down beats"),
    ("fig17_triangle_gap", 23, "an extra row: the cross-pairing taken for a target by the pair refit"),
    ("two_phase", 184, "a target missed: its right split refused by the weaker target's excess"),
    ("fig15_no_gap_phase1", 51, "(passed on main; missed once the pair refit reached 3 m) a third target in a pair's beat"),
]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("scenes_000", ROOT / "bench" / "scenes_000.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name,scene,why", SCENES, ids=[f"{n}-{i}" for n, i, _ in SCENES])
def test_close_pair_class_is_measured(bench, name, scene, why):
    ex = bench.Example(name)
    targets, rows, failures = ex.run_direct(scene, 1)
    assert bench.close_scene(targets, ex.w) and bench.close_resolvable(targets, ex.w, ex.cfg.waveform)
    assert sum(v for k, v in failures.items() if k != "wrap") == 0, (why, failures, bench.fmt(targets, rows))
