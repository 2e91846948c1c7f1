"""The two_phase examples end to end on the mock bench (unpaced): calibrate, upload, acquire,
process; every scene target's range, velocity and true azimuth within tolerance."""
from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from hil.bench import Bench
from hil.cli import main
from hil.config import load_config_text

ROOT = Path(__file__).resolve().parents[1]
KMH = 1 / 3.6


def example(name: str, **mock) -> dict:
    d = tomllib.loads((ROOT / "examples" / name).read_text())
    d["mock"].update({"realtime": False, **mock})
    return d


def check(rows, targets, t_mid, *, range_tol=0.1, v_tol=0.3 * KMH, az_tol=0.3):
    assert rows.size == len(targets), rows
    for t in targets:
        r = t["range_m"] + t["velocity_mps"] * t_mid
        row = rows[np.argmin(np.abs(rows["range_m"] - r))]
        assert row["range_m"] == pytest.approx(r, abs=range_tol), (t, row)
        assert row["velocity_mps"] == pytest.approx(t["velocity_mps"], abs=v_tol), (t, row)
        assert row["azimuth_deg"] == pytest.approx(t["azimuth_deg"], abs=az_tol), (t, row)


def tgt(r, v_kmh, az, amp=0.05):
    return {"range_m": r, "velocity_mps": v_kmh * KMH, "azimuth_deg": az, "amplitude": amp}


# azimuth -20..20 deg, velocities across -40..100 km/h, one to three targets, 5..80 m
SCENES = {
    "one-near-edges": [tgt(5.5, -39.0, -19.5, 0.1)],
    "two-far-fast": [tgt(79.0, 99.0, 19.5), tgt(30.0, 0.0, -10.0, 0.08)],
    "three": [tgt(12.0, 50.0, 8.0), tgt(40.0, -25.0, -15.0, 0.08), tgt(65.0, 75.0, 0.0, 0.1)],
}


@pytest.mark.parametrize("scene", SCENES)
def test_two_phase_example_reports_scene_targets(scene):
    d = example("two_phase.toml", targets=SCENES[scene])
    d["bench"]["frames"] = 2
    with Bench.open(load_config_text(tomli_w.dumps(d), source=f"<two_phase {scene}>")) as bench:
        result = bench.acquire(2)
    assert result.ok and result.invalid_frames == 0
    check(result.targets_last_frame, SCENES[scene], 1.5 * result.frame_duration_s)


def test_hil_acquire_prints_velocity_and_azimuth(tmp_path, capsys):
    cfg = tmp_path / "two_phase.toml"
    cfg.write_text(tomli_w.dumps(example("two_phase.toml")))
    assert main(["acquire", str(cfg), "--frames", "2", "--out", str(tmp_path / "run")]) == 0
    out = capsys.readouterr().out
    table = out[out.index("Targets of the last valid frame"):].splitlines()[2:5]
    got = sorted((float(line.split()[2]), float(line.split()[3])) for line in table)
    want = [(-8.33, -12.0), (8.33, 5.0), (22.22, 15.0)]  # the scene's v (m/s) and azimuth (deg)
    np.testing.assert_allclose(got, want, atol=0.21)


@pytest.mark.parametrize("name, v_tol", [("two_phase.toml", 0.3), ("two_phase_wide.toml", 1.0),
                                         ("two_phase_unequal.toml", 0.3), ("two_phase_virtual.toml", 0.3)])
def test_each_example_reports_its_scene(name, v_tol):
    d = example(name)
    with Bench.open(load_config_text(tomli_w.dumps(d), source=name)) as bench:
        result = bench.acquire(2)
    assert result.ok and result.invalid_frames == 0
    check(result.targets_last_frame, d["mock"]["targets"], 1.5 * result.frame_duration_s, v_tol=v_tol * KMH)


@pytest.mark.parametrize("side", ["tx", "both"])
def test_transmit_side_switching_from_the_config(side):
    """[array] tx_positions_m: the switch selects the TX element (one RX at 0) or a (TX, RX)
    pair (2 TX x 3 RX); the rules check the phase centres x_tx + x_rx."""
    d = example("two_phase.toml")
    spacing = d["array"].pop("spacing_m")
    n = d["array"].pop("n_elements")
    if side == "tx":
        d["array"].update(positions_m=[0.0] * n, tx_positions_m=[i * spacing for i in range(n)])
    else:
        d["array"].update(positions_m=[(m % 3) * spacing for m in range(6)],
                          tx_positions_m=[(m // 3) * 3 * spacing for m in range(6)])
        d["waveform"]["elements"] = list(range(6))
    d["waveform"]["cycles"] = 4
    cfg = load_config_text(tomli_w.dumps(d), source=f"<two_phase {side}>")
    np.testing.assert_allclose(cfg.array.phase_centres_m, np.arange(len(d["array"]["positions_m"])) * spacing)
    with Bench.open(cfg) as bench:
        result = bench.acquire(2)
    assert result.ok and result.invalid_frames == 0
    check(result.targets_last_frame, d["mock"]["targets"], 1.5 * result.frame_duration_s)


def test_transmit_positions_must_match_the_switch_elements():
    from hil.errors import ConfigError

    d = example("two_phase.toml")
    d["array"]["tx_positions_m"] = [0.0, 0.001]
    with pytest.raises(ConfigError, match="array.tx_positions_m has 2 entries"):
        load_config_text(tomli_w.dumps(d))


def test_hil_plot_draws_the_two_phases_spectra(tmp_path, capsys):
    cfg = tmp_path / "two_phase.toml"
    cfg.write_text(tomli_w.dumps(example("two_phase.toml")))
    assert main(["acquire", str(cfg), "--frames", "1", "--out", str(tmp_path)]) == 0
    assert main(["plot", str(tmp_path / "recording.h5")]) == 0
    png = tmp_path / "recording_spectra.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # offline reprocessing (by the recorded kind) gives the online rows, velocity and azimuth too
    from hil.plots import reprocess
    from hil.recording import open_recording

    with open_recording(tmp_path / "recording.h5") as rec:
        again = reprocess(rec, 0).process(np.asarray(rec.iq[0]), 0)
        online = rec.targets_of(0)
        for field in ("range_m", "velocity_mps", "azimuth_deg", "power_db"):
            np.testing.assert_array_equal(again[field], online[field])
