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


@jit
def eso1_step(z1: float, z2: float, y_meas: float, u_in: float, dt: float, beta1: float,
              beta2: float, b0: float) -> tuple[float, float]:
    """One explicit-Euler step of the linear 2-state ESO of first-order ADRC.

    ``ż1 = z2 + b0 u − β1 (z1 − y)``, ``ż2 = −β2 (z1 − y)``: ``z1`` tracks the output and
    ``z2`` the total disturbance of ``ẏ = f + b0 u``.
    """
    e = z1 - y_meas
    return z1 + dt * (z2 - beta1 * e + b0 * u_in), z2 + dt * (-beta2 * e)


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
