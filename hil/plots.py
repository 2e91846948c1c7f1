"""Plots of a recording (matplotlib, files only: no display needed at the bench PC).

``hil plot RECORDING`` writes PNGs next to the recording:

* ``*_range_profile.png``: one frame's integrated range profile with its CFAR threshold
  and the recorded detections, recomputed from the recorded I/Q and schedule (offline
  reprocessing), so it shows exactly what the processing saw;
* ``*_targets.png``: the targets' range against time, and their radial velocity and
  azimuth where the method measures them (not NaN), coloured by track ID (the
  project's one tracker, :func:`track_ids`), marker size by power;
* ``*_range_azimuth.png`` (methods that measure azimuth): the targets seen from above in
  vehicle axes, the frame's and, faintly, every frame's;
* ``*_iq.png``: one frame's first chirp/sweep, I and Q with the commanded frequency;
* ``*_spectra.png`` (methods with directional spectra, ``two_phase``): the two
  measurement phases' spectra of each detected range cell;
* ``*_calibration.png`` (when the recording holds a V-f calibration): the measured
  points and the interpolated characteristic, its deviation from a straight line, and the
  leave-one-out residual of the interpolation.

Every title names the config the recording was made with and, where it applies, the
frame. ``figures(rec, frame)`` returns the same figures for other outputs (the HTML
report).
"""
from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import IO

import matplotlib

matplotlib.use("Agg")  # files only; must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from hil.config import load_config_text  # noqa: E402
from hil.errors import ConfigError, RecordingError  # noqa: E402
from hil.methods import processing_plan  # noqa: E402
from hil.offline import schedule_of  # noqa: E402
from hil.recording import Recording, open_recording  # noqa: E402
from hil.vf_table import VfTable  # noqa: E402

__all__ = ["schedule_of", "reprocess", "config_name", "figures", "save_figure", "plot_recording",
           "fig_range_profile", "fig_targets_over_time", "fig_frame_iq", "fig_calibration",
           "plot_range_profile", "plot_targets_over_time", "plot_frame_iq", "plot_calibration"]

_DPI = 110
_SOURCE = re.compile(r"^# radar-hil bench configuration, resolved from (.+)$", re.M)


def config_name(rec: Recording) -> str:
    """Name of the config a recording was made with (its file name, or ``built-in default``)."""
    m = _SOURCE.search(rec.config_toml)
    if m is None:
        return "config ?"
    source = m.group(1).strip()
    return "built-in default" if source.startswith("<") else Path(source).name


def _title(rec: Recording, what: str, frame: int | None = None) -> str:
    where = f", frame {frame % rec.n_frames}" if frame is not None else ""
    return f"{config_name(rec)} ({rec.path.name}): {what}{where}"


def reprocess(rec: Recording, frame: int):
    """Run the recording's own processing settings on one recorded frame; returns the plan."""
    options = load_config_text(rec.config_toml, source=str(rec.path)).processing.plan_options()
    plan = processing_plan(schedule_of(rec, int(rec.table[frame])), **options)  # the frame's own table
    plan.process(np.asarray(rec.iq[frame]), frame % rec.n_frames)
    return plan


def save_figure(fig: Figure, out: str | Path | IO[bytes]) -> None:
    """Write ``fig`` as PNG to a path or a binary file object, then free it."""
    try:
        fig.savefig(out, dpi=_DPI, format="png")
    finally:
        plt.close(fig)


# -- figures ---------------------------------------------------------------------------
def fig_range_profile(rec: Recording, frame: int) -> Figure:
    """Integrated range profile of ``frame``, CFAR threshold and recorded targets."""
    prof = reprocess(rec, frame).last_profile
    fig, ax = plt.subplots(figsize=(9, 4.5))
    if prof is None or not hasattr(prof, "range_m"):
        ax.text(0.5, 0.5, "this method keeps no range profile", ha="center", transform=ax.transAxes)
    else:
        ax.plot(prof.range_m, prof.power_db, lw=1, label="integrated power")
        ax.plot(prof.range_m, 10 * np.log10(np.maximum(prof.threshold, 1e-30)), lw=1, ls="--", label="CFAR threshold")
    t = rec.targets_of(frame)
    if len(t):
        ax.plot(t["range_m"], t["power_db"], "v", ms=8, label="recorded targets (scalloping-corrected)")
    ax.set(xlabel="range (m)", ylabel="power (dBFS)", title=_title(rec, "range profile", frame))
    ax.grid(alpha=0.3)
    ax.legend(loc="best", framealpha=0.8)
    fig.tight_layout()
    return fig


