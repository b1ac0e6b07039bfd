"""Third-order extended state observer with delayed input (Eq. 9, Zhao & Gao 2014).

.. math::
    e = z_1 - y_m,\\quad
    \\dot z_1 = z_2 - \\beta_{01} e,\\quad
    \\dot z_2 = z_3 - \\beta_{02}\\,\\mathrm{fal}(e, a_2, \\delta) + b_0 u_A(t - \\tau_d),\\quad
    \\dot z_3 = -\\beta_{03}\\,\\mathrm{fal}(e, a_3, \\delta)

``y_m`` is the measured output (ADRC-DI) or the predicted output ``ŷ`` (PESO-ADRC);
``τd`` is the *design* delay, which need not equal the plant's.  Integrated by explicit
Euler at the controller's sample time ``Ts`` (:func:`eso_step`), or, for the linear ESO,
discretised exactly under a zero-order hold in current-estimator form
(:func:`zoh_gains`, :func:`zoh_correct`, :func:`zoh_predict`).  The nonlinear ESO uses ``a2 = 0.5, a3 = 0.25``; the linear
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

#: discretisation selector (``eso.discretization``)
EULER = 0
ZOH = 1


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


# ---- exact (ZOH) discrete linear ESO, current-estimator form ------------------------------
#
# The linear ESO of order n (n + 1 states: the output, its n − 1 derivatives, the total
# disturbance) is a chain of integrators  ẋ = A x + B b0 u,  y = C x  with A the upper
# shift matrix, B = e_n (the input enters the last derivative) and C = e_1.  Under a
# zero-order hold over Ts its exact discretisation is
#
#     Φ = e^{A Ts},  Φ[i, j] = Ts^(j−i) / (j − i)!  (j ≥ i),   Γ = ∫_0^Ts e^{A s} ds B,
#     Γ[i] = Ts^(n−i) / (n − i)!  (1-based i ≤ n),  Γ[n+1] = 0,
#
# and the current estimator (Franklin, Powell & Workman; Miklosovic & Gao's discrete
# LADRC) is, per sample k,
#
#     correction   x̂_k   = x̂⁻_k + L (y_k − C x̂⁻_k)
#     prediction   x̂⁻_{k+1} = Φ x̂_k + Γ b0 u_k
#
# so that the control of sample k already uses y_k.  Its error obeys
# e_{k+1} = (I − L C) Φ e_k; L puts every eigenvalue of (I − L C) Φ at β = e^{−ωo Ts},
# the image of the continuous design's poles at −ωo.


def zoh_gains(n_states: int, omega_o: float, ts: float) -> tuple[float, ...]:
    """Current-estimator gains ``L`` of the ZOH linear ESO: all poles at ``β = e^{−ωo Ts}``.

    Closed forms (with ``β = e^{−ωo Ts}``), solutions of
    ``det(zI − (I − L C) Φ) = (z − β)^{n_states}``:

    * 2 states (first-order ADRC): ``l1 = 1 − β²``, ``l2 = (1 − β)² / Ts``;
    * 3 states (second-order ADRC): ``l1 = 1 − β³``,
      ``l2 = 3 (1 − β)² (1 + β) / (2 Ts)``, ``l3 = (1 − β)³ / Ts²``.

    Another number of states is placed by Ackermann's formula on the pair ``(Φ, C Φ)``
    (``(I − L C) Φ = Φ − L (C Φ)``): ``L = p(Φ) O⁻¹ e_n`` with ``O`` the rows
    ``C Φ^j``, ``j = 1 … n`` and ``p(z) = (z − β)^n``.

    Parameters
    ----------
    n_states : int
        ESO states (order + 1).
    omega_o : float
        Observer bandwidth ωo [rad/s].
    ts : float
        Controller sample time Ts [s].

    Returns
    -------
    tuple of float
        ``(l1, …, l_n)`` (``l1`` dimensionless, ``l_j`` in 1/s^(j−1)).
    """
    b = float(np.exp(-omega_o * ts))
    if n_states == 2:
        return 1.0 - b * b, (1.0 - b) ** 2 / ts
    if n_states == 3:
        return (1.0 - b ** 3, 1.5 * (1.0 - b) ** 2 * (1.0 + b) / ts, (1.0 - b) ** 3 / ts ** 2)
    phi, _ = zoh_matrices(n_states, ts)
    obs = np.array([np.linalg.matrix_power(phi, j)[0] for j in range(1, n_states + 1)])
    p = np.poly(np.full(n_states, b))          # coefficients of (z − β)^n
    pphi = sum(c * np.linalg.matrix_power(phi, n_states - i) for i, c in enumerate(p))
    e = np.zeros(n_states)
    e[-1] = 1.0
    return tuple(float(v) for v in pphi @ np.linalg.solve(obs, e))


def zoh_matrices(n_states: int, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Φ, Γ)`` of the ZOH linear ESO (see the comment above :func:`zoh_gains`);
    ``Γ`` is the input column without ``b0``."""
    phi = np.zeros((n_states, n_states))
    gam = np.zeros(n_states)
    fact = 1.0
    for d in range(n_states):
        for i in range(n_states - d):
            phi[i, i + d] = ts ** d / fact
        fact *= d + 1
    n = n_states - 1
    fact = 1.0
    for i in range(n - 1, -1, -1):
        fact *= n - i
        gam[i] = ts ** (n - i) / fact
    return phi, gam


@jit
def zoh_correct(z1: float, z2: float, z3: float, y_meas: float, l1: float, l2: float,
                l3: float) -> tuple[float, float, float]:
    """Correction ``x̂ = x̂⁻ + L (y − x̂⁻_1)`` (``l3 = 0`` for the 2-state ESO)."""
    e = y_meas - z1
    return z1 + l1 * e, z2 + l2 * e, z3 + l3 * e


@jit
def zoh_predict(z1: float, z2: float, z3: float, u_in: float, ts: float,
                b0: float) -> tuple[float, float, float]:
    """Prediction ``x̂⁻ = Φ x̂ + Γ b0 u`` of the 3-state ESO (second-order ADRC)."""
    h2 = 0.5 * ts * ts
    bu = b0 * u_in
    return z1 + ts * z2 + h2 * z3 + h2 * bu, z2 + ts * z3 + ts * bu, z3


@jit
def zoh1_predict(z1: float, z2: float, u_in: float, ts: float,
                 b0: float) -> tuple[float, float]:
    """Prediction ``x̂⁻ = Φ x̂ + Γ b0 u`` of the 2-state ESO (first-order ADRC)."""
    return z1 + ts * z2 + ts * b0 * u_in, z2
