"""Nonlinear state error feedback (Eq. 8) and the ADRC control law ``u_A`` (Eq. 10).

NLSEF: ``u0 = -fhan(e1, c e2, r, h1)`` with ``e1 = v1 - z1``, ``e2 = v2 - z2``.  In fhan's
linear zone this is the PD law ``u0 = e1/h1**2 + (2 c / h1) e2``; kind ``"linear"`` uses
``u0 = kp e1 + kd e2`` directly (linear ADRC: ``kp = ωc², kd = 2 ωc``).

Control law:

* ``"paper"`` (the paper's files select it): ``u_A = u0 - g0 b0DC z3``.  The paper's
  GA-tuned product ``g0 b0DC`` equals ``1/b0`` to 1e-4, the zero-offset condition for an
  ESO fed ``b0 u_A``.
* ``"textbook"`` (the configuration's default): ``u_A = (u0 - z3) / b0``.
"""

from __future__ import annotations

from .._jit import jit
from .han import fhan

FHAN = 0
LINEAR = 1

LAW_PAPER = 0
LAW_TEXTBOOK = 1


@jit
def nlsef(kind: int, e1: float, e2: float, c: float, r: float, h1: float, kp: float,
          kd: float) -> float:
    """Feedback ``u0`` from the tracking errors (see module docstring)."""
    if kind == FHAN:
        return -fhan(e1, c * e2, r, h1)
    return kp * e1 + kd * e2


@jit
def control_law(kind: int, u0: float, z3: float, b0: float, g0: float, b0dc: float) -> float:
    """ADRC output ``u_A`` before predictor and TDE terms (see module docstring)."""
    if kind == LAW_PAPER:
        return u0 - g0 * b0dc * z3
    return (u0 - z3) / b0