def track_ids(rec: Recording) -> np.ndarray:
    """Track ID of each of ``rec.targets`` (-1: untracked), from the project's one tracker
    (:class:`hil.tracking.Tracker`) run over the recorded frames in order."""
    from hil.tracking import Tracker

    t = rec.targets
    ids = np.full(len(t), -1, dtype=np.int64)
    tracker = Tracker()
    for k in np.unique(t["frame"]):
        rows = np.flatnonzero(t["frame"] == k)
        ids[rows] = tracker.update(t[rows], float(rec.t0_s[k]))
    return ids


def fig_targets_over_time(rec: Recording) -> Figure:
    """Range, and velocity / azimuth where measured, of every target against frame start
    time, coloured by track ID (marker size by power)."""
    t = rec.targets
    panels = [("range_m", "range (m)")]
    for name, label in (("velocity_mps", "radial velocity (m/s, + receding)"), ("azimuth_deg", "azimuth (deg, + left)")):
        if len(t) and np.isfinite(t[name]).any():
            panels.append((name, label))
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.2 + 2.3 * len(panels)), sharex=True, squeeze=False)
    axes = axes[:, 0]
    bad = np.flatnonzero(~rec.valid)
    times = rec.t0_s[t["frame"]] if len(t) else np.zeros(0)
    ids = track_ids(rec) if len(t) else np.zeros(0, dtype=np.int64)
    colours = plt.get_cmap("tab10")(np.where(ids >= 0, ids % 10, 0))
    colours[ids < 0] = (0.6, 0.6, 0.6, 1.0)  # untracked: grey
    sizes = 6 + 2 * np.clip(t["power_db"] + 60, 0, 60) / 3 if len(t) else None
    for ax, (name, label) in zip(axes, panels):
        if len(t):
            ax.scatter(times, t[name], c=colours, s=sizes)
            for track in np.unique(ids[ids >= 0])[:10]:  # label the tracks where they end
                last = np.flatnonzero(ids == track)[-1]
                ax.annotate(f"#{track}", (times[last], t[name][last]), fontsize=7, xytext=(3, 2),
                            textcoords="offset points")
        else:
            ax.text(0.5, 0.5, "no targets", ha="center", transform=ax.transAxes)
        for k in bad:
            ax.axvline(rec.t0_s[k], color="r", alpha=0.3, lw=1)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("frame start (s)")
    axes[0].set_title(_title(rec, f"targets over time, frames 0-{rec.n_frames - 1} ({len(bad)} invalid, in red)")
                      + "\ncolour: track ID (hil.tracking), marker size: power")
    fig.tight_layout()
    return fig


def fig_range_azimuth(rec: Recording, frame: int) -> Figure | None:
    """Map of the targets seen from above, vehicle axes (longitudinal x forward, lateral y
    left, ``x = R cos(az)``, ``y = R sin(az)``): the frame's targets, and every frame's
    faintly; ``None`` for a method that measures no azimuth."""
    t = rec.targets
    if not len(t) or not np.isfinite(t["azimuth_deg"]).any():
        return None
    az = np.radians(t["azimuth_deg"])
    x, y = t["range_m"] * np.cos(az), t["range_m"] * np.sin(az)
    k = frame % rec.n_frames
    now = t["frame"] == k
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.scatter(y, x, s=6, color="0.75", label="all frames")
    ax.scatter(y[now], x[now], s=40, color="C3", label=f"frame {k}")
    for xi, yi, v in zip(x[now], y[now], t["velocity_mps"][now]):
        text = f"{np.hypot(xi, yi):.1f} m" + ("" if not np.isfinite(v) else f", {v:+.1f} m/s")
        ax.annotate(text, (yi, xi), fontsize=8, xytext=(4, 4), textcoords="offset points")
    lim = 1.1 * max(float(np.max(np.hypot(x, y))), 1.0)
    ax.plot([0], [0], "k^", ms=8, label="radar")
    ax.set(xlim=(lim / 2, -lim / 2), ylim=(0, lim), xlabel="lateral y (m, + left; left drawn on the left)",
           ylabel="longitudinal x (m)", title=_title(rec, "range-azimuth map", frame))
    ax.set_aspect("equal", adjustable="box")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return fig


