"""Signal processing: numpy arrays and a schedule in, target lists out (never a device).

Compile once per schedule, run per frame::

    plan = ProcessingPlan(schedule, pfa=1e-6)
    targets = plan.process(iq, frame_index)      # rows of TARGET_DTYPE
    plan.last_profile                            # range axis, spectra, power, threshold
"""

from hil.processing.detect import Cfar, Detections, Detector, ca_cfar_alpha, os_cfar_alpha
from hil.processing.range import RangePlan, WindowKernel
from hil.processing.targets import TARGET_DTYPE, ProcessingPlan, RangeProfile, make_targets

__all__ = [
    "TARGET_DTYPE",
    "make_targets",
    "RangePlan",
    "WindowKernel",
    "ca_cfar_alpha",
    "os_cfar_alpha",
    "Cfar",
    "Detections",
    "Detector",
    "RangeProfile",
    "ProcessingPlan",
]
