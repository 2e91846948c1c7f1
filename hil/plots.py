"""Plots of a recording (matplotlib, files only: no display needed at the bench PC).

``hil plot RECORDING`` writes PNGs next to the recording: the range profile of one frame
with its CFAR threshold and detections, the targets over time, one frame's I/Q with
the commanded frequency, and, for methods with directional spectra (``two_phase``), the
two measurement phases' spectra of each detected range cell. The profile is recomputed from the recorded I/Q and schedule
(offline reprocessing), so it shows exactly what the processing saw.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hil.config import load_config_text  # noqa: E402
from hil.methods import processing_plan  # noqa: E402
from hil.recording import Recording, open_recording  # noqa: E402
from hil.schedule import Schedule  # noqa: E402


def schedule_of(rec: Recording) -> Schedule:
    """The :class:`Schedule` a recording was acquired with."""
    s = rec.schedule
    return Schedule.from_tables(
        s.ticks, s.labels, tick_period_s=s.attrs["tick_period_s"], gate_delay_s=s.attrs["gate_delay_s"],
        waveform=s.attrs.get("waveform", {}),
    )


def reprocess(rec: Recording, frame: int):
    """Run the recording's own processing settings on one recorded frame."""
    options = load_config_text(rec.config_toml, source=str(rec.path)).processing.plan_options()
    plan = processing_plan(schedule_of(rec), **options)
    plan.process(np.asarray(rec.iq[frame]), frame % rec.n_frames)
    return plan


def plot_range_profile(rec: Recording, frame: int, path: Path) -> Path:
    plan = reprocess(rec, frame)
    prof = plan.last_profile
    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.plot(prof.range_m, prof.power_db, lw=1, label="integrated power")
    ax.plot(prof.range_m, 10 * np.log10(np.maximum(prof.threshold, 1e-30)), lw=1, ls="--", label="CFAR threshold")
    t = rec.targets_of(frame)
    if len(t):
        ax.plot(t["range_m"], t["power_db"], "v", ms=8, label="recorded targets (scalloping-corrected)")
    ax.set(xlabel="range (m)", ylabel="power (dBFS)", title=f"{rec.path.name}: range profile, frame {frame % rec.n_frames}")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_targets_over_time(rec: Recording, path: Path) -> Path:
    t = rec.targets
    fig, ax = plt.subplots(figsize=(9, 4.5))
    if len(t):
        times = rec.t0_s[t["frame"]]
        sc = ax.scatter(times, t["range_m"], c=t["power_db"], s=12, cmap="viridis")
        fig.colorbar(sc, ax=ax, label="power (dBFS)")
    bad = np.flatnonzero(~rec.valid)
    for k in bad:
        ax.axvline(rec.t0_s[k], color="r", alpha=0.3, lw=1)
    ax.set(xlabel="frame start (s)", ylabel="range (m)",
           title=f"{rec.path.name}: targets over time ({len(bad)} invalid frames in red)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_frame_iq(rec: Recording, frame: int, path: Path) -> Path:
    labels = rec.schedule.labels
    iq = np.asarray(rec.iq[frame])
    first = labels["chirp"] == labels["chirp"][0]
    t_us = labels["t_s"][first] * 1e6
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax1.plot(t_us, iq[first].real, lw=1, label="I")
    ax1.plot(t_us, iq[first].imag, lw=1, label="Q")
    ax1.set(ylabel="full scale", title=f"{rec.path.name}: frame {frame % rec.n_frames}, first chirp/sweep")
    ax1.legend(loc="upper right")
    ax1.grid(alpha=0.3)
    ax2.plot(t_us, labels["freq_hz"][first] / 1e9, ".", ms=3)
    ax2.set(xlabel="time in frame (us)", ylabel="commanded f (GHz)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_directional_spectra(rec: Recording, frame: int, path: Path) -> Path | None:
    """The two phases' directional spectra of each range cell of one frame (two_phase), or
    ``None`` for a method without them."""
    plan = reprocess(rec, frame)
    spectra = getattr(plan, "last_spectra", None)
    if not spectra:
        return None
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for i, cell in enumerate(spectra[:4]):
        for name, ls in (("phase1", "-"), ("phase2", "--")):
            ax.plot(cell["sine"], 10 * np.log10(np.maximum(cell[name], 1e-30)), ls=ls, lw=1,
                    color=f"C{i}", label=f"cell {i}, {name.replace('phase', 'phase ')}")
    ax.set(xlabel="apparent sin(theta) of the computing array", ylabel="spectrum (dBFS)",
           title=f"{rec.path.name}: directional spectra, frame {frame % rec.n_frames}")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_recording(path: str | Path, *, frame: int = -1, out_dir: str | Path | None = None) -> list[Path]:
    """Write the recording's plots as PNG files; returns their paths."""
    path = Path(path)
    out = Path(out_dir) if out_dir is not None else path.parent
    out.mkdir(parents=True, exist_ok=True)
    stem = path.stem
    with open_recording(path) as rec:
        if rec.n_frames == 0:
            return []
        paths = [
            plot_range_profile(rec, frame, out / f"{stem}_range_profile.png"),
            plot_targets_over_time(rec, out / f"{stem}_targets.png"),
            plot_frame_iq(rec, frame, out / f"{stem}_iq.png"),
        ]
        spectra = plot_directional_spectra(rec, frame, out / f"{stem}_spectra.png")
        return paths + ([spectra] if spectra is not None else [])
