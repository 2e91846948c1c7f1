"""No ghost targets from the DAC: a single strong target gives exactly one target, every kind.

Whole DAC codes leave each commanded frequency up to half a code step off the uniform grid,
in a repeating pattern; its spurs sit 40-65 dB below a strong target (hil.processing.spurs)
and used to be reported as targets."""
from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from hil.bench import Bench
from hil.config import load_config_text
from hil.methods import METHODS

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
KINDS = {"fmcw_sawtooth": None, "two_phase": "two_phase.toml", "stepped": "stepped.toml", "stepped_seed": "stepped_seed.toml",
         "pn_stepped": "pn_stepped.toml", "bitreversed": "bitreversed.toml", "band_hop": "band_hop.toml",
         "two_period": "two_period.toml", "fmcw_pattern": "fmcw_pattern.toml",
         "dual_cw": "dual_cw.toml", "dual_cw_random": "dual_cw_random.toml"}


def _single_target_config(example: str | None, range_m: float):
    if example is None:  # the FMCW sawtooth bench (the built-in default before two_phase)
        text = (Path(__file__).resolve().parent / "data" / "fmcw_bench.toml").read_text()
    else:
        text = (EXAMPLES / example).read_text()
    d = tomllib.loads(text)
    # 0.3 full scale over 3e-4 RMS noise: ~60 dB SNR per chirp after the FFT.
    d["mock"].update(realtime=False, process="inline", noise_rms=3e-4,
                     targets=[{"range_m": range_m, "velocity_mps": 0.0, "amplitude": 0.3}])
    d["processing"]["min_range_m"] = 0.5
    return load_config_text(tomli_w.dumps(d), source=f"<{example or 'default'} single target>")


def test_every_registered_kind_is_covered():
    assert set(METHODS) <= set(KINDS) | {"stepped_seed"}, sorted(METHODS)


@pytest.mark.parametrize("range_m", [12.0, 60.0])  # spurs grow with range: 60 m is the hardest
@pytest.mark.parametrize("name", sorted(KINDS))
def test_a_single_strong_target_is_exactly_one_target(name, range_m):
    cfg = _single_target_config(KINDS[name], range_m)
    with Bench.open(cfg) as bench:
        result = bench.acquire(1)
    rows = result.targets_last_frame
    assert len(rows) == 1, (name, range_m, rows[["range_m", "power_db"]])
    assert abs(rows["range_m"][0] - range_m) < 0.05
    assert np.isfinite(rows["power_db"][0])


def _screenless(example: str | None, range_m: float):
    cfg = _single_target_config(example, range_m)
    return dataclasses.replace(cfg, processing=dataclasses.replace(cfg.processing, dac_spur_screen=False))


SEED003 = sorted(k for k in KINDS if k != "two_phase")  # two_phase rounds to the nearest code (its own kind)


@pytest.mark.parametrize("name", SEED003)
def test_dithered_codes_alone_leave_one_target_without_the_spur_screen(name):
    # The source removal on its own: the detector's DAC-spur screen switched off.
    with Bench.open(_screenless(KINDS[name], 60.0)) as bench:
        rows = bench.acquire(1).targets_last_frame
    assert len(rows) == 1 and abs(rows["range_m"][0] - 60.0) < 0.05, (name, rows[["range_m", "power_db"]])


# With nearest-code rounding and no screen these kinds reported ghosts at 60 m (stepped 2,
# pn_stepped 2, bitreversed 2, dual_cw_random 3, fmcw_sawtooth 28 targets): the test above
# fails without the dithered rounding.
@pytest.mark.parametrize("name", ["stepped", "pn_stepped", "bitreversed", "dual_cw_random", "fmcw_sawtooth"])
def test_nearest_code_rounding_without_the_screen_reports_dac_ghosts(name, monkeypatch):
    waveform = METHODS["stepped" if name == "stepped_seed" else name].waveform
    monkeypatch.setattr(waveform, "code_rounding", "nearest")
    cfg = _screenless(KINDS[name], 60.0)
    if name in ("pn_stepped", "bitreversed"):  # the -40..-54 dBc spurs are under the Doppler bank's floor (docs/methods.md)
        cfg = dataclasses.replace(cfg, waveform=dataclasses.replace(cfg.waveform, max_speed_mps=0.0))
    with Bench.open(cfg) as bench:
        rows = bench.acquire(1).targets_last_frame
    assert len(rows) > 1, (name, rows[["range_m", "power_db"]])
