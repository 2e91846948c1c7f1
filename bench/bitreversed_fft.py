"""Rearrangement cost saved by sending the frequencies in bit-reversed order (claim 5).

Side by side in one run, per frame shape (sweeps x steps), complex64, best of
``--repeat`` timings of ``--number`` calls each:

- ``arrival_radix2_us``: samples as they arrive in the bitreversed kind — window (in
  arrival order) and the in-place radix-2 DIT FFT, no sample moved
  (:func:`hil.processing.radix2.fft_bitreversed_input`);
- ``rearrange_radix2_us``: the same samples arriving in natural step order (a stepped
  sweep) — the bit-reversal gather the DIT FFT needs first, then the same window and FFT;
- ``rearrange_scipy_us``: a permuted arrival rearranged to step order then scipy.fft (what
  ``RangePlan.spectrum`` does for ``pn_stepped``).

``saved_us`` = rearrange_radix2 - arrival_radix2 (the rearrangement step alone) and
``saved_fraction`` = saved / rearrange_radix2. The last line is one JSON object.

Usage: ``python bench/bitreversed_fft.py [--repeat 7] [--number 200]``
"""
from __future__ import annotations

import argparse
import json
import timeit

import numpy as np
import scipy.fft

from hil.processing.radix2 import bit_reverse_permutation, fft_bitreversed_input

SHAPES = [(8, 128), (32, 256), (128, 256), (16, 1024)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--number", type=int, default=200)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    rows = []
    for sweeps, n in SHAPES:
        br = bit_reverse_permutation(n)
        w = np.hanning(n).astype(np.float32)
        w /= w.sum()
        w_arrival = w[br].astype(np.complex64)
        s = (rng.standard_normal((sweeps, n)) + 1j * rng.standard_normal((sweeps, n))).astype(np.complex64)
        x_arrival = np.ascontiguousarray(s[:, br])  # bitreversed kind: step br[p] at position p
        x_natural = s  # stepped kind: step p at position p
        buf = np.empty_like(s)

        def arrival() -> None:
            np.multiply(x_arrival, w_arrival, out=buf)
            fft_bitreversed_input(buf, overwrite_x=True)

        def rearrange_radix2() -> None:
            np.take(x_natural, br, axis=1, out=buf)  # the rearrangement step
            np.multiply(buf, w_arrival, out=buf)
            fft_bitreversed_input(buf, overwrite_x=True)

        def rearrange_scipy() -> None:
            np.take(x_arrival, br, axis=1, out=buf)  # permuted arrival -> step order
            np.multiply(buf, w, out=buf)
            scipy.fft.fft(buf, axis=-1, overwrite_x=True, workers=1)

        ref = scipy.fft.fft(s * w, axis=-1)  # all three compute this (checked once)
        for fn in (arrival, rearrange_radix2):
            fn()
            assert np.allclose(buf, ref, atol=1e-5), fn.__name__
        rearrange_scipy()
        t = {}
        for name, fn in (("arrival_radix2_us", arrival), ("rearrange_radix2_us", rearrange_radix2),
                         ("rearrange_scipy_us", rearrange_scipy)):
            t[name] = min(timeit.repeat(fn, repeat=args.repeat, number=args.number)) / args.number * 1e6
        saved = t["rearrange_radix2_us"] - t["arrival_radix2_us"]
        rows.append({"sweeps": sweeps, "steps": n, **t, "saved_us": saved,
                     "saved_fraction": saved / t["rearrange_radix2_us"]})
    print(f"{'shape':>10s} {'arrival':>10s} {'rearr+r2':>10s} {'rearr+scipy':>12s} {'saved':>8s} {'saved %':>8s}  (us/frame)")
    for r in rows:
        print(f"{r['sweeps']:4d}x{r['steps']:<5d} {r['arrival_radix2_us']:10.1f} {r['rearrange_radix2_us']:10.1f} "
              f"{r['rearrange_scipy_us']:12.1f} {r['saved_us']:8.1f} {100 * r['saved_fraction']:7.1f}%")
    print(json.dumps({"shapes": [{k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()} for r in rows]}))


if __name__ == "__main__":
    main()
