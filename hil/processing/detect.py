"""Detection on range profiles: non-coherent integration, CFAR, peak picking, sub-bin
interpolation and sidelobe rejection.

Integration
    ``P[k] = mean over chirps (and elements) of |X[k]|^2`` (square law, ``L = n_chirps``
    non-coherent looks).
CFAR
    A cell is declared when ``P[k] > alpha * Z[k]``, with ``Z`` estimated from ``n =
    2 * train_cells`` training cells at offsets ``+-(guard_cells + 1 + j *
    train_spacing)`` bins (scaled by the zero-padding factor; the axis is circular, as the
    complex-I/Q spectrum is). Training cells are two bins apart by default because
    Hann-windowed white noise is correlated between adjacent bins (power correlation 4/9)
    and nearly independent two bins apart (1/36), which the false-alarm formulas assume.
    ``alpha`` is set for a stated false-alarm probability per cell ``pfa`` in complex
    Gaussian noise, cell and training cells ``Gamma(L)``-distributed:

    - ``"os"`` (default), ordered statistic: ``Z`` = the ``rank``-th smallest training cell
      (default ``rank = ceil(3 n / 4)``), so up to ``n - rank`` training cells may hold other
      targets without masking a weaker one nearby. ``pfa = int_0^1 Q(L, alpha F^-1(u))
      Beta(u; rank, n - rank + 1) du`` (``F`` the Gamma(L) CDF), solved numerically
      (:func:`os_cfar_alpha`; for ``L = 1`` it is ``prod_{i<rank} (n - i) / (n - i + alpha)``).
    - ``"ca"``, cell averaging: ``Z`` = mean of the training cells; ``pfa =
      I_{1/(1+beta)}(n L, L)`` with ``alpha = n beta`` (:func:`ca_cfar_alpha`). Optimal in
      homogeneous noise but masked by a strong neighbour.
Peaks
    Local maxima above the threshold, interpolated by the range plan's window kernel
    (bias-free log-parabolic offset, scalloping-corrected level: ``power_db = 10 log10
    P[k] - 20 log10 K(delta)``, so a tone of amplitude ``A`` reads ``20 log10 A``).
Sidelobes
    With zero padding the window's sidelobes are resolved into local maxima. A peak whose
    level is below a stronger peak's level times the window's sidelobe envelope at their
    distance, plus ``sidelobe_margin_db``, cannot be told from that peak's sidelobe and
    is dropped (``sidelobe_margin_db=None`` keeps everything).
Cost per frame
    :meth:`Detector.peaks` evaluates the CFAR statistic only where it can matter: at local
    maxima above :meth:`Cfar.floor`, a lower bound of every cell's threshold from one
    partition of the profile (usually a handful of cells). The full threshold
    (:meth:`Cfar.threshold`) is for plots and :meth:`Detector.detect`. Everything after
    the CFAR works on those few peaks at once, so its cost is per-call overhead;
    :meth:`Detector.peaks_many` does it for a stack of profiles in one pass (the same
    detections as profile by profile).
"""

from __future__ import annotations

import functools
import math
import warnings
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.integrate import IntegrationWarning, quad
from scipy.optimize import brentq
from scipy.special import betaincinv, betaln, gammaincc, gammaincinv

from hil.errors import ConfigError
from hil.constants import C
from hil.processing.range import RangePlan
from hil.processing.spurs import grid_spur_spectrum

__all__ = ["ca_cfar_alpha", "os_cfar_alpha", "Cfar", "Detections", "Detector"]

_CHIRP_GROUP = 8  # chirps summed in single precision before the float64 sum (see Detector.integrate)


@functools.lru_cache(maxsize=16)
def _chirp_group(n_chirps: int) -> int:
    """Largest divisor of ``n_chirps`` up to ``_CHIRP_GROUP``."""
    return max(m for m in range(1, min(n_chirps, _CHIRP_GROUP) + 1) if n_chirps % m == 0)


def _check_cfar_args(pfa: float, n_train: int, n_looks: int) -> None:
    if not 0.0 < pfa < 1.0:
        raise ConfigError(f"pfa = {pfa!r} must be in (0, 1)")
    if n_train < 1 or n_looks < 1:
        raise ConfigError(f"n_train = {n_train!r} and n_looks = {n_looks!r} must be >= 1")