def fig_frame_iq(rec: Recording, frame: int) -> Figure:
    """I and Q of the frame's first chirp/sweep, with the commanded frequency."""
    labels = rec.schedule.labels
    iq = np.asarray(rec.iq[frame])
    first = labels["chirp"] == labels["chirp"][0]
    t_us = labels["t_s"][first] * 1e6
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax1.plot(t_us, iq[first].real, lw=1, label="I")
    ax1.plot(t_us, iq[first].imag, lw=1, label="Q")
    ax1.set(ylabel="I, Q (full scale)", title=_title(rec, "I/Q of the first chirp/sweep", frame))
    ax1.legend(loc="upper right")
    ax1.grid(alpha=0.3)
    ax2.plot(t_us, labels["freq_hz"][first] / 1e9, ".", ms=3)
    ax2.set(xlabel="time in frame (us)", ylabel="commanded frequency (GHz)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def calibration_residuals(codes: np.ndarray, freqs_hz: np.ndarray, *, dac_bits: int = 16) -> np.ndarray:
    """Leave-one-out residual of the V-f interpolation at each interior point, Hz (NaN at the ends).

    Point ``i`` is predicted by the table built without it (:class:`hil.vf_table.VfTable`,
    the model the session used) and compared with its measurement: an estimate of the
    interpolation error between calibration points.
    """
    out = np.full(codes.size, np.nan)
    for i in range(1, codes.size - 1):
        keep = np.arange(codes.size) != i
        table = VfTable(codes[keep], freqs_hz[keep], dac_bits=dac_bits)
        out[i] = float(table.freq_for(int(codes[i]))) - freqs_hz[i]
    return out


def fig_calibration(rec: Recording) -> Figure | None:
    """The recorded V-f calibration: points and curve, deviation from a line, LOO residuals; None if absent."""
    cal = rec.calibration
    if cal is None or "codes" not in cal or "freqs_hz" not in cal:
        return None
    codes, freqs = np.asarray(cal["codes"], dtype=np.int64), np.asarray(cal["freqs_hz"], dtype=np.float64)
    resolution_hz = None
    try:
        cfg = load_config_text(rec.config_toml, source=str(rec.path))
        how = f"calibration.mode = {cfg.calibration.mode!r}"
        if cfg.calibration.mode == "counter":
            how += f", {codes.size} points, counter gate {cfg.calibration.gate_time_s:g} s"
            prescaler = rec.hello.get("modulator", {}).get("info_counter_prescaler")
            if prescaler:  # the counter resolves prescaler / gate
                resolution_hz = float(prescaler) / cfg.calibration.gate_time_s
    except ConfigError:
        how = f"{codes.size} points"
    dac_bits = int(rec.hello.get("modulator", {}).get("info_dac_bits", 16) or 16)
    dac_bits = max(dac_bits, int(codes.max()).bit_length())
    table = VfTable(codes, freqs, dac_bits=dac_bits)
    grid = np.linspace(codes[0], codes[-1], 1000).round().astype(np.int64)
    line = freqs[0] + (freqs[-1] - freqs[0]) * (codes - codes[0]) / (codes[-1] - codes[0])
    line_grid = freqs[0] + (freqs[-1] - freqs[0]) * (grid - codes[0]) / (codes[-1] - codes[0])
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax1.plot(grid, table.freq_for(grid) / 1e9, lw=1, label="V-f table (PCHIP)")
    ax1.plot(codes, freqs / 1e9, "o", ms=4, label="measured")
    ax1.set(ylabel="frequency (GHz)", title=_title(rec, f"V-f calibration\n{how}"))
    ax1.legend(loc="upper left")
    ax2.plot(grid, (table.freq_for(grid) - line_grid) / 1e6, lw=1)
    ax2.plot(codes, (freqs - line) / 1e6, "o", ms=4)
    ax2.set(ylabel="minus straight line (MHz)")
    res = calibration_residuals(codes, freqs, dac_bits=dac_bits)
    if np.isfinite(res).any():
        ax3.plot(codes, res / 1e3, "o-", ms=4, lw=1)
    else:
        ax3.text(0.5, 0.5, "no interior points (2-point table)", ha="center", transform=ax3.transAxes)
    ax3.axhline(0.0, color="k", lw=0.5)
    if resolution_hz is not None:
        ax3.axhspan(-resolution_hz / 2e3, resolution_hz / 2e3, color="0.85", zorder=0,
                    label=f"counter resolution {resolution_hz / 1e3:.3g} kHz")
        ax3.legend(loc="upper right")
    # Predicting a point without it spans twice the point spacing: an upper estimate.
    ax3.set(xlabel="DAC code", ylabel="leave-one-out residual (kHz)",
            title="measured minus the table built without that point (interpolation error at 2x the spacing)")
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def figures(rec: Recording, frame: int = -1) -> dict[str, Figure]:
    """Every plot of ``rec`` by name (``range_profile``, ``targets``, ``iq``, ``calibration``)."""
    if rec.n_frames == 0:
        return {}
    makers: dict[str, Callable[[], Figure | None]] = {
        "range_profile": lambda: fig_range_profile(rec, frame),
        "targets": lambda: fig_targets_over_time(rec),
        "iq": lambda: fig_frame_iq(rec, frame),
        "calibration": lambda: fig_calibration(rec),
        "range_azimuth": lambda: fig_range_azimuth(rec, frame),
    }
    out = {}
    for name, make in makers.items():
        fig = make()
        if fig is not None:
            out[name] = fig
    return out


# -- files -----------------------------------------------------------------------------
def _to_file(fig: Figure | None, path: Path) -> Path | None:
    if fig is None:
        return None
    save_figure(fig, path)
    return path


def plot_range_profile(rec: Recording, frame: int, path: Path) -> Path:
    """Write :func:`fig_range_profile` to ``path``."""
    return _to_file(fig_range_profile(rec, frame), path)  # type: ignore[return-value]


def plot_targets_over_time(rec: Recording, path: Path) -> Path:
    """Write :func:`fig_targets_over_time` to ``path``."""
    return _to_file(fig_targets_over_time(rec), path)  # type: ignore[return-value]


def plot_frame_iq(rec: Recording, frame: int, path: Path) -> Path:
    """Write :func:`fig_frame_iq` to ``path``."""
    return _to_file(fig_frame_iq(rec, frame), path)  # type: ignore[return-value]


def plot_calibration(rec: Recording, path: Path) -> Path | None:
    """Write :func:`fig_calibration` to ``path`` (None when the recording has no calibration)."""
    return _to_file(fig_calibration(rec), path)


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
    """Write the recording's plots as PNG files ``<stem>_<name>.png``; returns their paths."""
    path = Path(path)
    out = Path(out_dir) if out_dir is not None else path.parent
    out.mkdir(parents=True, exist_ok=True)
    with open_recording(path) as rec:
        if rec.n_frames and not -rec.n_frames <= frame < rec.n_frames:
            raise RecordingError(f"frame = {frame} is out of range: {path} has {rec.n_frames} committed frames "
                                 f"(0..{rec.n_frames - 1}, or -1 for the last)")
        written = []
        for name, fig in figures(rec, frame).items():
            target = out / f"{path.stem}_{name}.png"
            save_figure(fig, target)
            written.append(target)
        spectra = plot_directional_spectra(rec, frame, out / f"{path.stem}_spectra.png")
        return written + ([spectra] if spectra is not None else [])
