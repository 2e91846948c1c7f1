"""A board unplugged mid-run comes back: the session reconnects, uploads its tables again
and completes the run, with the outage in the recording's events."""
from __future__ import annotations

import numpy as np
import pytest

from benchutil import config_with
from hil.bench import Bench
from hil.recording import open_recording

TARGET = {"range_m": 12.0, "velocity_mps": 0.0, "azimuth_deg": 0.0, "amplitude": 0.2}


@pytest.mark.parametrize("adc_link", ["usb", "serial", "can", "tcp"])
def test_an_adc_unplugged_and_replugged_mid_run_completes_the_run(tmp_path, adc_link):
    cfg = config_with(
        links={"adc": adc_link}, waveform={"chirps": 8}, bench={"stall_timeout_s": 0.3, "reconnect_s": 10.0},
        mock={"targets": [TARGET], "faults": {"adc": {"unplug_after_frames": 4, "replug_after_s": 0.4}}},
    )
    with Bench.open(cfg) as bench:
        result = bench.acquire(12, out_path=tmp_path / "r.h5")
        unplugs = bench.mock.unplugs["adc"]
    assert result.ok, result.error
    assert unplugs == 1 and result.reconnects == 1
    assert result.frames == 12
    with open_recording(tmp_path / "r.h5") as rec:
        assert rec.n_frames == 12 and rec.closed_cleanly
        kinds = [(e["board"].decode(), e["kind"].decode()) for e in rec.events]
        assert ("adc", "link_lost") in kinds and ("adc", "reconnected") in kinds, kinds
        # Never a target from damaged data: every frame with targets is a valid frame,
        # and every valid frame after the outage sees the target again.
        with_targets = np.unique(rec.targets["frame"])
        assert rec.valid[with_targets].all()
        for k in np.flatnonzero(rec.valid):
            rows = rec.targets_of(int(k))
            assert np.min(np.abs(rows["range_m"] - TARGET["range_m"])) < 0.5, (k, rows)
        assert rec.valid[-4:].all()  # the resumed part of the run is intact


def test_hil_acquire_completes_a_run_across_an_unplug_and_reports_the_outage(tmp_path, capsys):
    from benchutil import FMCW_BENCH
    from hil.cli import main

    out = tmp_path / "run"
    assert main(["acquire", str(FMCW_BENCH), "--frames", "10", "--out", str(out), "--set", "mock.realtime=false", "--set", "mock.process=inline",
                 "--set", "waveform.chirps=8", "--set", "bench.stall_timeout_s=0.3",
                 "--set", "mock.faults.adc.unplug_after_frames=4", "--set", "mock.faults.adc.replug_after_s=0.3"]) == 0
    printed = capsys.readouterr().out
    assert "reconnects      1" in printed and "adc link_lost x1" in printed and "adc reconnected x1" in printed
    with open_recording(out / "recording.h5") as rec:
        assert rec.n_frames == 10 and rec.closed_cleanly
        assert {e["kind"] for e in rec.events} >= {b"link_lost", b"reconnected"}
    assert main(["info", str(out / "recording.h5")]) == 0
    assert "adc link_lost x1" in capsys.readouterr().out
