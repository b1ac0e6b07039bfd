"""Nonlinear state error feedback (Eq. 8) and the ADRC control law ``u_A`` (Eq. 10).

NLSEF: ``u0 = -fhan(e1, c e2, r, h1)`` with ``e1 = v1 - z1``, ``e2 = v2 - z2``.  In fhan's
linear zone this is the PD law ``u0 = e1/h1**2 + (2 c / h1) e2``; kind ``"linear"`` uses
``u0 = kp e1 + kd e2`` directly (linear ADRC: ``kp = ωc², kd = 2 ωc``).

ADRC of order ``n`` feeds back ``e1..en`` (:func:`nlsef_n`): kind ``"linear"``
``u0 = kp e1 [+ kd e2 [+ kdd e3]]``; kind ``"fal"`` Han's combination
``u0 = Σ g_i fal(e_i, α_i, δ)`` with ``g_i = k_i δ^(1−α_i)``, which equals the linear law
for ``|e_i| ≤ δ`` (order 1: ``u0 = g1 fal(e1, α1, δ)``).

Control law:

* ``"paper"`` (the paper's files select it): ``u_A = u0 - g0 b0DC z3``.  The paper's
  GA-tuned product ``g0 b0DC`` equals ``1/b0`` to 1e-4, the zero-offset condition for an
  ESO fed ``b0 u_A``.
* ``"textbook"`` (the configuration's default): ``u_A = (u0 - z3) / b0``.
"""

from __future__ import annotations

from .._jit import jit
from .han import fal_scaled, fhan

FHAN = 0
LINEAR = 1
FAL = 2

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
def nlsef_n(kind: int, order: int, e1: float, e2: float, e3: float, k1: float, k2: float,
            k3: float, a1: float, a2: float, a3: float, delta: float, dp1: float,
            dp2: float, dp3: float) -> float:
    """Feedback ``u0`` on ``e1..e_order`` for kinds ``LINEAR`` and ``FAL``.

    ``k*`` are the linear(-zone) gains; for ``FAL`` the caller passes ``k_i δ^(1−α_i)``
    and ``dp_i = δ^(1−α_i)`` (computed once per run), so that ``g_i fal(e_i)`` is
    ``k_i e_i`` inside the linear zone.
    """
    if kind == FAL:
        u0 = k1 * fal_scaled(e1, a1, delta, dp1)
        if order >= 2:
            u0 += k2 * fal_scaled(e2, a2, delta, dp2)
        if order == 3:
            u0 += k3 * fal_scaled(e3, a3, delta, dp3)
        return u0
    if order == 1:
        return k1 * e1
    if order == 2:
        return k1 * e1 + k2 * e2
    return k1 * e1 + k2 * e2 + k3 * e3


@jit
def control_law(kind: int, u0: float, z3: float, b0: float, g0: float, b0dc: float) -> float:
    """ADRC output ``u_A`` before predictor and TDE terms (see module docstring)."""
    if kind == LAW_PAPER:
        return u0 - g0 * b0dc * z3
    return (u0 - z3) / b0
