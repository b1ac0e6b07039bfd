"""Time-delay estimation (Eqs. 15-20).

Paper law (non-recursive), added to the ADRC output:

.. math::
    \\hat\\zeta(t) = u_A(t - L) - \\eta\\,\\ddot y(t - L)

TDE-ADRC applies ``u_m = u_A + ζ̂`` (Eq. 18), TDE-PESO-ADRC ``u = u_A − δ̂ + ζ̂`` (Eq. 20).
With the paper's ``η = 0.001`` the ``η ÿ`` term is tiny, so the law mostly adds a copy of
``u_A`` one sample old that the ESO never sees: the loop gain roughly doubles.

``ÿ`` is either the backward second difference of the measured output,
``(y[j] − 2y[j−1] + y[j−2]) / dt²`` at ``j = k − L/dt`` (default), or the ESO's estimate
``z3 + b0 u_A(t − τd)``.

For ADRC of order ``n`` the law uses the ``n``-th derivative ``y⁽ⁿ⁾`` in place of ``ÿ``:
the ``n``-th backward difference (:func:`yn_backward`) or the ESO's
``z_{n+1} + b0 u_A(t − τd)``.

Classical time-delay control (Hsia 1990; Youcef-Toumi & Ito 1990) is offered too: the
controller output is ``u(t) = u(t − L) + η (u0(t) − ÿ(t − L))``, recursive in the total
applied control; the ESO's ``z3`` and the predictor's ``δ̂`` are then not used for
compensation (the ESO still runs).
"""

from __future__ import annotations

import numpy as np

from .._jit import jit
from .delay import ring_read

OFF = 0
PAPER = 1
CLASSICAL = 2

YDD_MEASURED = 0
YDD_ESO = 1


@jit
def ydd_backward(y_ring: np.ndarray, k: int, lag: int, dt: float) -> float:
    """Second backward difference of ``y`` at step ``k − lag`` (zero before ``t = 0``)."""
    y0 = ring_read(y_ring, k, lag)
    y1 = ring_read(y_ring, k, lag + 1)
    y2 = ring_read(y_ring, k, lag + 2)
    return (y0 - 2.0 * y1 + y2) / (dt * dt)


@jit
def yn_backward(y_ring: np.ndarray, k: int, lag: int, dt: float, order: int) -> float:
    """``order``-th backward difference of ``y`` at step ``k − lag`` (order 1, 2 or 3).

    ``(y0 − y1)/dt``, :func:`ydd_backward`, ``(y0 − 3y1 + 3y2 − y3)/dt³`` with
    ``y_j = y[k − lag − j]`` (zero before ``t = 0``).
    """
    if order == 2:
        return ydd_backward(y_ring, k, lag, dt)
    y0 = ring_read(y_ring, k, lag)
    y1 = ring_read(y_ring, k, lag + 1)
    if order == 1:
        return (y0 - y1) / dt
    y2 = ring_read(y_ring, k, lag + 2)
    y3 = ring_read(y_ring, k, lag + 3)
    return (y0 - 3.0 * y1 + 3.0 * y2 - y3) / (dt * dt * dt)


@jit
def tde_estimate(u_lag: float, ydd_lag: float, eta: float) -> float:
    """``ζ̂ = u(t − L) − η ÿ(t − L)`` (Eqs. 15-16)."""
    return u_lag - eta * ydd_lag
