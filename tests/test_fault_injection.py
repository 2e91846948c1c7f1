"""Seeded faults on every link (``[mock.faults.<board>]``): every corrupted frame is detected
and counted, no intact frame is lost, and no damaged frame is ever taken as valid."""
from __future__ import annotations

import numpy as np
import pytest

from benchutil import config_with
from hil.bench import Bench
from hil.constants import C
from hil.recording import open_recording

TARGET = {"range_m": 18.0, "velocity_mps": 0.0, "azimuth_deg": 10.0, "amplitude": 0.2}
MIX = {"bit_error_rate": 1e-6, "drop_prob": 0.02, "duplicate_prob": 0.02, "reorder_prob": 0.02,
       "garbage_prob": 0.02}
FOLLOWER_MIX = {"bit_error_rate": 1e-6, "drop_prob": 0.01, "garbage_prob": 0.02}


def _closed_form(rec, k):
    lab = rec.schedule.labels
    x = rec.positions_m[lab["element"].astype(int)]
    tau = (2 * TARGET["range_m"] - x * np.sin(np.radians(TARGET["azimuth_deg"]))) / C
    return TARGET["amplitude"] * np.exp(2j * np.pi * lab["freq_hz"] * tau)


@pytest.mark.parametrize("links", [{"modulator": "serial", "switch": "can", "adc": "usb"},
                                   {"modulator": "can", "switch": "usb", "adc": "serial"},
                                   {"modulator": "usb", "switch": "serial", "adc": "can"}],
                         ids=lambda d: "-".join(d.values()))
def test_injected_faults_are_all_detected_and_only_damaged_frames_are_invalid(tmp_path, links):
    n_frames = 30
    cfg = config_with(
        links=links, waveform={"chirps": 8}, timing={"block_samples": 512},
        mock={"noise_rms": 0.0, "ideal_vco": True, "targets": [TARGET],
              "faults": {"adc": MIX, "modulator": FOLLOWER_MIX, "switch": FOLLOWER_MIX}},
        calibration={"mode": "linear", "f_min_hz": 76.0e9, "f_max_hz": 77.0e9},
    )
    with Bench.open(cfg) as bench:
        result = bench.acquire(n_frames, out_path=tmp_path / "r.h5")
        injected = {name: inj.counters for name, inj in bench.mock.injectors.items()}
        damaged_blocks = {tag[1] for tag in bench.mock.injectors["adc"].damaged if tag is not None}
        board_rx_errors = {name: bench.mock.served[name].firmware.counters["rx_errors"] for name in injected}
        blocks_per_frame = -(-bench.schedule.n_samples // bench.adc.config.block_samples)
    assert result.ok, result.error
    assert result.frames == n_frames
    for name, c in injected.items():
        # One decoder error per corrupted frame or garbage run, on each side of every link.
        assert result.fault_counts[name]["corrupted_detected"] == c.tx_corrupted + c.garbage, (name, c, result.fault_counts[name])
        assert board_rx_errors[name] == c.rx_corrupted, (name, c)
    assert injected["adc"].tx_corrupted + injected["adc"].tx_dropped > 0  # the mix did damage blocks
    # Stream blocks carry seq = block_counter & 0xFFFF; frame k has blocks k*b .. k*b + b - 1.
    damaged_frames = {seq // blocks_per_frame for seq in damaged_blocks}
    with open_recording(tmp_path / "r.h5") as rec:
        # The session's link totals are in the recording's events (and so in hil info).
        counts = {e["board"].decode(): e["detail"].decode() for e in rec.events if e["kind"] == b"link_counts"}
        assert f"corrupted_detected {result.fault_counts['adc']['corrupted_detected']}" in counts["adc"], counts
        for k in range(rec.n_frames):
            if k in damaged_frames:
                assert not rec.valid[k], f"frame {k} had a damaged block but is valid"
                assert rec.n_targets[k] == 0  # never a target from damaged data
            else:
                assert rec.valid[k], f"intact frame {k} lost: {rec.status[k]}"
                iq = np.asarray(rec.iq[k])
                ref = _closed_form(rec, k)
                corr = abs(np.vdot(ref, iq)) / (np.linalg.norm(ref) * np.linalg.norm(iq))
                assert corr > 0.9999, (k, corr)


def test_usb_endpoint_stalls_are_cleared_and_lose_nothing(tmp_path):
    cfg = config_with(
        links={"adc": "usb"}, waveform={"chirps": 8}, timing={"block_samples": 512},
        mock={"noise_rms": 0.0, "ideal_vco": True, "targets": [TARGET], "faults": {"adc": {"usb_stall_prob": 0.05}}},
        calibration={"mode": "linear", "f_min_hz": 76.0e9, "f_max_hz": 77.0e9},
    )
    with Bench.open(cfg) as bench:
        result = bench.acquire(20, out_path=tmp_path / "r.h5")
        injected = bench.mock.served["adc"].extra.stalls
        cleared = bench.adc.client.channel.link.stalls_cleared
    assert result.ok and result.invalid_frames == 0, result.problems
    assert injected > 0 and cleared == injected


def test_can_error_frames_and_bus_off_are_counted_and_survived(tmp_path):
    cfg = config_with(
        links={"adc": "can", "switch": "can"}, waveform={"chirps": 4}, bench={"stall_timeout_s": 1.0},
        mock={"noise_rms": 0.0, "ideal_vco": True, "targets": [TARGET],
              "faults": {"adc": {"error_frame_prob": 0.2, "bus_off_prob": 0.1, "bus_off_s": 0.05}}},
        calibration={"mode": "linear", "f_min_hz": 76.0e9, "f_max_hz": 77.0e9},
    )
    with Bench.open(cfg) as bench:
        result = bench.acquire(30, out_path=tmp_path / "r.h5")
        c = bench.mock.injectors["adc"].counters
        seen = bench.adc.client.channel.link.stats["error_frames"]
    assert result.ok, result.error
    assert c.error_frames > 0 and c.bus_offs > 0
    assert seen == c.error_frames  # the host saw and ignored every one
    assert result.invalid_frames == 0  # error frames and a short bus-off lose no data


def test_clipped_frames_are_recorded_flagged_and_give_no_targets(tmp_path):
    cfg = config_with(
        waveform={"chirps": 8},
        mock={"noise_rms": 0.001, "targets": [TARGET], "faults": {"adc": {"clip_prob": 0.3}}},
    )
    with Bench.open(cfg) as bench:
        result = bench.acquire(20, out_path=tmp_path / "r.h5")
        clipped = bench.mock.clipped_frames
    assert result.ok and 0 < clipped < 20
    assert result.clipped_frames == clipped
    with open_recording(tmp_path / "r.h5") as rec:
        is_clipped = (rec.status & 4) != 0
        assert int(is_clipped.sum()) == clipped and rec.valid.all()
        assert (rec.n_targets[is_clipped] == 0).all() and (rec.n_targets[~is_clipped] >= 1).all()
