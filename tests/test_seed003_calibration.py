"""V-f calibration as a tool (US 8,232,914, claims 3 and 12, FIG. 5): `hil calibrate` stores
the curve with its board; sessions reuse it; and calibrating beats a straight line."""
from __future__ import annotations

import json

import numpy as np
import pytest

from benchutil import config_with
from hil.bench import Bench
from hil.cli import main
from hil.errors import ConfigError
from hil.methods import processing_plan
from hil.schedule import compile_schedule
from hil.vf_file import CalibrationWarning
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel


@pytest.fixture(scope="module")
def vf_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("cal") / "vf.json"
    assert main(["calibrate", "--out", str(path)]) == 0
    return path


def test_calibrate_stores_board_firmware_date_points_and_fit(vf_file):
    doc = json.loads(vf_file.read_text())
    assert doc["board"]["serial"] == "MOD-0001" and doc["board"]["firmware"] == "1.0.0"
    assert doc["date_utc"].startswith("20") and len(doc["points"]["codes"]) == 33
    # The mock VCO bows 12 % of its 1 GHz span from the straight line (docs/simulation.md).
    assert doc["fit"]["straight_line_max_dev_hz"] == pytest.approx(120e6, rel=0.01)
    freqs = np.array(doc["points"]["freqs_hz"])
    truth = VcoModel().static_frequency(np.array(doc["points"]["codes"]))
    assert np.max(np.abs(freqs - truth)) < 41e3 * 1.01  # one counter count at 0.1 s gate


def test_a_session_reuses_the_file(vf_file):
    target = {"range_m": 22.0, "velocity_mps": 0.0, "amplitude": 0.1}
    cfg = config_with(calibration={"mode": "file", "file": str(vf_file)}, mock={"realtime": False, "targets": [target]})
    with Bench.open(cfg) as bench:
        assert np.array_equal(bench.vf_table.codes, json.loads(vf_file.read_text())["points"]["codes"])
        result = bench.acquire(1)
    assert len(result.targets_last_frame) == 1 and abs(result.targets_last_frame["range_m"][0] - 22.0) < 0.05


def test_a_file_of_another_board_warns(vf_file, tmp_path):
    doc = json.loads(vf_file.read_text())
    doc["board"]["serial"] = "MOD-9999"
    other = tmp_path / "other.json"
    other.write_text(json.dumps(doc))
    cfg = config_with(calibration={"mode": "file", "file": str(other)}, mock={"realtime": False})
    with pytest.warns(CalibrationWarning, match="MOD-9999"):
        Bench.open(cfg).close()


def test_a_frequency_outside_the_calibrated_span_is_a_config_error(vf_file, tmp_path):
    doc = json.loads(vf_file.read_text())
    for key in ("codes", "freqs_hz"):
        doc["points"][key] = doc["points"][key][4:-4]  # 76.12 .. 76.88 GHz
    narrow = tmp_path / "narrow.json"
    narrow.write_text(json.dumps(doc))
    cfg = config_with(calibration={"mode": "file", "file": str(narrow)}, mock={"realtime": False},
                      waveform={"f_start_hz": 76.7e9})  # + 300 MHz: beyond 76.88 GHz
    with pytest.raises(ConfigError, match="outside the V-f table's tuning range"):
        Bench.open(cfg)
    with pytest.raises(ConfigError, match="calibration.file"):
        Bench.open(config_with(calibration={"mode": "file", "file": str(tmp_path / "missing.json")}))


def _sweep_quality(table: VfTable):
    """Step-linearity error (Hz), -3 dB peak width (bins) and peak sidelobe level (dB) of a
    128 x 2 MHz stepped sweep compiled with ``table`` and played on the nonlinear mock VCO."""
    vco = VcoModel()
    wf = {"kind": "stepped", "f_start_hz": 76.3e9, "step_hz": 2e6, "steps": 128, "sweeps": 1, "settle_ticks": 1}
    sched = compile_schedule(wf, vf_table=table, sample_rate_hz=1e6, gate_delay_s=0.9e-6)
    actual = vco.static_frequency(sched.dac_code[sched.sample_mask].astype(float))
    k = np.arange(actual.size)
    line = np.polyval(np.polyfit(k, actual, 1), k)
    world = RfWorld(targets=[PointTarget(40.0, 0.0, 0.0, 0.3)], array=ArrayGeometry(np.array([0.0])), vco=vco,
                    noise_rms=1e-5, seed=1)
    tables = TickTables(tick_period_s=1e-6, dac_code=sched.dac_code, element=sched.element,
                        sample_mask=sched.sample_mask, gate_delay_s=0.9e-6)
    plan = processing_plan(sched, n_fft=2048)
    plan.process(world.synthesize_frame(tables, 0.0).iq, 0)
    p = plan.last_profile.power / plan.last_profile.power.max()
    b = int(np.argmax(p))
    above = np.flatnonzero(p >= 0.5)
    width = above.size / plan.range_plan.zero_pad
    lobe = 3 * 16  # Hann main lobe: +-2 bins, 16x zero padded, +1 bin margin
    outside = np.ones(p.size, bool)
    outside[(b + np.arange(-lobe, lobe + 1)) % p.size] = False
    return float(np.max(np.abs(actual - line))), width, float(10 * np.log10(p[outside].max()))


def test_the_calibrated_table_beats_a_straight_line_on_the_nonlinear_vco(vf_file):
    straight = VfTable.linear(76.0e9, 77.0e9)
    calibrated = VfTable(*(json.loads(vf_file.read_text())["points"][k] for k in ("codes", "freqs_hz")))
    lin_err_s, width_s, psl_s = _sweep_quality(straight)
    lin_err_c, width_c, psl_c = _sweep_quality(calibrated)
    # measured: straight line 5.13 MHz off a uniform grid of 2 MHz steps, -3 dB width 6.1
    # bins, PSL (beyond +-3 bins) -3.0 dB; calibrated: 22 kHz, 1.44 bins (Hann: 1.44), -39.4 dB
    assert lin_err_c < lin_err_s / 20
    assert width_c < 1.5 < width_s
    assert psl_c < psl_s - 8 and psl_c < -30.0
