"""Bench configuration: the shipped configs, the resolved TOML round trip, and validation errors."""

from __future__ import annotations

import dataclasses
import inspect
import re
from pathlib import Path

import numpy as np
import pytest

from hil.config import (
    DEFAULT_LINK_KINDS,
    VCO_DEFAULTS,
    BenchConfig,
    CalibrationSection,
    MockTarget,
    ProcessingSection,
    TimingSection,
    default_config_path,
    load_config,
    load_config_text,
)
from hil.constants import C
from hil.errors import ConfigError
from hil.schedule import SteppedSweep

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = [ROOT / "examples" / "fmcw.toml", ROOT / "examples" / "stepped.toml"]
TWO_PHASE_EXAMPLES = sorted((ROOT / "examples").glob("two_phase*.toml"))
SHIPPED = [None, *EXAMPLES, *TWO_PHASE_EXAMPLES]

WAVEFORM = """
[waveform]
kind = "fmcw_sawtooth"
f_start_hz = 76.2e9
bandwidth_hz = 300e6
samples_per_chirp = 64
chirps = 2
"""

HARDWARE_LINKS = """
[bench]
mode = "hardware"
[links]
modulator = "serial:///dev/ttyACM0?baud=921600"
switch = "can://socketcan/can0?tx=0x610&rx=0x611"
adc = "usb://1209:4d03?serial=SN1"
"""


def load(text: str, source: str = "bad.toml") -> BenchConfig:
    return load_config_text(text, source=source)


def error_of(text: str, source: str = "bad.toml") -> str:
    with pytest.raises(ConfigError) as info:
        load(text, source)
    assert isinstance(info.value, ValueError)
    return str(info.value)


# -- the shipped configs ------------------------------------------------------------------

def test_builtin_default_is_the_documented_mock_bench():
    """The seed's two-phase switched-array radar (US 7,928,897 B2) on the mock bench."""
    cfg = load_config()
    assert cfg.source == "<built-in default>"
    assert cfg.bench.mode == "mock" and cfg.bench.frames == 20
    assert dict(cfg.links.as_dict()) == {"modulator": "serial", "switch": "can", "adc": "usb"}
    assert cfg.timing.sample_rate_hz == 1e6 and cfg.timing.gate_delay_s == pytest.approx(0.6e-6, rel=1e-12)
    # 5 elements at d = 1.46 lambda at 76.5 GHz, from 0 to the left
    lam = C / 76.5e9
    np.testing.assert_allclose(cfg.array.positions_m, 1.46 * lam * np.arange(5), rtol=1e-6, atol=0)
    wf = cfg.waveform
    assert wf.kind == "two_phase" and wf.wavelength_m == pytest.approx(lam, rel=1e-12)
    assert (wf.interval_ticks, wf.delta_ticks) == (1000, 50)  # T1 = 1 ms, T2 = 1.05 ms at 1 MHz
    assert wf.element_spacing_m == pytest.approx(1.46 * lam, rel=1e-6) and wf.elements == (0, 1, 2, 3, 4)
    assert (wf.azimuth_min_deg, wf.azimuth_max_deg) == (-20.0, 20.0)
    assert (wf.v_min_mps * 3.6, wf.v_max_mps * 3.6) == (pytest.approx(-40.0), pytest.approx(100.0))
    assert cfg.calibration.mode == "counter"
    assert cfg.mock.noise_rms == 0.001
    assert [(t.range_m, t.azimuth_deg) for t in cfg.mock.targets] == [(20.0, 5.0), (45.0, -12.0), (70.0, 15.0)]


def test_default_config_path_is_package_data_and_loads_the_same():
    path = default_config_path()
    assert path.is_file() and path.name == "default.toml"
    assert load_config(str(path)) == load_config()


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_examples_load_and_name_their_source(path):
    cfg = load_config(path)
    assert cfg.source == str(path)
    assert cfg.bench.mode == "mock" and cfg.mock.targets


