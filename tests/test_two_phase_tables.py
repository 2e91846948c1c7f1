"""Variable dt through the boards (US 7,928,897 B2, claims 4 and 12): the candidate
schedules preloaded as tables on the modulator, switch and ADC board, one selected per
frame with ADC_TABLE_NEXT during the run (docs/protocol.md 8.1), the recording saying
which table each frame played, reprocessing following it."""
from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from drivers.errors import NakError
from firmware_protocol.messages import NakCode
from hil.bench import Bench
from hil.config import load_config_text
from hil.offline import reprocess_recording
from hil.recording import open_recording

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "two_phase_variable.toml"


#: Selecting the next table is real-time behaviour (the host asks while the board plays):
#: the boards run paced, one 60 ms frame every 80 ms, so even a busy machine answers each
#: frame before the next starts (an unpaced board would run any number of frames ahead;
#: a much longer interval would also change the choice: Eq. 9 bounds dt by (alpha + beta) tau).
PACING = {"bench": {"frame_interval_s": 0.08}, "mock": {"realtime": True}}


def config(*, tables=None, noise=0.03, seed=3):
    d = tomllib.loads(EXAMPLE.read_text())
    d["mock"].update(PACING["mock"], process="inline", noise_rms=noise, seed=seed)
    d["bench"].update(PACING["bench"])
    if tables is not None:
        d["waveform"]["table_delta_ticks"] = tables
    return load_config_text(tomli_w.dumps(d), source="<two_phase_variable test>")


def run(cfg, n, out=None):
    frames = []
    with Bench.open(cfg) as bench:
        targets = bench.config.mock.targets
        result = bench.acquire(n, out_path=out, on_frame=lambda f, rows: frames.append((f.table, rows.copy())))
        duration = bench.schedule.frame_duration_s
        mid = float(bench.schedule.t_s.mean())
    assert result.ok and result.invalid_frames == 0, result.error
    errors = []  # (table, dv, daz) per target and frame
    for k, (table, rows) in enumerate(frames):
        t_mid = k * duration + mid
        for t in targets:
            row = rows[np.argmin(np.abs(rows["range_m"] - (t.range_m + t.velocity_mps * t_mid)))]
            errors.append((table, row["velocity_mps"] - t.velocity_mps, row["azimuth_deg"] - t.azimuth_deg))
    return result, frames, np.array(errors)


def test_tracked_targets_switch_tables_on_the_boards_and_gain_velocity_resolution(tmp_path):
    out = tmp_path / "variable.h5"
    result, frames, err = run(config(), 10, out)
    tables = [t for t, _ in frames]
    # untracked: the base table (dt = 50 us, Eq. 9 for -40..100 km/h); once both targets
    # are confirmed (2 frames) the host asks for table 2 (dt = 1 ms < 2.2 ms, Eq. 9 second
    # form) and the ADC board plays it from a later frame boundary, followers alike
    assert tables[0] == 0 and tables[-1] == 2 and set(tables) == {0, 2}
    first = tables.index(2)
    assert 2 <= first <= 5 and all(t == 2 for t in tables[first:])
    assert result.tables == {"frames_per_table": [first, 0, 10 - first], "requests": 1}
    # the same scene and noise with dt fixed at 50 us (one table)
    _, fixed_frames, fixed = run(config(tables=[]), 6)
    assert {t for t, _ in fixed_frames} == {0}
    rms = lambda a: float(np.sqrt(np.mean(a ** 2)))  # noqa: E731
    big = err[err[:, 0] == 2]
    assert np.all(np.abs(big[:, 1]) < 0.05)  # the track window picked the right candidate
    # dt 20 times larger: velocity error ~1/20 (measured 1/28 here); a follower that kept
    # playing table 0 under the ADC's table-2 gate would give no such thing
    assert rms(big[:, 1]) < rms(fixed[:, 1]) / 8
    assert rms(big[:, 2]) < rms(fixed[:, 2]) / 4  # true azimuth (Eq. 12 error also ~1/dt)
    with open_recording(out) as rec:
        assert list(rec.table) == tables
        assert len(rec.table_schedules) == 3
        dts = [rs.attrs["waveform"]["delta_ticks"] for rs in rec.table_schedules]
        assert dts == [50, 250, 1000]
    again = reprocess_recording(out)
    assert again.matches_recorded  # each frame with the table it was played from
    from hil.recording.summary import summarize

    assert f"Tables: 3 preloaded, frames per table [{first}, 0, {10 - first}]" in summarize(out)


