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


# ---------------------------------------------------------------- counter quantisation
def _readings(points: int, gate_s: float):
    """Raw counter readings of the mock bench's modulator at the calibration's codes."""
    from hil.calibration import calibrate_vf

    with Bench.open(config_with()) as bench:
        codes = np.unique(np.round(np.linspace(0, bench.modulator.max_code, points)).astype(np.int64))
        raw = np.array([bench.modulator.read_counter(int(c), gate_s).freq_hz for c in codes])
        table = calibrate_vf(bench.modulator, points=points, gate_time_s=gate_s)
    return codes, raw, table


def test_the_counter_calibration_averages_the_counts_instead_of_interpolating_them():
    # The default calibration (33 points, 0.1 s gate) reads each point to a 4096 / 0.1 s =
    # 41 kHz count. Interpolating those readings exactly put a ~14 kHz RMS error with a kink
    # at every point into the table (its spurs: -40..-52 dBc ghosts next to a strong target,
    # see the next test); the least-squares fit within the counter's resolution is 3x closer
    # and smooth (what is left is mostly an offset and the ends, which make no spurs).
    codes, raw, table = _readings(33, 0.1)
    c = np.arange(0, 65536, 7, dtype=float)
    truth = VcoModel().static_frequency(c)
    err_fit = table.freq_for(c) - truth
    err_raw = VfTable(codes, raw).freq_for(c) - truth
    assert np.sqrt(np.mean(err_fit ** 2)) < 4e3 < 10e3 < np.sqrt(np.mean(err_raw ** 2)), (
        np.sqrt(np.mean(err_fit ** 2)), np.sqrt(np.mean(err_raw ** 2)))


def test_interpolated_counter_readings_leave_ghosts_the_fitted_table_does_not():
    # two_period at 44 and 46 m, 0.3 FS over 3e-4 noise: with the raw readings as the table
    # (calibration mode "table") ghosts ~50 dB down 2-4 m either side were reported and the
    # range was off by 0.05-0.17 m (rate coupling); the counter mode's fitted table: one
    # target within 1 cm.
    codes, raw, _ = _readings(33, 0.1)
    import tomllib
    from pathlib import Path

    import tomli_w
    from hil.config import load_config_text

    base = tomllib.loads((Path(__file__).resolve().parents[1] / "examples" / "two_period.toml").read_text())
    found = {}
    for mode in ("table", "counter"):
        for r in (44.0, 46.0):
            d = dict(base)
            d["mock"] = dict(base["mock"], realtime=False, noise_rms=3e-4,
                             targets=[{"range_m": r, "velocity_mps": 0.0, "amplitude": 0.3}])
            d["calibration"] = ({"mode": "table", "codes": codes.tolist(), "freqs_hz": raw.tolist()}
                                if mode == "table" else {"mode": "counter"})
            with Bench.open(load_config_text(tomli_w.dumps(d), source=f"<two_period {mode}>")) as bench:
                rows = bench.acquire(1).targets_last_frame
            found[mode, r] = rows["range_m"]
    assert all(found["counter", r].size == 1 and abs(found["counter", r][0] - r) < 0.01 for r in (44.0, 46.0)), found
    assert any(found["table", r].size > 1 or abs(found["table", r][0] - r) > 0.03 for r in (44.0, 46.0)), found
