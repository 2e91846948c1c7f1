"""Plots a bench engineer opens: every panel labelled with units, titles naming config and frame."""
from __future__ import annotations

import re

import numpy as np
import pytest

from benchutil import FMCW_BENCH

from hil.cli import main
from hil.plots import calibration_residuals, figures
from hil.recording import RecordingWriter, open_recording

PNG = b"\x89PNG\r\n\x1a\n"
UNIT = re.compile(r"\((m|s|dBFS|GHz|MHz|kHz|us|full scale|m/s, \+ receding|deg, \+ left)\)")


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("plots")
    assert main(["acquire", str(FMCW_BENCH), "--frames", "3", "--out", str(out), "--plot", "--set", "mock.realtime=false", "--set", "mock.process=inline",
                 "--set", "waveform.chirps=16"]) == 0
    return out / "recording.h5"


def test_acquire_plot_writes_the_pngs_at_the_end_of_the_run(recording, capsys):
    names = sorted(p.name for p in recording.parent.glob("*.png"))
    assert names == ["recording_calibration.png", "recording_iq.png", "recording_range_profile.png",
                     "recording_targets.png"]
    assert all(p.read_bytes()[:8] == PNG for p in recording.parent.glob("*.png"))


def _labelled(fig) -> None:
    for ax in fig.axes:
        if ax.get_label() == "<colorbar>":
            assert UNIT.search(ax.get_ylabel()), ax.get_ylabel()
            continue
        assert UNIT.search(ax.get_ylabel()), f"y axis without unit: {ax.get_ylabel()!r}"
    bottoms = [ax for ax in fig.axes if ax.get_xlabel()]
    assert bottoms and all(UNIT.search(ax.get_xlabel()) or ax.get_xlabel() == "DAC code" for ax in bottoms)


def test_every_figure_has_units_and_a_title_naming_config_and_frame(recording):
    with open_recording(recording) as rec:
        figs = figures(rec, 1)
        assert sorted(figs) == ["calibration", "iq", "range_profile", "targets"]
        for name, fig in figs.items():
            _labelled(fig)
            title = fig.axes[0].get_title()
            assert title.startswith("fmcw_bench.toml (recording.h5)"), title
            if name in ("range_profile", "iq"):
                assert title.endswith("frame 1"), title
        # fmcw_sawtooth measures range and velocity, not azimuth: no panel of NaN values
        labels = [ax.get_ylabel() for ax in figs["targets"].axes]
        assert labels[:2] == ["range (m)", "radial velocity (m/s, + receding)"], labels
        assert not any("azimuth" in label for label in labels), labels


def test_targets_plot_adds_velocity_and_azimuth_when_measured(recording, tmp_path):
    # The same session re-recorded with velocities and azimuths, as a method that measures them writes.
    path = tmp_path / "with_velocity.h5"
    with open_recording(recording) as rec:
        s = rec.schedule
        with RecordingWriter(path, config_toml=rec.config_toml, provenance=rec.provenance, hello=rec.hello,
                             schedule_labels=s.labels, schedule_ticks=s.ticks, schedule_attrs=s.attrs,
                             positions_m=rec.positions_m, n_samples=rec.n_samples,
                             calibration=rec.calibration) as writer:
            for k in range(rec.n_frames):
                t = rec.targets_of(k).copy()
                t["velocity_mps"] = np.linspace(-5, 0, t.size)
                t["azimuth_deg"] = np.linspace(0, 10, t.size)
                writer.write_frame(t0_s=float(rec.t0_s[k]), iq=np.asarray(rec.iq[k]), valid=True, status=0,
                                   dropped_samples=0, targets=t)
    with open_recording(path) as rec:
        fig = figures(rec, 0)["targets"]
        labels = [ax.get_ylabel() for ax in fig.axes if ax.get_label() != "<colorbar>"]
        assert labels == ["range (m)", "radial velocity (m/s, + receding)", "azimuth (deg, + left)"]
        _labelled(fig)


def test_calibration_residuals_leave_one_out_against_a_line():
    codes = np.arange(0, 65536, 4096)
    codes[-1] = 65535
    freqs = 76e9 + codes * (1e9 / 65535)
    assert np.nanmax(np.abs(calibration_residuals(codes, freqs))) < 1e-3  # PCHIP reproduces a line
    bumped = freqs.copy()
    bumped[7] += 50e3
    res = calibration_residuals(codes, bumped)
    # without point 7 the table is the line again: its residual is minus the bump
    assert res[7] == pytest.approx(-50e3, abs=1e-3)
    assert np.isnan(res[0]) and np.isnan(res[-1])
