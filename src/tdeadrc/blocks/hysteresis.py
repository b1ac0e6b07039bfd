"""Duhem backlash-like hysteresis (Eqs. 1-2 of the paper; Su et al., IEEE TAC 2000).

.. math::
    \\frac{dw}{dt} = \\gamma \\left|\\frac{dv}{dt}\\right| (\\alpha v - w) + \\beta \\frac{dv}{dt},
    \\qquad \\gamma > 0,\\; \\alpha > \\beta

The model is rate-independent, so it is integrated in the input ``v`` rather than in time.
The exact update (default) solves the ODE in ``v`` over one input increment; the Euler
update is the first-order version.  :func:`duhem_closed_form` evaluates the paper's
closed form (Eq. 2) on a monotone segment and is the reference for the tests.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit

#: method codes used by the compiled loop
EXACT = 0
EULER = 1


@jit
def duhem_exact(w: float, v_old: float, v_new: float, gamma: float, alpha: float,
                beta: float) -> float:
    """Exact Duhem update for an input step ``v_old -> v_new``.

    With :math:`q = w - \\alpha v`, :math:`\\Delta = v_{new} - v_{old}`, :math:`s = \\mathrm{sign}\\,\\Delta`:

    .. math::
        q' = q\\,e^{-\\gamma|\\Delta|} + \\frac{\\beta - \\alpha}{\\gamma s}\\left(1 - e^{-\\gamma|\\Delta|}\\right),
        \\qquad w' = \\alpha v_{new} + q'

    Parameters
    ----------
    w : float
        Hysteresis output before the step (same unit as ``v``).
    v_old, v_new : float
        Input before and after the step.
    gamma, alpha, beta : float
        Duhem parameters (``gamma > 0``, ``alpha > beta``).

    Returns
    -------
    float
        Hysteresis output after the step; unchanged when ``v_new == v_old``.
    """
    dv = v_new - v_old
    if dv == 0.0:
        return w
    s = 1.0 if dv > 0.0 else -1.0
    decay = math.exp(-gamma * abs(dv))
    q = (w - alpha * v_old) * decay + (beta - alpha) / (gamma * s) * (1.0 - decay)
    return alpha * v_new + q


@jit
def duhem_euler(w: float, v_old: float, v_new: float, gamma: float, alpha: float,
                beta: float) -> float:
    """First-order (Euler-in-``v``) Duhem update: ``w + γ|Δ|(α v_old − w) + β Δ``."""
    dv = v_new - v_old
    return w + gamma * abs(dv) * (alpha * v_old - w) + beta * dv


@jit
def duhem_step(method: int, w: float, v_old: float, v_new: float, gamma: float,
               alpha: float, beta: float) -> float:
    """Dispatch to :func:`duhem_exact` (``method == EXACT``) or :func:`duhem_euler`."""
    if method == EXACT:
        return duhem_exact(w, v_old, v_new, gamma, alpha, beta)
    return duhem_euler(w, v_old, v_new, gamma, alpha, beta)


@jit
def _duhem_path(v: np.ndarray, w0: float, gamma: float, alpha: float, beta: float,
                method: int, out: np.ndarray) -> None:
    w = w0
    out[0] = w
    for k in range(1, v.shape[0]):
        w = duhem_step(method, w, v[k - 1], v[k], gamma, alpha, beta)
        out[k] = w


def duhem_response(v: np.ndarray, gamma: float, alpha: float, beta: float, w0: float = 0.0,
                   method: str = "exact") -> np.ndarray:
    """Hysteresis output along a sampled input path.

    Parameters
    ----------
    v : ndarray
        Input samples (any unit); ``v[0]`` is the initial input ``v0``.
    gamma, alpha, beta : float
        Duhem parameters.
    w0 : float
        Initial output.
    method : {"exact", "euler"}
        Update rule, see :func:`duhem_exact` and :func:`duhem_euler`.

    Returns
    -------
    ndarray
        ``w`` at every sample of ``v``.
    """
    v = np.ascontiguousarray(v, dtype=np.float64)
    out = np.empty_like(v)
    _duhem_path(v, float(w0), float(gamma), float(alpha), float(beta),
                EXACT if method == "exact" else EULER, out)
    return out


def duhem_closed_form(v: float, v0: float, w0: float, gamma: float, alpha: float,
                      beta: float) -> float:
    """Closed-form Duhem output on a monotone segment from ``(v0, w0)`` to ``v`` (Eq. 2).

    .. math::
        w(v) = \\alpha v + (w_0 - \\alpha v_0) e^{-\\gamma (v - v_0) s}
              + e^{-\\gamma v s} \\int_{v_0}^{v} (\\beta - \\alpha) e^{\\gamma \\varepsilon s} d\\varepsilon

    with ``s = sign(v - v0)``.  The integral is evaluated by adaptive quadrature, so this
    is an independent check of :func:`duhem_exact`.
    """
    from scipy import integrate

    if v == v0:
        return w0
    s = 1.0 if v > v0 else -1.0
    integral, _ = integrate.quad(lambda eps: (beta - alpha) * math.exp(gamma * (eps - v) * s),
                                 v0, v, epsabs=1e-14, epsrel=1e-13)
    return alpha * v + (w0 - alpha * v0) * math.exp(-gamma * (v - v0) * s) + integral