def test_stepped_example_targets_lie_inside_the_unambiguous_range():
    cfg = load_config(ROOT / "examples" / "stepped.toml")
    wf = cfg.waveform
    assert isinstance(wf, SteppedSweep) and (wf.steps, wf.step_hz) == (128, 2e6)
    unambiguous_m = C / (2 * abs(wf.step_hz))
    assert all(0 < t.range_m < unambiguous_m for t in cfg.mock.targets)
    # the gate samples after the mock VCO's ringing has decayed below 1e-3 of the step
    tau_s = 1 / (cfg.mock.vco["damping"] * 2 * np.pi * cfg.mock.vco["natural_freq_hz"])
    settle_s = wf.settle_ticks * cfg.timing.tick_period_s + cfg.timing.gate_delay_s
    assert np.exp(-settle_s / tau_s) < 1e-3


def _docs_toml_blocks() -> list[str]:
    text = (ROOT / "docs" / "configuration.md").read_text(encoding="utf-8")
    return re.findall(r"```toml\n(.*?)```", text, flags=re.S)


def test_docs_examples_load_and_the_full_one_is_examples_fmcw():
    blocks = _docs_toml_blocks()
    assert len(blocks) == 3  # two minimal, one full
    configs = [load(b, "docs/configuration.md") for b in blocks]
    assert configs[1].bench.mode == "hardware"
    assert configs[2] == load_config(ROOT / "examples" / "fmcw.toml")


def test_mock_defaults_match_the_mock_models():
    from mocks.rf import PointTarget, VcoModel

    vco = inspect.signature(VcoModel).parameters
    assert {k: vco[k].default for k in VCO_DEFAULTS} == dict(VCO_DEFAULTS)
    point = {f.name: f.default for f in dataclasses.fields(PointTarget)}
    assert {f.name: f.default for f in dataclasses.fields(MockTarget)} == point
    assert dict(DEFAULT_LINK_KINDS) == {"modulator": "serial", "switch": "can", "adc": "usb"}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: "default" if p is None else p.name)
def test_shipped_configs_find_their_targets_through_the_mock_world(path):
    """Schedule, simulated world and processing built from the config report every target."""
    from hil.methods import processing_plan
    from hil.processing import ProcessingPlan
    from hil.schedule import compile_schedule
    from hil.vf_table import VfTable
    from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

    cfg = load_config(path)
    vco = VcoModel(ideal=cfg.mock.ideal_vco, **cfg.mock.vco)
    codes = np.linspace(0, vco.max_code, 257).round().astype(int)
    vf = VfTable(codes, vco.static_frequency(codes))  # what a counter calibration measures
    sched = compile_schedule(cfg.waveform, vf_table=vf, sample_rate_hz=cfg.timing.sample_rate_hz,
                             gate_delay_s=cfg.timing.gate_delay_s)
    world = RfWorld(targets=[PointTarget(**dataclasses.asdict(t)) for t in cfg.mock.targets],
                    array=ArrayGeometry(cfg.array.positions_m), vco=vco, noise_rms=cfg.mock.noise_rms,
                    adc_bits=cfg.mock.adc_bits, seed=cfg.mock.seed)
    frame = world.synthesize_frame(TickTables(sched.tick_period_s, sched.dac_code, sched.element,
                                              sched.sample_mask, sched.gate_delay_s), 0.0)
    if cfg.waveform.kind == "two_phase":  # velocity and true azimuth too (US 7,928,897 B2)
        found = processing_plan(sched, **cfg.processing.plan_options()).process(frame.iq, 0)
        assert found.size == len(cfg.mock.targets)
        t_mid = sched.t_s.mean()  # the up and down beats' mean: no range-Doppler coupling
        for tgt in cfg.mock.targets:
            row = found[np.argmin(np.abs(found["range_m"] - tgt.range_m))]
            assert row["range_m"] == pytest.approx(tgt.range_m + tgt.velocity_mps * t_mid, abs=0.1)
            assert row["velocity_mps"] == pytest.approx(tgt.velocity_mps, abs=0.1)
            assert row["azimuth_deg"] == pytest.approx(tgt.azimuth_deg, abs=0.3)
            assert row["power_db"] == pytest.approx(20 * np.log10(tgt.amplitude), abs=1.0)
        return
    plan = ProcessingPlan(sched, **cfg.processing.plan_options())
    found = plan.process(frame.iq, 0)
    assert found.size == len(cfg.mock.targets)
    # Closed form: range at mid-frame plus the range-Doppler coupling of a frequency ramp,
    # f_d / (df / T) * c / 2 = v f_c T / df, with df the frequency step per sample.
    step_hz = plan.range_plan.step_hz
    bin_m = C / (2 * plan.range_plan.samples_per_chirp * step_hz)  # unpadded range bin
    t_mid = sched.t_s.mean()
    f_c = sched.freq_hz.mean()
    for row, tgt in zip(found, cfg.mock.targets):
        expected = tgt.range_m + tgt.velocity_mps * (t_mid + f_c * sched.tick_period_s / step_hz)
        assert abs(row["range_m"] - expected) < 0.25 * bin_m
        assert row["power_db"] == pytest.approx(20 * np.log10(tgt.amplitude), abs=1.0)


