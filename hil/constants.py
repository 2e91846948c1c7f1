"""Physical constants used across ``hil`` (SI units, see docs/conventions.md)."""

from __future__ import annotations

C: float = 299_792_458.0
"""Speed of light in vacuum, m/s (exact, SI definition)."""

__all__ = ["C"]
