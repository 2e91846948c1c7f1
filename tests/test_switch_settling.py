"""The RF switch settle check across the frame wrap (last tick -> first tick of the next frame).

Frames repeat back to back, so the ticks before a frame's first element change are
governed by the previous frame's last change. These cases are the ones only that
wrap-around reasoning decides (the within-frame cases are in test_acquisition.py).
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from hil.bench import check_switch_settling
from hil.errors import ConfigError

SETTLE_S = 2e-6  # with 1 us ticks and a 0.6 us gate delay: a sample needs 2 clear ticks before it


def ticks(element, mask):
    return SimpleNamespace(tick_period_s=1e-6, gate_delay_s=0.6e-6,
                           element=np.array(element, np.uint8), sample_mask=np.array(mask, bool))


def test_only_the_previous_frames_last_switch_is_too_close_to_the_first_sample():
    # Changes at ticks 4 and 7, each followed by closed ticks inside the frame; tick 7
    # goes back to element 0, so tick 0 of the next frame (same element, no change there)
    # is sampled 1.6 us after the change at tick 7 of the previous frame.
    with pytest.raises(ConfigError, match=r"tick 0 comes 1.6e-06 s after the RF switch changed element at tick 7"):
        check_switch_settling(ticks([0, 0, 0, 0, 1, 1, 1, 0], [1, 1, 1, 1, 0, 0, 1, 0]), SETTLE_S, source="<t>")


def test_a_last_switch_two_ticks_before_the_wrap_has_settled_by_the_first_sample():
    # The last change is at tick 6: tick 0 of the next frame is 2.6 us after it, which is
    # enough; a check that assumed a change right at the frame boundary would refuse this.
    check_switch_settling(ticks([0, 0, 0, 0, 1, 1, 0, 0], [1, 1, 1, 1, 0, 0, 0, 0]), SETTLE_S, source="<t>")
    # One tick later it is too close again.
    with pytest.raises(ConfigError, match=r"tick 0 comes 1.6e-06 s after .* at tick 7"):
        check_switch_settling(ticks([0, 0, 0, 0, 1, 1, 1, 0], [1, 1, 1, 1, 0, 0, 0, 0]), SETTLE_S, source="<t>")
