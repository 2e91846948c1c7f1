"""Encode one DBC message from physical values, with the layout and scaling cantools parsed.

cantools' ``Message.encode`` is general (multiplexing, choices, per-call checks) and costs
about 10 us per message; the object list encodes three or four per frame. A
:class:`MessagePacker` takes the message's signal definitions once (start bit, length,
byte order, signedness, scale, offset) and then packs a mapping of values with integer
arithmetic: ``raw = round((value - offset) / scale)`` as cantools rounds it, placed at the
signal's bits (big-endian signals in the DBC's Motorola numbering: start bit = the most
significant bit, counted 7..0 within byte 0, 15..8 within byte 1, ...; little-endian: start
bit = the least significant bit). ``tests/test_can_output.py`` holds it to cantools' own
encoding, byte for byte.
"""
from __future__ import annotations

from typing import Any, Mapping

__all__ = ["MessagePacker"]


class MessagePacker:
    """Packs values of one non-multiplexed, integer-signal DBC message (a cantools ``Message``).

    Raises
    ------
    ValueError
        At construction, for a multiplexed message or a float signal (not used here);
        in :meth:`encode`, for a value whose raw code does not fit its signal (naming it).
    """

    def __init__(self, message: Any) -> None:
        self.name = message.name
        self.length = int(message.length)
        self._signals: list[tuple[str, float, float, int, int, int, bool]] = []
        for sig in message.signals:
            if sig.is_multiplexer or sig.multiplexer_ids:
                raise ValueError(f"{message.name}.{sig.name}: multiplexed signals are not supported")
            if sig.conversion.is_float:
                raise ValueError(f"{message.name}.{sig.name}: float signals are not supported")
            n = int(sig.length)
            if sig.byte_order == "big_endian":
                msb = 8 * (sig.start // 8) + (7 - sig.start % 8)  # bit index from byte 0's MSB
                shift, big = 8 * self.length - msb - n, True
            else:
                shift, big = int(sig.start), False
            lo, hi = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if sig.is_signed else (0, (1 << n) - 1)
            self._signals.append((sig.name, float(sig.conversion.scale), float(sig.conversion.offset), shift, lo, hi,
                                  big))
        self._mask = (1 << (8 * self.length)) - 1

    def encode(self, values: Mapping[str, float]) -> bytes:
        """The message's data bytes for ``values`` (every signal's physical value)."""
        big = little = 0
        for name, scale, offset, shift, lo, hi, is_big in self._signals:
            raw = round((values[name] - offset) / scale)
            if raw < lo or raw > hi:
                raise ValueError(f"{self.name}.{name}: value {values[name]!r} gives raw code {raw}, outside {lo}..{hi}")
            raw &= hi if lo == 0 else (hi << 1) | 1  # two's complement of a signed code
            if is_big:
                big |= raw << shift
            else:
                little |= raw << shift
        if little:
            big |= int.from_bytes((little & self._mask).to_bytes(self.length, "little"), "big")
        return big.to_bytes(self.length, "big")
