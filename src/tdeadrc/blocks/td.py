"""Tracking differentiator (Eq. 6): a smoothed reference ``v1`` and its derivative ``v2``.

.. math::
    v_1[k+1] = v_1[k] + dt\\,v_2[k],\\qquad
    v_2[k+1] = v_2[k] + dt\\,\\mathrm{fhan}(v_1[k] - v[k], v_2[k], r_0, h_0)

With ``r0 = 100, h0 = 0.1`` and a unit step it stays in fhan's linear zone and acts as
``1/(h0 s + 1)^2``.  Kind ``"none"`` passes the reference through (``v1 = v``, ``v2 = 0``),
as linear ADRC usually does.
"""

from __future__ import annotations

from .._jit import jit
from .han import fhan

HAN = 0
NONE = 1


@jit
def td_accel(kind: int, v1: float, v2: float, ref: float, r0: float, h0: float) -> float:
    """Right-hand side of ``v2``: ``fhan(v1 - ref, v2, r0, h0)`` (0 for kind ``NONE``)."""
    if kind == HAN:
        return fhan(v1 - ref, v2, r0, h0)
    return 0.0