# -- resolved config ----------------------------------------------------------------------

FULL = HARDWARE_LINKS + WAVEFORM.replace("chirps = 2", "chirps = 4\nelements = [0, 1]") + """
[timing]
sample_rate_hz = 2000000
gate_delay_s = 1e-7
[array]
spacing_m = 0.002
n_elements = 2
[calibration]
mode = "table"
codes = [0, 30000, 65535]
freqs_hz = [76.0e9, 76.4e9, 77.0e9]
[processing]
n_fft = 128
max_range_m = 50.0
max_targets = 3
[mock.vco]
damping = 0.3
"""


@pytest.mark.parametrize("text", [None, *EXAMPLES, WAVEFORM, FULL],
                         ids=["default", "fmcw", "stepped", "minimal", "all-optional-keys"])
def test_to_toml_round_trip_equals(text):
    cfg = load_config(text) if text is None or isinstance(text, Path) else load(text, "cfg.toml")
    again = load_config_text(cfg.to_toml())
    assert again == cfg
    body = cfg.to_toml().split("\n", 1)[1]  # the first line names the source
    assert again.to_toml().split("\n", 1)[1] == body


def test_to_toml_fills_in_every_default():
    cfg = load(WAVEFORM)
    resolved = load_config_text(cfg.to_toml()).to_dict()
    assert resolved["timing"] == {"sample_rate_hz": 1e6, "gate_delay_s": 0.6e-6, "block_samples": 1024}
    assert resolved["waveform"]["flyback_ticks"] == 4 and resolved["waveform"]["elements"] == [0]
    assert resolved["links"] == {"modulator": "serial", "switch": "can", "adc": "usb"}
    assert resolved["mock"]["vco"] == dict(VCO_DEFAULTS) and resolved["mock"]["targets"] == []
    assert cfg.timing == TimingSection() and cfg.calibration == CalibrationSection()
    assert cfg.processing == ProcessingSection()
    assert cfg.waveform_table == {"kind": "fmcw_sawtooth", "f_start_hz": 76.2e9, "bandwidth_hz": 300e6,
                                  "samples_per_chirp": 64, "chirps": 2}


def test_equality_sees_a_changed_value():
    assert load(WAVEFORM) != load(WAVEFORM.replace("chirps = 2", "chirps = 3"))
    assert load(WAVEFORM + "[mock]\nseed = 2\n") != load(WAVEFORM)


def test_integers_are_accepted_for_floats_and_become_floats():
    cfg = load(WAVEFORM.replace("76.2e9", "76200000000") + "[timing]\nsample_rate_hz = 1000000\n")
    assert type(cfg.timing.sample_rate_hz) is float and type(cfg.waveform.f_start_hz) is float


def test_spacing_form_gives_equally_spaced_positions():
    cfg = load(WAVEFORM + "[array]\nspacing_m = 0.0025\nn_elements = 3\n")
    np.testing.assert_array_equal(cfg.array.positions_m, [0.0, 0.0025, 0.005])
    assert cfg.array.n_elements == 3 and not cfg.array.positions_m.flags.writeable


def test_static_vf_table_follows_the_calibration_mode():
    table = load(FULL).calibration.static_vf_table()
    assert table is not None and table.f_min_hz == 76.0e9 and table.f_max_hz == 77.0e9
    linear = load(WAVEFORM + '[calibration]\nmode = "linear"\n').calibration.static_vf_table()
    assert linear is not None and float(linear.freq_for(65535)) == 77.0e9 and float(linear.freq_for(0)) == 76.0e9
    assert load(WAVEFORM).calibration.static_vf_table() is None


# -- errors -------------------------------------------------------------------------------

