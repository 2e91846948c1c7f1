"""Seeded byte-level damage on the board's side of a byte-stream link (composition, not inheritance).

Frame-level faults from the config (``[mock.faults.<board>]``) live in
:mod:`mocks.phy.link_faults`; this wrapper damages single bytes, including delimiters,
which the frame-level injector never does.

``FaultyByteEnd(end, ...)`` wraps any :class:`DeviceByteEnd` and damages what the board
sends: single-bit flips and dropped bytes at given rates, from a seeded generator, so a
test sees the same damage on every run. What the host sends is passed through untouched.
"""
from __future__ import annotations

import numpy as np

from mocks.phy.base import DeviceByteEnd


class FaultyByteEnd(DeviceByteEnd):
    """A device end whose transmit path flips bits and drops bytes.

    Parameters
    ----------
    end : DeviceByteEnd
        The real stand-in (pty, USB device end) to wrap.
    seed : int
        Seed of the fault generator.
    bit_error_rate : float
        Probability that any one transmitted bit is flipped.
    byte_drop_rate : float
        Probability that any one transmitted byte is lost.
    """

    def __init__(self, end: DeviceByteEnd, *, seed: int = 1, bit_error_rate: float = 0.0,
                 byte_drop_rate: float = 0.0) -> None:
        for name, rate in (("bit_error_rate", bit_error_rate), ("byte_drop_rate", byte_drop_rate)):
            if not 0.0 <= rate < 1.0:
                raise ValueError(f"{name} = {rate!r} must be in [0, 1)")
        self.end = end
        self.bit_error_rate = bit_error_rate
        self.byte_drop_rate = byte_drop_rate
        self._rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0xFA17,)))
        self.flipped_bits = 0
        self.dropped_bytes = 0

    def write(self, data: bytes) -> bool | None:
        buf = np.frombuffer(data, dtype=np.uint8).copy()
        if self.bit_error_rate and buf.size:
            n_flips = self._rng.binomial(buf.size * 8, self.bit_error_rate)
            if n_flips:
                bits = self._rng.integers(0, buf.size * 8, size=n_flips)
                np.bitwise_xor.at(buf, bits // 8, (1 << (bits % 8)).astype(np.uint8))
                self.flipped_bits += int(n_flips)
        if self.byte_drop_rate and buf.size:
            keep = self._rng.random(buf.size) >= self.byte_drop_rate
            self.dropped_bytes += int(buf.size - keep.sum())
            buf = buf[keep]
        return self.end.write(buf.tobytes())

    def read(self, timeout: float) -> bytes:
        return self.end.read(timeout)

    def close(self) -> None:
        self.end.close()

    def __getattr__(self, name: str):
        # url, port_path, ... of the wrapped end
        return getattr(self.end, name)
