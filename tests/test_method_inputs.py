"""Every method's processing refuses I/Q it cannot trust: real-valued samples (which would be
taken as I with Q = 0, mirroring every target 6 dB down) and frames of the wrong shape."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.config import load_config
from hil.errors import InputError
from hil.methods import METHODS, processing_plan
from hil.schedule import compile_schedule
from hil.vf_table import VfTable

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.toml"))


def _plan(path: Path):
    cfg = load_config(path)
    vco = cfg.mock.vco
    schedule = compile_schedule(cfg.waveform, vf_table=VfTable.linear(vco["f_min_hz"], vco["f_max_hz"]),
                                sample_rate_hz=cfg.timing.sample_rate_hz, gate_delay_s=cfg.timing.gate_delay_s)
    return processing_plan(schedule, **cfg.processing.plan_options()), schedule.n_samples


def test_the_examples_cover_every_method():
    kinds = {load_config(p).waveform.kind for p in EXAMPLES}
    assert set(METHODS) <= kinds, sorted(set(METHODS) - kinds)


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_real_or_misshaped_iq_is_an_input_error(path):
    plan, n = _plan(path)
    with pytest.raises(InputError, match="frame 3"):
        plan.process(np.ones(n, dtype=np.float32), 3)  # real: Q would be taken as 0
    with pytest.raises(InputError, match=str(n)):
        plan.process(np.ones(n - 1, dtype=np.complex64), 3)
    plan.process(np.zeros(n, dtype=np.complex64), 3)  # the right dtype and shape is processed
