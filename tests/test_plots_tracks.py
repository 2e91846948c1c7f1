"""Pictures of a method that measures azimuth: the range-azimuth map, and targets over time
coloured by track ID from the project's one tracker."""
from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from hil.bench import Bench
from hil.config import load_config_text
from hil.plots import fig_range_azimuth, figures, track_ids
from hil.recording import open_recording

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(autouse=True)
def close_figures():
    yield
    import matplotlib.pyplot as plt

    plt.close("all")  # figures() opens every figure of a recording


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    d = tomllib.loads((EXAMPLES / "two_phase.toml").read_text())
    d["mock"].update(realtime=False, process="inline")
    path = tmp_path_factory.mktemp("tracks") / "r.h5"
    with Bench.open(load_config_text(tomli_w.dumps(d), source="two_phase.toml")) as bench:
        assert bench.acquire(6, out_path=path).ok
    return path


def test_range_azimuth_map_draws_each_target_at_r_sin_az_and_r_cos_az(recording):
    with open_recording(recording) as rec:
        assert "range_azimuth" in figures(rec, 5)
        fig = fig_range_azimuth(rec, 5)
        rows = rec.targets_of(5)
    ax = fig.axes[0]
    assert ax.get_xlabel().startswith("lateral y (m") and ax.get_ylabel() == "longitudinal x (m)"
    assert ax.get_xlim()[0] > ax.get_xlim()[1]  # + left is drawn on the left
    drawn = ax.collections[1].get_offsets()  # the frame's targets
    az = np.radians(rows["azimuth_deg"])
    np.testing.assert_allclose(np.asarray(drawn), np.c_[rows["range_m"] * np.sin(az), rows["range_m"] * np.cos(az)])
    assert "frame 5" in ax.get_title()


def test_a_method_without_azimuth_has_no_range_azimuth_map(tmp_path):
    from benchutil import config_with

    with Bench.open(config_with(waveform={"chirps": 8})) as bench:
        bench.acquire(1, out_path=tmp_path / "f.h5")
    with open_recording(tmp_path / "f.h5") as rec:
        assert fig_range_azimuth(rec, 0) is None and "range_azimuth" not in figures(rec, 0)


def test_each_scene_target_keeps_one_track_id(recording):
    with open_recording(recording) as rec:
        from hil.config import load_config_text as load

        truth = load(rec.config_toml).mock.targets
        rows, ids = rec.targets, track_ids(rec)
    # Which scene target each row is, by its azimuth (the scene's are far apart).
    who = np.argmin(np.abs(rows["azimuth_deg"][:, None] - np.array([t.azimuth_deg for t in truth])[None, :]), axis=1)
    for k in range(len(truth)):
        assert len(set(ids[who == k])) == 1, (k, ids[who == k])
    assert len(set(ids)) == len(truth) and (ids >= 0).all()