ERRORS = [
    # syntax, sections, keys
    ("[timing\n" + WAVEFORM, "TOML syntax error"),
    ("[timming]\n" + WAVEFORM, "[timming]: unknown section (did you mean timing?)"),
    ("frames = 3\n" + WAVEFORM, "did you mean bench.frames?"),
    ("[timing]\ngate_delay = 1e-7\n" + WAVEFORM, "timing.gate_delay: unknown key (did you mean timing.gate_delay_s?)"),
    (WAVEFORM + "bandwith_hz = 1e6\n", "waveform.bandwith_hz: unknown key (did you mean waveform.bandwidth_hz?)"),
    ("[[mock.targets]]\nrange_m = 5.0\nazimut_deg = 3.0\n" + WAVEFORM, "did you mean mock.targets[0].azimuth_deg?"),
    ("[mock.vco]\ndampng = 0.4\n" + WAVEFORM, "did you mean mock.vco.damping?"),
    ("[bench]\n", "[waveform] is missing"),
    ("timing = 3\n" + WAVEFORM, "timing = 3 must be a table"),
    # types
    ("[timing]\nsample_rate_hz = true\n" + WAVEFORM, "timing.sample_rate_hz = true must be a number"),
    ("[timing]\nsample_rate_hz = \"1e6\"\n" + WAVEFORM, "timing.sample_rate_hz = '1e6' must be a number"),
    ("[timing]\nsample_rate_hz = nan\n" + WAVEFORM, "timing.sample_rate_hz = nan must be finite"),
    ("[timing]\nblock_samples = 1024.0\n" + WAVEFORM, "timing.block_samples = 1024.0 must be an integer"),
    ("[bench]\nframes = true\n" + WAVEFORM, "bench.frames = true must be an integer"),
    ("[mock]\nideal_vco = 1\n" + WAVEFORM, "mock.ideal_vco = 1 must be true or false"),
    ("[array]\npositions_m = [0.0, \"x\"]\n" + WAVEFORM, "array.positions_m[1] = 'x' must be a number"),
    ("[array]\npositions_m = 0.0\n" + WAVEFORM, "array.positions_m = 0.0 must be an array"),
    (WAVEFORM.replace("76.2e9", "true"), "waveform.f_start_hz"),
    # ranges
    ("[bench]\nmode = \"mok\"\n" + WAVEFORM,
     "bench.mode = 'mok' must be one of 'mock', 'hardware' (did you mean mock?)"),
    ("[bench]\nframes = 0\n" + WAVEFORM, "bench.frames = 0 must be >= 1"),
    ("[bench]\nframe_interval_s = -1.0\n" + WAVEFORM, "bench.frame_interval_s = -1.0 must be >= 0 s"),
    ("[timing]\nsample_rate_hz = 0\n" + WAVEFORM, "timing.sample_rate_hz = 0 must be > 0 Hz"),
    ("[timing]\ngate_delay_s = 2e-6\n" + WAVEFORM, "timing.gate_delay_s = 2e-06 must be < 1/sample_rate_hz = 1e-06 s"),
    ("[timing]\ngate_delay_s = 1e-6\n" + WAVEFORM, "timing.gate_delay_s = 1e-06 must be < 1/sample_rate_hz"),
    ("[timing]\ngate_delay_s = -1e-9\n" + WAVEFORM, "timing.gate_delay_s = -1e-09 must be >= 0 s"),
    ("[timing]\nblock_samples = 0\n" + WAVEFORM, "timing.block_samples = 0 must be >= 1"),
    ("[links]\nadc = \"pcie\"\n" + WAVEFORM, "links.adc = 'pcie' must be one of 'serial', 'usb', 'can'"),
    ("[links]\nadc = \"usb://1209:4d03\"\n" + WAVEFORM, "links.adc = 'usb://1209:4d03' is a link URL, but bench.mode"),
    ("[array]\npositions_m = []\n" + WAVEFORM, "array.positions_m = [] must hold at least 1 value"),
    ("[array]\npositions_m = [0.0, 0.002, 0.0]\n" + WAVEFORM, "array.positions_m[2] = 0.0 m repeats"),
    ("[array]\npositions_m = [0.0]\nspacing_m = 0.002\n" + WAVEFORM, "array.positions_m and array.spacing_m"),
    ("[array]\nspacing_m = 0.002\n" + WAVEFORM, "array.n_elements is missing"),
    ("[array]\nspacing_m = 0.0\nn_elements = 2\n" + WAVEFORM, "array.spacing_m = 0.0 must be > 0 m"),
    (WAVEFORM + "elements = [0, 1]\n", "waveform.elements = [0, 1] (fmcw_sawtooth) selects element 1, but the "
                                       "array has 1 element"),
    (WAVEFORM.replace("samples_per_chirp = 64", "samples_per_chirp = 1"), "waveform.samples_per_chirp = 1"),
    (WAVEFORM.replace("fmcw_sawtooth", "fmcw"), "waveform.kind = 'fmcw'"),
    (WAVEFORM.replace("chirps = 2\n", ""), "waveform.chirps is missing"),
    ("[calibration]\nmode = \"lookup\"\n" + WAVEFORM, "calibration.mode = 'lookup' must be one of"),
    ("[calibration]\npoints = 1\n" + WAVEFORM, "calibration.points = 1 must be >= 2"),
    ("[calibration]\ngate_time_s = 0\n" + WAVEFORM, "calibration.gate_time_s = 0 must be > 0 s"),
    ("[calibration]\nf_max_hz = 75e9\n" + WAVEFORM, "calibration.f_max_hz = 75000000000.0 must be > 76000000000 Hz"),
    ("[calibration]\nmode = \"table\"\n" + WAVEFORM, "calibration.codes and calibration.freqs_hz missing"),
    ("[calibration]\nmode = \"table\"\ncodes = [0, 40000, 30000]\nfreqs_hz = [76e9, 76.5e9, 77e9]\n" + WAVEFORM,
     "calibration.codes[2] = 30000 is not above calibration.codes[1] = 40000"),
    ("[calibration]\nmode = \"table\"\ncodes = [0, 30000, 65535]\nfreqs_hz = [76e9, 76.5e9, 76.5e9]\n" + WAVEFORM,
     "calibration.freqs_hz[2] = 76500000000.0 Hz is not above calibration.freqs_hz[1]"),
    ("[calibration]\ncodes = [0, 65535]\nfreqs_hz = [76e9, 76.5e9, 77e9]\n" + WAVEFORM,
     "calibration.codes has 2 values but calibration.freqs_hz has 3"),
    ("[calibration]\ncodes = [0, 70000]\nfreqs_hz = [76e9, 77e9]\n" + WAVEFORM,
     "calibration.codes[1] = 70000 must be >= 0 and <= 65535"),
    ("[calibration]\nmode = \"linear\"\nf_max_hz = 76.3e9\n" + WAVEFORM,
     "outside the span 76.000000 GHz .. 76.300000 GHz of calibration.f_min_hz .. f_max_hz"),
    ("[mock.vco]\nf_max_hz = 76.3e9\n" + WAVEFORM, "of mock.vco.f_min_hz .. f_max_hz"),
    ("[bench]\nframe_interval_s = 1e-5\n" + WAVEFORM, "bench.frame_interval_s = 1e-05 s is shorter than one frame"),
    ("[processing]\nwindow = \"bogus\"\n" + WAVEFORM, "processing.window = 'bogus' is not a scipy.signal window"),
    ("[processing]\npfa = 1.0\n" + WAVEFORM, "processing.pfa = 1.0 must be > 0 and < 1"),
    ("[processing]\nn_fft = 32\n" + WAVEFORM, "processing.n_fft = 32 must be >= the 64 samples per chirp"),
    ("[processing]\ntrain_cells = 20\n" + WAVEFORM, "processing.train_cells = 20 with guard_cells = 2"),
    ("[processing]\nmin_range_m = 10.0\nmax_range_m = 5.0\n" + WAVEFORM, "processing.max_range_m = 5.0 must be > 10 m"),
    ("[processing]\nmax_targets = 0\n" + WAVEFORM, "processing.max_targets = 0 must be >= 1"),
    ("[recording]\ncompression = \"zip\"\n" + WAVEFORM, "recording.compression = 'zip' must be one of"),
    ("[recording]\nout_dir = \"\"\n" + WAVEFORM, "recording.out_dir = '' must not be empty"),
    ("[mock]\nseed = -1\n" + WAVEFORM, "mock.seed = -1 must be >= 0"),
    ("[mock]\nnoise_rms = -0.1\n" + WAVEFORM, "mock.noise_rms = -0.1 must be >= 0"),
    ("[mock]\nadc_bits = 3\n" + WAVEFORM, "mock.adc_bits = 3 must be >= 4 and <= 16"),
    ("[mock]\nadc_bits = 17\n" + WAVEFORM, "mock.adc_bits = 17 must be >= 4 and <= 16"),
    ("[mock]\nif_filter_order = 13\n" + WAVEFORM, "mock.if_filter_order = 13 must be >= 0 and <= 12"),
    ("[mock]\nif_filter_order = 4\n" + WAVEFORM,
     "mock.if_cutoff_hz is missing: required when mock.if_filter_order = 4 (> 0)"),
    ("[mock]\nif_filter_order = 4\nif_cutoff_hz = 0.0\n" + WAVEFORM, "mock.if_cutoff_hz = 0.0 must be > 0"),
    ("[mock.vco]\nnonlinearity = 0.25\n" + WAVEFORM, "mock.vco.nonlinearity = 0.25 must be >= 0 and < 0.25"),
    ("[mock.vco]\ndamping = 1.0\n" + WAVEFORM, "mock.vco.damping = 1.0 must be > 0 and < 1"),
    ("[[mock.targets]]\nvelocity_mps = 1.0\n" + WAVEFORM, "mock.targets[0].range_m is missing"),
    ("[[mock.targets]]\nrange_m = 0.0\n" + WAVEFORM, "mock.targets[0].range_m = 0.0 must be > 0 m"),
    ("[[mock.targets]]\nrange_m = 5.0\n[[mock.targets]]\nrange_m = 9.0\namplitude = -0.1\n" + WAVEFORM,
     "mock.targets[1].amplitude = -0.1 must be >= 0"),
    ("[[mock.targets]]\nrange_m = 5.0\nazimuth_deg = 90.0\n" + WAVEFORM,
     "mock.targets[0].azimuth_deg = 90.0 must be > -90 deg and < 90 deg"),
]


