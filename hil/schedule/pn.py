"""Pseudo-random step orders from linear-feedback shift registers (US 8,232,914, claim 7).

Generated, not typed in: the feedback polynomial of each degree is the first primitive
one found by running the register (period ``2**m - 1``); the Gold pair is that M-sequence
and its decimation by ``q = 2**k + 1`` (``k = 1`` for odd ``m``, ``k = (m + 2) / 2`` for
``m = 2 mod 4``: a preferred pair, three-valued cross-correlation).

:func:`step_order` turns a binary sequence into a permutation of ``0 .. n-1``: the
``m``-bit words ``w_p = sum_i b[p + i] 2**i`` at positions ``p = 0 .. n-1`` ranked
(ties by position). For an M-sequence the words are the register's states, all distinct,
so the order is the register's state walk with the states above ``n`` skipped.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from hil.errors import ConfigError

__all__ = ["primitive_taps", "m_sequence", "gold_sequence", "step_order", "pn_order", "PseudoRandomOrder"]

_MAX_DEGREE = 20


def _check_degree(degree: int, where: str) -> None:
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or not 2 <= degree <= _MAX_DEGREE:
        raise ConfigError(f"{where} = {degree!r} must be an integer in 2..{_MAX_DEGREE}")


def _run(degree: int, taps: int, state: int, n: int) -> np.ndarray:
    """Output bits of a Fibonacci LFSR (``taps`` bit ``i`` = x^(i+1) term) for ``n`` clocks."""
    out = np.empty(n, dtype=np.uint8)
    mask = (1 << degree) - 1
    for i in range(n):
        out[i] = state & 1
        fb = bin(state & taps).count("1") & 1
        state = ((state >> 1) | (fb << (degree - 1))) & mask
    return out


def _period(degree: int, taps: int) -> int:
    """Period of the register from state 1 (0 if it never returns)."""
    mask = (1 << degree) - 1
    state, start = 1, 1
    for n in range(1, (1 << degree) + 1):
        fb = bin(state & taps).count("1") & 1
        state = ((state >> 1) | (fb << (degree - 1))) & mask
        if state == start:
            return n
    return 0


@functools.lru_cache(maxsize=None)
def primitive_taps(degree: int) -> int:
    """Tap mask of the first primitive feedback polynomial of ``degree`` (searched, cached)."""
    _check_degree(degree, "lfsr_degree")
    full = (1 << degree) - 1
    for taps in range(1, 1 << degree):
        if taps & 1 and _period(degree, taps) == full:  # x^0 term needed for a full period
            return taps
    raise ConfigError(f"no primitive polynomial of degree {degree} found")  # cannot happen


def m_sequence(degree: int, seed: int = 1) -> np.ndarray:
    """One period (``2**degree - 1`` bits, uint8) of the M-sequence of ``degree``.

    Parameters
    ----------
    degree : int
        Register length ``m``, 2..20.
    seed : int, optional
        Initial register state, ``1 .. 2**m - 1`` (a cyclic shift of the sequence).
    """
    _check_degree(degree, "lfsr_degree")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 1 <= seed < (1 << degree):
        raise ConfigError(f"lfsr_seed = {seed!r} must be an integer in 1..{(1 << degree) - 1} (degree {degree})")
    return _run(degree, primitive_taps(degree), int(seed), (1 << degree) - 1)


def gold_sequence(degree: int, seed: int = 1, shift: int = 0) -> np.ndarray:
    """One period of a Gold sequence: ``u XOR roll(v, -shift)``, ``v`` the preferred decimation of ``u``.

    Raises
    ------
    ConfigError
        For ``degree`` a multiple of 4 (no preferred pair) or a bad seed.
    """
    _check_degree(degree, "lfsr_degree")
    if degree % 4 == 0:
        raise ConfigError(f"lfsr_degree = {degree} is a multiple of 4: Gold codes have no preferred pair there")
    u = m_sequence(degree, seed)
    n = u.size
    k = 1 if degree % 2 else (degree + 2) // 2
    q = (1 << k) + 1
    if math.gcd(q, n) != 1:  # a preferred decimation is coprime to the period
        raise ConfigError(f"Gold decimation {q} is not coprime to 2**{degree} - 1")
    v = u[(q * np.arange(n)) % n]
    return u ^ np.roll(v, -int(shift))


def step_order(bits: np.ndarray, degree: int, n: int) -> np.ndarray:
    """Permutation of ``0 .. n-1`` ranking the ``degree``-bit words of ``bits`` at positions ``0 .. n-1``.

    Returns
    -------
    numpy.ndarray of int64, shape (n,)
        ``order[p]``: the step index sent at position ``p``.
    """
    b = np.asarray(bits, dtype=np.int64)
    if n > b.size:
        raise ConfigError(f"steps = {n} exceeds the sequence period {b.size} (raise lfsr_degree)")
    idx = (np.arange(n)[:, None] + np.arange(degree)) % b.size
    words = b[idx] @ (1 << np.arange(degree, dtype=np.int64))
    order = np.empty(n, dtype=np.int64)
    order[np.argsort(words, kind="stable")] = np.arange(n)
    return order


def pn_order(n: int, *, code: str = "m_sequence", degree: int = 0, seed: int = 1, shift: int = 0) -> np.ndarray:
    """Pseudo-random order of ``n`` steps (``degree`` 0: the smallest with ``2**m - 1 >= n``)."""
    if degree == 0:
        degree = max(2, math.ceil(math.log2(n + 1)))
        if code == "gold" and degree % 4 == 0:
            degree += 1
    if code == "m_sequence":
        bits = m_sequence(degree, seed)
    elif code == "gold":
        bits = gold_sequence(degree, seed, shift)
    else:
        raise ConfigError(f"code = {code!r} must be 'm_sequence' or 'gold'")
    return step_order(bits, degree, n)


class PseudoRandomOrder:
    """Mixin of the waveform kinds whose steps go out in an LFSR order (``pn_stepped``,
    ``dual_cw_random``): their fields ``steps``, ``code``, ``lfsr_degree``, ``lfsr_seed``
    and ``gold_shift`` are checked and turned into the stored pattern here, once."""

    def _check_order_fields(self) -> None:
        """Validate the order's fields (call from ``__post_init__`` after ``steps``)."""
        self._choice("code", ("m_sequence", "gold"))  # type: ignore[attr-defined]
        self._int("lfsr_degree", 0, 20)  # type: ignore[attr-defined]
        self._int("lfsr_seed", 1)  # type: ignore[attr-defined]
        self._int("gold_shift", 0)  # type: ignore[attr-defined]
        try:
            self.order()
        except ConfigError as exc:
            raise self._fail("lfsr_degree", self.lfsr_degree, str(exc)) from None  # type: ignore[attr-defined]

    def order(self) -> np.ndarray:
        """The stored pattern: step index sent at each position of a sweep."""
        return pn_order(self.steps, code=self.code, degree=self.lfsr_degree,  # type: ignore[attr-defined]
                        seed=self.lfsr_seed, shift=self.gold_shift)  # type: ignore[attr-defined]