@functools.lru_cache(maxsize=64)
def ca_cfar_alpha(pfa: float, n_train: int, n_looks: int = 1) -> float:
    """Threshold factor of a square-law cell-averaging CFAR in complex Gaussian noise.

    Parameters
    ----------
    pfa : float
        False-alarm probability per cell, in (0, 1).
    n_train : int
        Number of independent training cells.
    n_looks : int, optional
        Non-coherently integrated looks per cell. Default 1.

    Returns
    -------
    float
        ``alpha`` with ``P(cell > alpha * mean(training)) = pfa``; for one look
        ``n_train * (pfa ** (-1 / n_train) - 1)``.
    """
    _check_cfar_args(pfa, n_train, n_looks)
    one_minus_x = float(betaincinv(n_train * n_looks, n_looks, pfa))  # = 1 / (1 + beta)
    return n_train * (1.0 - one_minus_x) / one_minus_x


def _os_pfa(alpha: float, n_train: int, rank: int, n_looks: int) -> float:
    """False-alarm probability of an OS-CFAR with factor ``alpha`` (see module docstring)."""
    log_norm = betaln(rank, n_train - rank + 1)

    def integrand(u: float) -> float:
        density = math.exp((rank - 1) * math.log(u) + (n_train - rank) * math.log1p(-u) - log_norm)
        return float(gammaincc(n_looks, alpha * gammaincinv(n_looks, u))) * density

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IntegrationWarning)
        return quad(integrand, 0.0, 1.0, epsabs=0.0, epsrel=1e-10, limit=200)[0]


@functools.lru_cache(maxsize=64)
def os_cfar_alpha(pfa: float, n_train: int, rank: int, n_looks: int = 1) -> float:
    """Threshold factor of a square-law ordered-statistic CFAR in complex Gaussian noise.

    Parameters
    ----------
    pfa : float
        False-alarm probability per cell, in (0, 1).
    n_train : int
        Number of independent training cells.
    rank : int
        The threshold is ``alpha`` times the ``rank``-th smallest training cell,
        ``1 <= rank <= n_train``.
    n_looks : int, optional
        Non-coherently integrated looks per cell. Default 1.

    Returns
    -------
    float
        ``alpha`` with ``P(cell > alpha * Z_(rank)) = pfa`` (solved to 1e-10 relative).
    """
    _check_cfar_args(pfa, n_train, n_looks)
    if not 1 <= rank <= n_train:
        raise ConfigError(f"os_rank = {rank!r} must be in 1..{n_train} (the number of training cells)")
    hi = 1.0
    while _os_pfa(hi, n_train, rank, n_looks) > pfa:
        hi *= 4.0
    target = math.log(pfa)
    return float(brentq(lambda a: math.log(max(_os_pfa(a, n_train, rank, n_looks), 1e-300)) - target,
                        hi / 4.0 if hi > 1.0 else 0.0, hi, xtol=1e-12, rtol=1e-10))


