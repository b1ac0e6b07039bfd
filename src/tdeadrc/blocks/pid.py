"""Discrete parallel PID with setpoint weights, filtered derivative and anti-windup.

Continuous law (parallel, or "ideal non-interacting with independent gains")::

    u = kp (b r − y) + ki ∫ (r − y) dt + kd d/dt [ (c r − y) / (tf s + 1) ]

``b`` and ``c`` are the setpoint weights of the proportional and derivative terms (the
integral term always sees the full error ``e = r − y``, so the steady state is exact);
``tf`` is the time constant of the first-order derivative filter (``tf = 0``: an
unfiltered backward difference).  P, PI and PD controllers are this PID with zero gains.

Discretisation at the step ``h`` (exact equations, sample ``k``):

* derivative, **backward Euler** of the filter ``tf ẋ = e_d − x`` (``e_d = c r − y``),
  ``x_k = (tf x_{k−1} + h e_{d,k}) / (tf + h)``, and
  ``D_k = kd (e_{d,k} − x_k) / tf = kd (e_{d,k} − x_{k−1}) / (tf + h)``;
  i.e. ``D(z) = kd σ / (tf σ + 1)`` with ``σ = (1 − z^{-1}) / h``, stable for every
  ``tf ≥ 0`` and with no ringing (its pole ``tf/(tf + h)`` is in ``[0, 1)``);
* proportional ``P_k = kp (b r_k − y_k)``;
* integral, **forward Euler** (so that ``u_k`` does not wait for its own update):
  ``u_k = P_k + I_k + D_k`` and ``I_{k+1} = I_k + h ki e_k + a_k``.

``a_k`` is the anti-windup term, computed from the command ``u_k`` and what the actuator
got, ``v_k`` (after magnitude and rate limits):

* back-calculation (Åström & Hägglund): ``a_k = (h / tt) (v_k − u_k)``; the integrator
  is pulled back so that ``u`` tracks the limit, which makes leaving saturation bumpless;
* clamping (conditional integration): ``a_k = −h ki e_k`` (the integrator holds) when the
  actuator is limited (``v_k ≠ u_k``) and the error would push it further into the limit
  (``ki e_k`` has the sign of ``u_k − v_k``); otherwise ``a_k = 0``;
* none: ``a_k = 0``.

Samples before ``k = 0`` read as zero (``x_{−1} = 0``, ``I_0 = 0``), as every delay line
of the loop does, so a reference step at ``t = 0`` with ``c ≠ 0`` gives a derivative kick.
"""

from __future__ import annotations

import math

from .._jit import jit

#: anti-windup selector
BACK_CALCULATION = 0
CLAMPING = 1
NO_ANTI_WINDUP = 2


def default_tracking_time(kp: float, ki: float, kd: float) -> float:
    """Åström–Hägglund's tracking time ``tt = √(Ti Td)`` (``Ti`` when ``kd = 0``) [s].

    ``Ti = |kp / ki|`` and ``Td = |kd / kp|``.  Returns ``inf`` (no back-calculation) for
    a controller without integral action, ``nan`` when it cannot be formed (``kp = 0``).
    """
    if ki == 0.0:
        return math.inf
    if kp == 0.0:
        return math.nan
    Ti = abs(kp / ki)
    return math.sqrt(Ti * abs(kd / kp)) if kd != 0.0 else Ti


@jit
def lag_step(x_prev: float, e: float, tf: float, h: float, inv: float) -> float:
    """Backward-Euler step of ``tf ẋ = e − x``: ``(tf x_prev + h e) / (tf + h)``.

    ``inv`` is ``1 / (tf + h)``, computed once per run.
    """
    return (tf * x_prev + h * e) * inv


@jit
def pid_command(kp: float, kd: float, b: float, c: float, inv: float, ref: float,
                y: float, i_term: float, x_prev: float) -> tuple[float, float, float]:
    """``(u_k, e_d,k, D_k)``: the PID command from the integral state and filter memory."""
    ed = c * ref - y
    d_term = kd * (ed - x_prev) * inv
    u = kp * (b * ref - y) + i_term + d_term
    return u, ed, d_term


@jit
def integrator_step(i_term: float, e: float, u: float, v: float, h: float, ki: float,
                    aw_kind: int, aw_gain: float) -> float:
    """``I_{k+1}`` from ``I_k``, the error ``e_k``, the command ``u_k`` and the applied ``v_k``.

    ``aw_gain`` is ``h / tt`` for back-calculation (0: none).
    """
    inc = h * ki * e
    if aw_kind == BACK_CALCULATION:
        return i_term + inc + aw_gain * (v - u)
    if aw_kind == CLAMPING:
        excess = u - v
        if excess != 0.0 and inc * excess > 0.0:
            return i_term
    return i_term + inc


__all__ = ["BACK_CALCULATION", "CLAMPING", "NO_ANTI_WINDUP", "default_tracking_time",
           "lag_step", "pid_command", "integrator_step"]
