# %% [markdown]
# # radar-hil from Python: open the mock bench, acquire, process, plot
#
# Cells in the percent format (`# %%`): open this file in Jupyter (jupytext) or VS Code
# and run it cell by cell, or run it whole:
#
#     .venv/bin/python examples/notebook.py --frames 10 --out runs/notebook
#
# Only the public API is used: `hil.config`, `hil.derived`, `hil.bench`, `hil.recording`,
# `hil.offline`, `hil.plots`, `hil.report`. The same code drives a hardware bench: give a
# config with `[bench] mode = "hardware"` and the boards' link URLs.

# %%
import argparse
from pathlib import Path

import numpy as np

from hil.bench import Bench
from hil.config import load_config
from hil.derived import derive, format_derived
from hil.offline import process_fmcw, reprocess_recording
from hil.plots import figures, plot_recording
from hil.recording import open_recording
from hil.report import format_targets

parser = argparse.ArgumentParser(description="acquire, process and plot on the mock bench")
parser.add_argument("--config", default=None, help="bench config (default: the built-in mock bench)")
parser.add_argument("--frames", type=int, default=10)
parser.add_argument("--out", default="runs/notebook")
parser.add_argument("--unpaced", action="store_true", help="run the mock as fast as it goes (mock.realtime = false)")
parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override, as on the CLI")
args, _ = parser.parse_known_args()  # known args only: a notebook kernel passes its own

# %% [markdown]
# ## What the config will measure
# `load_config` fills in every default; `overrides` are the `--set key=value` of the CLI.

# %%
overrides = (["mock.realtime=false"] if args.unpaced else []) + args.set
cfg = load_config(args.config, overrides=overrides)
print(format_derived(derive(cfg)))

# %% [markdown]
# ## Acquire
# `Bench.open` starts the mock boards (mock mode), connects, calibrates the VCO, compiles
# the schedule and uploads the tables; `acquire` runs one session and records it.

# %%
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)
rec_path = out / "recording.h5"
with Bench.open(cfg) as bench:
    for name, board in bench.boards.items():
        print(f"{name:9s} {board.url}  {board.hello.board_name}")
    result = bench.acquire(args.frames, out_path=rec_path, overwrite=True)
print(format_targets(result.targets_last_frame, title="targets of the last valid frame:"))
print(f"{result.frames} frames, {result.invalid_frames} invalid" + (f", ended early: {result.error}" if result.error else ""))

# %% [markdown]
# ## Read the recording
# I/Q per frame (complex64, full scale), the schedule's per-sample labels, target rows.

# %%
with open_recording(rec_path) as rec:
    iq = np.asarray(rec.iq[rec.n_frames - 1])
    labels = rec.schedule.labels
    print(f"{rec.n_frames} frames of {rec.n_samples} samples; first frequencies (GHz):",
          np.round(labels["freq_hz"][:4] / 1e9, 6))
    print(rec.targets[:5])

# %% [markdown]
# ## Process again, offline
# The same processing code as live: unchanged settings give the recorded targets exactly;
# `overrides` try other `[processing]` settings on the same I/Q.

# %%
again = reprocess_recording(rec_path)
print("reprocessed targets identical to the recorded ones:", again.matches_recorded)
looser = reprocess_recording(rec_path, overrides=["processing.pfa=1e-3"])
print(f"with pfa = 1e-3: {looser.targets.size} target rows instead of {again.targets.size}")

# %% [markdown]
# I/Q from elsewhere, from its chirp parameters alone (here: the last frame, as rows of chirps).

# %%
w = cfg.waveform
if w.kind == "fmcw_sawtooth":
    rows = iq.reshape(w.chirps, w.samples_per_chirp)
    print(format_targets(process_fmcw(rows, sample_rate_hz=cfg.timing.sample_rate_hz, f_start_hz=w.f_start_hz,
                                      bandwidth_hz=w.bandwidth_hz), title="process_fmcw on the last frame:"))

# %% [markdown]
# ## Plot
# `plot_recording` writes the PNGs; in a notebook, `figures(rec)` returns the matplotlib
# figures to show inline instead.

# %%
for png in plot_recording(rec_path, out_dir=out):
    print(png)
with open_recording(rec_path) as rec:
    figs = figures(rec, frame=-1)
    print("figures:", sorted(figs))
    # in Jupyter: display(figs["range_profile"])