@pytest.mark.parametrize("text, expected", ERRORS, ids=[e[1][:48] for e in ERRORS])
def test_errors_name_the_dotted_key_and_the_source(text, expected):
    message = error_of(text, source="configs/bad.toml")
    assert expected in message
    assert message.endswith("(in configs/bad.toml)")


def test_syntax_error_reports_line_and_column():
    message = error_of("[bench]\nframes = 20\nmode = mock\n")
    assert "line 3, column 8" in message and "(in bad.toml)" in message


def test_missing_file_names_the_file(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match=re.escape(str(missing))):
        load_config(missing)


# -- hardware mode: link URLs -------------------------------------------------------------

def test_hardware_mode_takes_the_three_link_urls():
    cfg = load(HARDWARE_LINKS + WAVEFORM)
    assert cfg.bench.mode == "hardware"
    assert cfg.links.switch == "can://socketcan/can0?tx=0x610&rx=0x611"


@pytest.mark.parametrize("url, expected", [
    ("/dev/ttyACM0", "links.modulator = '/dev/ttyACM0' is not a link URL"),
    ("http://host/x", "links.modulator = 'http://host/x' has scheme 'http'; expected one of serial, usb, can, socket"),
    ("serial://", "links.modulator = 'serial://' names no device"),
    ("serial", "links.modulator = 'serial' is not a link URL"),
])
def test_hardware_mode_rejects_bad_link_urls(url, expected):
    text = HARDWARE_LINKS.replace("serial:///dev/ttyACM0?baud=921600", url) + WAVEFORM
    message = error_of(text)
    assert expected in message and message.endswith("(in bad.toml)")


def test_hardware_mode_requires_every_link():
    text = HARDWARE_LINKS.replace('adc = "usb://1209:4d03?serial=SN1"\n', "") + WAVEFORM
    assert "links.adc is missing: hardware mode needs the adc board's link URL" in error_of(text)


def test_fault_keys_and_defaults_match_the_mock_injector():
    # hil.config.faults mirrors mocks.phy.link_faults.LinkFaults (hil may not import mocks).
    from hil.config.faults import BoardFaults
    from mocks.phy.link_faults import LinkFaults

    ours = {f.name: f.default for f in dataclasses.fields(BoardFaults)}
    theirs = {f.name: f.default for f in dataclasses.fields(LinkFaults) if f.name != "seed"}
    assert ours == theirs
