"""The simulated RF world of the mock bench: VCO, scene, beat synthesis and ADC.

Pure computation (numpy/scipy), no I/O: the mock boards feed it their tables and stream
what it returns. Model and formulas: ``docs/simulation.md``.
"""
from __future__ import annotations

from mocks.rf.adc import CI16_FULL_SCALE, ci16_to_complex, quantize_ci16
from mocks.rf.errors import RfModelError
from mocks.rf.iffilter import IfFilter
from mocks.rf.scene import (SPEED_OF_LIGHT, ArrayGeometry, CwInterferer, Interferer,
                            PointTarget)
from mocks.rf.synth import MAX_DELAY_S, FrameSamples, RfWorld, TickTables
from mocks.rf.trajectory import VcoTrajectory
from mocks.rf.vco import VcoModel

__all__ = [
    "CI16_FULL_SCALE", "MAX_DELAY_S", "SPEED_OF_LIGHT", "ArrayGeometry", "CwInterferer",
    "FrameSamples", "IfFilter", "Interferer", "PointTarget", "RfModelError", "RfWorld", "TickTables",
    "VcoModel", "VcoTrajectory", "ci16_to_complex", "quantize_ci16",
]