class Cfar:
    """Circular CFAR threshold (see the module docstring for the statistics).

    Parameters
    ----------
    n_bins : int
        Length of the circular power profile.
    n_looks : int
        Non-coherent looks integrated into each cell.
    method : {"os", "ca"}, optional
        Ordered-statistic (default) or cell-averaging.
    pfa : float, optional
        False-alarm probability per cell. Default 1e-6.
    guard_cells, train_cells, train_spacing : int, optional
        Guard bins each side of the cell under test (default 2, the Hann main-lobe half
        width), training cells each side (default 8), spacing between training cells
        (default 2); in unpadded bins.
    os_rank : int, optional
        Rank of the OS statistic. Default ``ceil(0.75 * 2 * train_cells)``.
    zero_pad : float, optional
        FFT zero-padding factor; offsets are scaled by it. Default 1.
    """

    def __init__(self, n_bins: int, *, n_looks: int, method: str = "os", pfa: float = 1e-6, guard_cells: int = 2,
                 train_cells: int = 8, train_spacing: int = 2, os_rank: int | None = None,
                 zero_pad: float = 1.0) -> None:
        for name, value, low in (("guard_cells", guard_cells, 0), ("train_cells", train_cells, 1),
                                 ("train_spacing", train_spacing, 1)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ConfigError(f"{name} = {value!r} must be an integer >= {low}")
        one_side = np.round((guard_cells + 1 + np.arange(train_cells) * train_spacing) * zero_pad).astype(np.int64)
        if 2 * one_side[-1] >= n_bins:
            raise ConfigError(f"train_cells = {train_cells}, guard_cells = {guard_cells}, train_spacing = "
                              f"{train_spacing} reach {one_side[-1]} bins each side, more than half the "
                              f"{n_bins}-bin profile")
        self.offsets = np.concatenate([-one_side[::-1], one_side])
        n_train = int(self.offsets.size)
        self.method = method
        self.pfa = float(pfa)
        if method == "ca":
            self.rank = None
            self.alpha = ca_cfar_alpha(self.pfa, n_train, int(n_looks))
        elif method == "os":
            self.rank = math.ceil(0.75 * n_train) if os_rank is None else os_rank
            self.alpha = os_cfar_alpha(self.pfa, n_train, int(self.rank), int(n_looks))
        else:
            raise ConfigError(f"cfar = {method!r} must be 'os' or 'ca'")
        self._index = (np.arange(n_bins)[:, None] + self.offsets[None, :]) % n_bins
        self._index.flags.writeable = False

    def threshold(self, power: ArrayLike) -> np.ndarray:
        """Detection threshold per cell for ``power`` of shape (..., n_bins)."""
        return self._statistic(np.take(power, self._index, axis=-1))  # p[..., index] is slower

    def threshold_at(self, power: ArrayLike, bins: ArrayLike) -> np.ndarray:
        """Threshold of the cells ``bins`` only (equal to ``threshold(power)[..., bins]``).

        Parameters
        ----------
        power : array_like, shape (..., n_bins)
            Power profile(s).
        bins : array_like of int
            Cells under test (0 <= bin < n_bins).
        """
        return self._statistic(np.take(power, self._index[bins], axis=-1))

    def floor(self, power: np.ndarray) -> float:
        """A lower bound of ``threshold(power)`` over all cells of one profile, cheaply.

        Every cell's training cells are ``n_train`` distinct cells of the profile, so their
        ``rank``-th smallest is at least the profile's ``rank``-th smallest, and (for
        non-negative power) their mean at least the mean of the profile's ``n_train``
        smallest. One partition of the profile instead of one per cell; cells at or below
        ``floor`` need no CFAR statistic.

        Parameters
        ----------
        power : numpy.ndarray, shape (n_bins,)
            One power profile.

        Returns
        -------
        float
            The bound (``-inf`` if it is undefined, e.g. for NaN cells).
        """
        n_train = self.offsets.size
        if self.rank is None:
            smallest = np.partition(power, n_train - 1)[:n_train]
            if smallest.min() < 0:  # sums with cancellation: no cheap rounding margin
                return -math.inf
            # the margin covers the rounding of two sums of n_train non-negative terms
            bound = self.alpha * float(smallest.mean()) * (1.0 - 1e-12)
        else:
            bound = self.alpha * float(np.partition(power, self.rank - 1)[self.rank - 1])
        return bound if bound == bound else -math.inf

    def floors(self, powers: np.ndarray) -> np.ndarray:
        """:meth:`floor` of each row of ``powers`` (B, n_bins) at once, shape (B,)."""
        if self.rank is None:  # the margin test of floor() is per row: one call each
            return np.array([self.floor(p) for p in powers])
        bound = self.alpha * np.partition(powers, self.rank - 1, axis=-1)[:, self.rank - 1]
        bound[np.isnan(bound)] = -math.inf
        return bound

    def _statistic(self, cells: np.ndarray) -> np.ndarray:
        """``alpha`` times the training statistic along the last axis of ``cells``."""
        if self.rank is None:
            return self.alpha * cells.mean(axis=-1)
        return self.alpha * np.partition(cells, self.rank - 1, axis=-1)[..., self.rank - 1]


class Detections(NamedTuple):
    """Result of :meth:`Detector.detect`, one entry per reported peak, range ascending."""

    bin: np.ndarray
    delta: np.ndarray
    range_m: np.ndarray
    power_db: np.ndarray


class Detector:
    """CFAR detection with sub-bin interpolation on a :class:`RangePlan`'s spectra.

    Parameters
    ----------
    range_plan : RangePlan
        Gives the bins and looks, the window kernel, the zero padding and the axis.
    pfa : float, optional
        CFAR false-alarm probability per range cell. Default 1e-6.
    cfar : {"os", "ca"}, optional
        CFAR statistic. Default ``"os"``.
    guard_cells, train_cells, train_spacing, os_rank :
        CFAR geometry (see :class:`Cfar`).
    sidelobe_margin_db : float or None, optional
        Drop peaks within this margin of a stronger peak's sidelobe envelope. Default 6.
    min_range_m, max_range_m : float, optional
        Report only peaks in this range interval. Default: the whole axis.
    max_targets : int, optional
        Keep only the strongest peaks. Default: all.
    dac_spur_screen : bool, optional
        Also drop peaks within ``sidelobe_margin_db`` of a stronger peak's DAC-quantisation
        spurs, known from the range plan's ``processing_freq_hz`` (:mod:`hil.processing.spurs`).
        Default True.
    """

    def __init__(self, range_plan: RangePlan, *, pfa: float = 1e-6, cfar: str = "os", guard_cells: int = 2,
                 train_cells: int = 8, train_spacing: int = 2, os_rank: int | None = None,
                 sidelobe_margin_db: float | None = 6.0, min_range_m: float = 0.0, max_range_m: float | None = None,
                 max_targets: int | None = None, dac_spur_screen: bool = True) -> None:
        self.range_plan = range_plan
        self.cfar = Cfar(range_plan.n_fft, n_looks=range_plan.n_chirps, method=cfar, pfa=pfa,
                         guard_cells=guard_cells, train_cells=train_cells, train_spacing=train_spacing,
                         os_rank=os_rank, zero_pad=range_plan.zero_pad)
        upper = np.inf if max_range_m is None else float(max_range_m)
        if not float(min_range_m) < upper:
            raise ConfigError(f"min_range_m = {min_range_m!r} must be below max_range_m = {max_range_m!r}")
        if max_targets is not None and (isinstance(max_targets, bool) or max_targets < 1):
            raise ConfigError(f"max_targets = {max_targets!r} must be None or an integer >= 1")
        self.min_range_m = float(min_range_m)
        self.max_range_m = upper
        self.max_targets = max_targets
        self.sidelobe_margin_db = sidelobe_margin_db
        self._margin_factor = None if sidelobe_margin_db is None else 10.0 ** (sidelobe_margin_db / 10.0)
        # Spurs of the schedule's DAC-quantised frequency grid (hil.processing.spurs), per unit delay.
        rp = range_plan
        freq = getattr(rp, "processing_freq_hz", None) if dac_spur_screen else None
        self._spur = None if freq is None else grid_spur_spectrum(freq, rp.window, rp.n_fft,
                                                                  spread=max(1, int(round(rp.zero_pad))))

    @staticmethod
    def integrate(spectrum: np.ndarray) -> np.ndarray:
        """Non-coherent integration: mean ``|X|^2`` over chirps (axis -2), float64.

        The real and imaginary parts are read as one interleaved real array (no complex
        temporaries). Squares are summed in the spectrum's precision over groups of at most
        8 chirps, and the group sums in float64: for complex64 the relative error is about
        1e-7 at most (typically 4e-8), below the FFT's own, at the speed of a
        single-precision pass.
        """
        x = np.ascontiguousarray(spectrum)
        if x.dtype.kind != "c":
            x = x.astype(np.complex128)
        n_chirps = x.shape[-2]
        group = _chirp_group(n_chirps)
        pairs = x.view(x.real.dtype)  # (..., n_chirps, 2 n_bins): re, im, re, im, ...
        pairs = pairs.reshape(*x.shape[:-2], n_chirps // group, group, pairs.shape[-1])
        partial = np.einsum("...gck,...gck->...gk", pairs, pairs)
        sums = np.add.reduce(partial, axis=-2, dtype=np.float64)
        power = np.add(sums[..., 0::2], sums[..., 1::2])
        power *= 1.0 / n_chirps
        return power

    def _sidelobe_mask(self, position: np.ndarray, bin_power: np.ndarray, level: np.ndarray,
                       rows: np.ndarray | None = None) -> np.ndarray:
        """Keep-mask: False for peaks explained by a stronger peak's sidelobes (of the same
        profile, ``rows`` labelling the profile of each peak when several are tested at once)."""
        if self.sidelobe_margin_db is None or position.size < 2:
            return np.ones(position.size, dtype=bool)
        half = self.range_plan.n_fft / 2
        gap = position - position[:, None]  # [i, j]: from peak i to peak j, wrapped to +-half
        gap += half
        gap %= 2 * half
        gap -= half
        leak = self.range_plan.kernel.sidelobe_envelope(gap)
        leak *= leak
        if self._spur is not None:  # plus the known DAC spurs of a peak at delay 2 R / c
            tau = 2.0 * position * self.range_plan.bin_m / C
            spur = self._spur[np.rint(gap).astype(np.int64) % self.range_plan.n_fft] * (2 * np.pi * tau[:, None])
            leak += spur * spur
        stronger = level[:, None]
        leak *= stronger
        leak *= self._margin_factor
        hidden = stronger > level  # row i stronger than column j ...
        hidden &= bin_power < leak  # ... and j within i's sidelobe envelope
        if rows is not None:
            hidden &= rows[:, None] == rows  # ... of the same profile
        return ~np.logical_or.reduce(hidden, axis=0)

    def peaks(self, power: np.ndarray) -> Detections:
        """Detect targets in one integrated power profile (the threshold only where needed).

        Equal to ``detect(power)[0]``: a cell is reported only if it is a local maximum
        above the threshold, so the CFAR statistic is evaluated only at the local maxima
        above :meth:`Cfar.floor`.

        Parameters
        ----------
        power : numpy.ndarray, shape (n_fft,)
            Output of :meth:`integrate`.

        Returns
        -------
        Detections
            Interpolated peaks above the CFAR threshold, range ascending.
        """
        p = np.asarray(power)
        ring = np.concatenate((p[-1:], p, p[:1]))  # circular neighbours without np.roll
        centre = ring[1:-1]
        is_max = centre > ring[:-2]
        is_max &= centre >= ring[2:]
        is_max &= centre > self.cfar.floor(p)  # exact screen: leaves a few cells for the CFAR statistic
        candidates = is_max.nonzero()[0]
        bins = candidates[p[candidates] > self.cfar.threshold_at(p, candidates)]
        return self._report(p, bins)

    def peaks_many(self, powers: np.ndarray) -> list[Detections]:
        """:meth:`peaks` of each row of ``powers`` (B, n_fft), with one screen for all.

        The local maxima, the :meth:`Cfar.floor` screen and the CFAR statistic of the
        candidates are computed for the whole stack at once (the same numbers as row by
        row); each row's peaks are then reported as by :meth:`peaks`.
        """
        p = np.asarray(powers)
        rows, cells, ring = self._maxima_many(p)
        if rows.size:
            threshold = self.cfar._statistic(p[rows[:, None], self.cfar._index[cells]])
            hit = p[rows, cells] > threshold
            rows, cells = rows[hit], cells[hit]
        if self.max_targets is not None or rows.size == 0:  # per-row limits: row by row
            ends = np.searchsorted(rows, np.arange(p.shape[0] + 1))  # rows ascending: one slice each
            return [self._report(p[b], cells[ends[b]:ends[b + 1]]) for b in range(p.shape[0])]
        return self._report_rows(p, ring, rows, cells)

    def local_maxima_many(self, powers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cells) of the local maxima of each row of ``powers`` (B, n_fft; circular
        neighbours) above the row's :meth:`Cfar.floor`: the candidates :meth:`peaks_many`
        puts to the CFAR statistic, row ascending."""
        rows, cells, _ = self._maxima_many(np.asarray(powers))
        return rows, cells

    def _maxima_many(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`local_maxima_many` and the padded ring it was found on."""
        ring = np.concatenate((p[:, -1:], p, p[:, :1]), axis=1)  # circular neighbours without np.roll
        centre = ring[:, 1:-1]
        is_max = centre > ring[:, :-2]
        is_max &= centre >= ring[:, 2:]
        is_max &= centre > self.cfar.floors(p)[:, None]
        rows, cells = is_max.nonzero()
        return rows, cells, ring

    def _report_rows(self, p: np.ndarray, ring: np.ndarray, rows: np.ndarray, bins: np.ndarray) -> list[Detections]:
        """:meth:`_report` of every row's peaks at once (no ``max_targets``): one sub-bin
        interpolation and one sidelobe test, peaks of different rows never hiding each other."""
        n = p.shape[1]
        # the ring rows hold each profile's circular neighbours: no wrap across rows
        delta, scallop_db = self.range_plan.kernel.sub_bin(ring.reshape(-1), rows * (n + 2) + bins + 1)
        position = np.mod(bins + delta, self.range_plan.n_fft)
        bin_power = p[rows, bins]
        level = bin_power / 10.0 ** (scallop_db / 10.0)
        range_m = position * self.range_plan.bin_m
        keep = range_m >= self.min_range_m
        keep &= range_m <= self.max_range_m
        if self.sidelobe_margin_db is not None and bins.size > 1:
            keep &= self._sidelobe_mask(position, bin_power, level, rows)
        chosen = keep.nonzero()[0]
        chosen = chosen[np.lexsort((range_m[chosen], rows[chosen]))]  # by row, then range (stable)
        ends = rows[chosen].searchsorted(np.arange(p.shape[0] + 1))
        power_db = 10.0 * np.log10(level[chosen])
        bins, delta, range_m = bins[chosen], delta[chosen], range_m[chosen]
        return [Detections(bins[a:b], delta[a:b], range_m[a:b], power_db[a:b]) for a, b in zip(ends[:-1], ends[1:])]

    def detect(self, power: np.ndarray) -> tuple[Detections, np.ndarray]:
        """Detect targets in one integrated power profile.

        Parameters
        ----------
        power : numpy.ndarray, shape (n_fft,)
            Output of :meth:`integrate`.

        Returns
        -------
        detections : Detections
            Interpolated peaks above the CFAR threshold, range ascending.
        threshold : numpy.ndarray, shape (n_fft,)
            The CFAR threshold (same units as ``power``).
        """
        return self.peaks(power), self.cfar.threshold(power)

    def report(self, power: np.ndarray, bins: np.ndarray) -> Detections:
        """Interpolate, clean (range limits, sidelobes, DAC spurs) and order peaks found elsewhere.

        For methods that pick their own candidate ``bins`` (local maxima above their own
        threshold) in a ``power`` profile of this plan's axis.
        """
        return self._report(power, bins)

    def _report(self, power: np.ndarray, bins: np.ndarray) -> Detections:
        """Interpolate, clean and order the peaks at ``bins`` (above threshold, ascending)."""
        if bins.size == 0:  # the usual noise-only frame
            empty = np.zeros(0)
            return Detections(bins, empty, empty.copy(), empty.copy())
        delta, scallop_db = self.range_plan.kernel.sub_bin(power, bins)
        position = np.mod(bins + delta, self.range_plan.n_fft)
        bin_power = power[bins]
        level = bin_power / 10.0 ** (scallop_db / 10.0)  # scalloping-corrected |A|^2
        range_m = position * self.range_plan.bin_m
        keep = range_m >= self.min_range_m
        keep &= range_m <= self.max_range_m
        if self.sidelobe_margin_db is not None and bins.size > 1:  # all peaks may hide sidelobes
            keep &= self._sidelobe_mask(position, bin_power, level)
        chosen = keep.nonzero()[0]
        if self.max_targets is not None and chosen.size > self.max_targets:
            chosen = chosen[np.sort(np.argsort(level[chosen])[::-1][: self.max_targets])]
        if chosen.size > 1:
            chosen = chosen[np.argsort(range_m[chosen], kind="stable")]
        return Detections(bins[chosen], delta[chosen], range_m[chosen], 10.0 * np.log10(level[chosen]))
