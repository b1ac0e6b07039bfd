"""Third-order extended state observer with delayed input (Eq. 9, Zhao & Gao 2014).

.. math::
    e = z_1 - y_m,\\quad
    \\dot z_1 = z_2 - \\beta_{01} e,\\quad
    \\dot z_2 = z_3 - \\beta_{02}\\,\\mathrm{fal}(e, a_2, \\delta) + b_0 u_A(t - \\tau_d),\\quad
    \\dot z_3 = -\\beta_{03}\\,\\mathrm{fal}(e, a_3, \\delta)

``y_m`` is the measured output (ADRC-DI) or the predicted output ``ŷ`` (PESO-ADRC);
``τd`` is the *design* delay, which need not equal the plant's.  Integrated by explicit
Euler at the loop step.  The nonlinear ESO uses ``a2 = 0.5, a3 = 0.25``; the linear
(bandwidth-parameterised) ESO is the same observer with ``a2 = a3 = 1`` and
``β = (3ωo, 3ωo², ωo³)`` (:func:`linear_eso_gains`).

ADRC of order ``n`` (``y⁽ⁿ⁾ = f + b0 u`` instead of ``ÿ``) has an ESO of ``n + 1`` states:
``ż_i = z_{i+1} − β_i fal(e, a_i, δ)`` for ``i ≤ n`` (``a_1 = 1``), ``b0 u`` entering the
equation of ``z_n``, and ``ż_{n+1} = −β_{n+1} fal(e, a_{n+1}, δ)``.  Order 1 is
:func:`eso1_step` (``z2`` the total disturbance), order 2 :func:`eso_step`, order 3
:func:`eso3_step` (``z4`` the total disturbance, exponent ``a4`` on its equation).  The
bandwidth gains are the binomial coefficients of ``(s + ωo)^(n+1)``
(:func:`linear_eso_gains_n`).
"""

from __future__ import annotations

import numpy as np

from .._jit import jit
from .han import fal_scaled

#: ESO input selector: ``b0 u_A(t - τd)`` (paper) or the total applied control delayed by τd
INPUT_UA = 0
INPUT_APPLIED = 1


def linear_eso_gains(omega_o: float) -> tuple[float, float, float]:
    """Bandwidth parameterisation (Gao 2003): all observer poles at ``-ωo`` [rad/s].

    Returns ``(3 ωo, 3 ωo², ωo³)``.
    """
    return 3.0 * omega_o, 3.0 * omega_o**2, omega_o**3


def linear_eso1_gains(omega_o: float) -> tuple[float, float]:
    """First-order ADRC's 2-state ESO with both poles at ``-ωo``: ``(2 ωo, ωo²)``."""
    return 2.0 * omega_o, omega_o**2


def linear_eso_gains_n(omega_o: float, order: int) -> tuple[float, ...]:
    """Gains of the ``order + 1``-state linear ESO, all poles at ``-ωo`` [rad/s].

    ``β_i = C(n+1, i) ωo^i`` (the coefficients of ``(s + ωo)^(n+1)``): order 1
    ``(2ωo, ωo²)``, order 2 ``(3ωo, 3ωo², ωo³)``, order 3 ``(4ωo, 6ωo², 4ωo³, ωo⁴)``.
    """
    if order == 1:
        return linear_eso1_gains(omega_o)
    if order == 2:
        return linear_eso_gains(omega_o)
    return 4.0 * omega_o, 6.0 * omega_o**2, 4.0 * omega_o**3, omega_o**4


@jit
def eso1_step(z1: float, z2: float, y_meas: float, u_in: float, dt: float, beta1: float,
              beta2: float, b0: float, a2: float, delta: float,
              delta_pow2: float) -> tuple[float, float]:
    """One explicit-Euler step of the 2-state ESO of first-order ADRC.

    ``ż1 = z2 + b0 u − β1 e``, ``ż2 = −β2 fal(e, a2, δ)`` with ``e = z1 − y``: ``z1``
    tracks the output and ``z2`` the total disturbance of ``ẏ = f + b0 u``.  With
    ``a2 = 1`` (and ``delta_pow2 = delta ** (1 - a2) = 1``) fal is the identity and this
    is the linear ESO.
    """
    e = z1 - y_meas
    return (z1 + dt * (z2 - beta1 * e + b0 * u_in),
            z2 + dt * (-beta2 * fal_scaled(e, a2, delta, delta_pow2)))


@jit
def eso3_step(z1: float, z2: float, z3: float, z4: float, y_meas: float, u_in: float,
              dt: float, beta01: float, beta02: float, beta03: float, beta04: float,
              a2: float, a3: float, a4: float, delta: float, b0: float, delta_pow2: float,
              delta_pow3: float, delta_pow4: float) -> tuple[float, float, float, float]:
    """One explicit-Euler step of the 4-state ESO of third-order ADRC.

    ``ż1 = z2 − β1 e``, ``ż2 = z3 − β2 fal(e, a2)``, ``ż3 = z4 − β3 fal(e, a3) + b0 u``,
    ``ż4 = −β4 fal(e, a4)`` with ``e = z1 − y``: ``z1..z3`` track ``y, ẏ, ÿ`` and ``z4``
    the total disturbance of ``y⁽³⁾ = f + b0 u``.  Exponents 1 give the linear ESO;
    ``delta_pow*`` are ``delta ** (1 - a*)``.  Other arguments as :func:`eso_step`.
    """
    e = z1 - y_meas
    d1 = z2 - beta01 * e
    d2 = z3 - beta02 * fal_scaled(e, a2, delta, delta_pow2)
    d3 = z4 - beta03 * fal_scaled(e, a3, delta, delta_pow3) + b0 * u_in
    d4 = -beta04 * fal_scaled(e, a4, delta, delta_pow4)
    return z1 + dt * d1, z2 + dt * d2, z3 + dt * d3, z4 + dt * d4


@jit
def eso_step(z1: float, z2: float, z3: float, y_meas: float, u_in: float, dt: float,
             beta01: float, beta02: float, beta03: float, a2: float, a3: float,
             delta: float, b0: float, delta_pow2: float,
             delta_pow3: float) -> tuple[float, float, float]:
    """One explicit-Euler step of the ESO; returns the new ``(z1, z2, z3)``.

    The state is passed and returned as scalars (not an array updated in place) so that
    it stays in registers across the steps of the compiled loop.

    Parameters
    ----------
    z1, z2, z3 : float
        Observer state: output, its derivative, extended (total disturbance) state.
    y_meas : float
        Output the observer tracks (``y`` or ``ŷ``).
    u_in : float
        Control input the observer is fed (``u_A(t - τd)`` by default).
    dt : float
        Step in seconds.
    beta01, beta02, beta03 : float
        Observer gains.
    a2, a3 : float
        fal exponents (0.5, 0.25 nonlinear; 1, 1 linear).
    delta : float
        fal's linear-zone half-width.
    b0 : float
        Input gain estimate.
    delta_pow2, delta_pow3 : float
        ``delta ** (1 - a2)`` and ``delta ** (1 - a3)``, computed once per run.
    """
    e = z1 - y_meas
    d1 = z2 - beta01 * e
    d2 = z3 - beta02 * fal_scaled(e, a2, delta, delta_pow2) + b0 * u_in
    d3 = -beta03 * fal_scaled(e, a3, delta, delta_pow3)
    return z1 + dt * d1, z2 + dt * d2, z3 + dt * d3