def test_reprocessing_with_one_schedule_for_every_frame_differs(tmp_path):
    """Guard on the test above: processing the table-2 frames with the base schedule gives
    wrong velocities, so the recorded table is what makes reprocessing right."""
    from hil.methods import processing_plan
    from hil.offline import schedule_of

    out = tmp_path / "variable.h5"
    result, frames, _ = run(config(), 6, out)
    with open_recording(out) as rec:
        plan = processing_plan(schedule_of(rec), n_fft=256, pfa=1e-6, min_range_m=2.0)
        k = int(np.flatnonzero(rec.table == 2)[0])
        rows = plan.process(np.asarray(rec.iq[k]), k)
    live = frames[k][1]
    same = rows.size == live.size and np.allclose(np.sort(rows["velocity_mps"]), np.sort(live["velocity_mps"]),
                                                  atol=0.5)
    assert not same, (rows, live)


def test_adc_table_next_rules():
    with Bench.open(config()) as bench:
        adc = bench.adc
        with pytest.raises(NakError) as exc:  # only during a run (TABLE_SELECT when idle)
            adc.select_next(1)
        assert exc.value.code == NakCode.BAD_STATE
        bench.arm_all(3)
        with pytest.raises(NakError) as exc:
            adc.select_next(3)  # never committed
        assert exc.value.code == NakCode.NO_SUCH_TABLE
        assert adc.select_next(1) == 0  # armed: from the run's first frame
        mock = bench.mock
        adc.trigger(3)
        got = list(adc.frames(3, bench.schedule.n_samples))
        assert [f.table for f in got] == [1, 1, 1] and all(f.valid for f in got)
        # the followers played table 1 on the tick line: the switch's and modulator's tables 1
        n = bench.tables[1].n_ticks
        line = mock.adc.tick_line_table(0.0)
        assert line == 1
        np.testing.assert_array_equal(mock.switch.elements_for_frame(n, line), bench.tables[1].element)
        np.testing.assert_array_equal(mock.modulator.codes_for_frame(n, line), bench.tables[1].dac_code)


def test_adc_table_next_refuses_a_table_of_another_frame_size():
    with Bench.open(config()) as bench:
        mask = np.zeros(bench.schedule.n_ticks - 10, dtype=bool)
        mask[:bench.schedule.n_samples] = True
        bench.adc.upload_gate_mask(3, mask)
        bench.arm_all(1)
        with pytest.raises(NakError) as exc:
            bench.adc.select_next(3)
        assert exc.value.code == NakCode.OUT_OF_RANGE and exc.value.detail == bench.schedule.n_ticks
        bench.abort_all()


def test_table_delta_ticks_must_include_the_first_dt():
    from hil.errors import ConfigError

    with pytest.raises(ConfigError, match="table_delta_ticks.*delta_ticks = 50"):
        config(tables=[250, 1000])
    with pytest.raises(ConfigError, match="table_delta_ticks.*increasing"):
        config(tables=[50, 50])


def test_a_board_replugged_mid_run_gets_every_table_again_and_the_run_resumes_on_the_base(tmp_path):
    """The ADC board unplugged after 5 frames (on table 2 by then): reconnect uploads all
    three tables again, the re-armed run starts on table 0 and is switched again."""
    d = tomllib.loads(EXAMPLE.read_text())
    d["mock"].update(PACING["mock"], process="inline", noise_rms=0.01, seed=3,
                     faults={"adc": {"unplug_after_frames": 5, "replug_after_s": 0.3}})
    d["bench"].update(PACING["bench"], stall_timeout_s=0.3, reconnect_s=10.0)
    cfg = load_config_text(tomli_w.dumps(d), source="<two_phase_variable replug>")
    with Bench.open(cfg) as bench:
        result = bench.acquire(14, out_path=tmp_path / "r.h5")
        committed = sorted(bench.mock.adc.tables.committed)
    assert result.ok, result.error
    assert result.reconnects == 1 and committed == [0, 1, 2]
    with open_recording(tmp_path / "r.h5") as rec:
        tables = [int(t) for t, ok in zip(rec.table, rec.valid) if ok]
    assert tables[0] == 0 and tables[-1] == 2
    # after the outage the run starts again on the base table, then goes back to table 2
    resumed = tables[tables.index(2):]
    assert 0 in resumed and resumed[-1] == 2, tables


def test_assembled_frames_carry_the_table_their_blocks_name():
    from drivers.stream_assembly import FrameAssembler
    from firmware_protocol.messages import SampleFormat, StreamBlock, StreamStatus

    def block(counter, frame, table):
        return StreamBlock(sample_format=int(SampleFormat.CI16), status=int(StreamStatus.FRAME_START | StreamStatus.FRAME_END),
                           sample_count=4, block_counter=counter, first_sample_index=4 * frame, frame_index=frame,
                           samples=bytes(16), table_id=table)

    asm = FrameAssembler(4, 4)
    out = asm.add(block(0, 0, 0)) + asm.add(block(1, 1, 2)) + asm.add(block(3, 3, 1))  # block 2 (frame 2) lost
    assert [(f.index, f.table, f.valid) for f in out] == [(0, 0, True), (1, 2, True), (2, -1, False), (3, 1, True)]
