"""Exception raised by the simulated RF world.

The ``mocks`` package has no shared exception root yet; the RF world's own error is a
:class:`ValueError` (every failure here is a bad model parameter or a bad table), so code
that catches ``ValueError`` keeps working if a ``mocks`` root is introduced above it.
"""
from __future__ import annotations


class RfModelError(ValueError):
    """A parameter, a tick table or a frame time the RF world cannot simulate.

    The message names the parameter (or table field), the offending value and the limit.
    """
