"""fmcw_sawtooth: the velocity fold of a target 2-6 bins from another, chosen by likelihood.

Scenes pinned from ``bench/scenes_003.py --near`` (seeds 1 and 3), each with a target one
or more folds (1.9 m/s) off on the code before (8e54891: the fold from the residual's range
walk) for 6 noise seeds of 6, and right here for 6 of 6 (docs/methods.md,
"fmcw_sawtooth", item 5).
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def kb():
    spec = importlib.util.spec_from_file_location("scenes_003", ROOT / "bench" / "scenes_003.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("scenes_003", mod)  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod.KindBench("fmcw_sawtooth")


# (targets (range m, rate m/s, amplitude FS), noise seed); on 8e54891 the fold was off:
PINNED = [
    ([(13.1725, 13.5716, 0.097), (14.2732, 2.2366, 0.1341)], 1000006),  # 2.24 m/s read 0.34
    ([(27.3815, 13.4217, 0.0598), (28.6393, -2.4245, 0.0734)], 1000098),  # -2.42 read -10.02
    ([(36.4876, 8.1717, 0.0546), (38.0189, -12.5252, 0.0513)], 3000172),  # -12.53 read -14.43
]


@pytest.mark.parametrize("scene, seed", PINNED)
@pytest.mark.parametrize("noise", [0, 7919])
def test_close_targets_fold_within_tolerance(kb, scene, seed, noise):
    rows = kb.run_direct(scene, seed + noise)
    s = kb.score(scene, rows, kb.t_mid)
    assert (s["missed"], s["ghosts"], s["range_err"], s["rate_err"]) == (0, 0, 0, 0), (rows, s["detail"])
