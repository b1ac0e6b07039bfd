"""Extended state predictor observer (ESPO) of PESO-ADRC (Eqs. 12-13).

The ESPO predicts the plant output across the design delay ``τd`` and estimates the
input-side disturbance ``δ̂`` that PESO-ADRC subtracts from ``u_A`` (``u_P = u_A − δ̂``).

Model-based form (default), extended state ``d̂`` in input units:

.. math::
    \\dot{\\hat x} = A\\hat x + B(u + \\hat d) + L_x (y - \\hat y),\\quad
    \\dot{\\hat d} = l_d (y - \\hat y),\\quad
    \\hat y(t) = C\\hat x(t - \\tau_d),\\quad \\hat\\delta = \\hat d

With the exact nominal model it predicts ``ŷ ≡ y`` and ``δ̂ ≡ 0``, so PESO-ADRC equals
ADRC with delayed input when nothing disturbs the plant.

Model-free form: ``z1' = z2 + 3ωe ε``, ``z2' = z3 + b0 u + 3ωe² ε``, ``z3' = ωe³ ε`` with
``ε = y − z1(t − τd)``, ``ŷ = z1(t − τd)``, ``δ̂ = z3 / b0``.

Both are linear, so the loop runs either one as ``ξ⁺ = Φ ξ + Γu u + Γi (y − ŷ)``,
``ŷ = c·ξ(t − τd)``, ``δ̂ = g·ξ`` (:class:`PredictorMatrices`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy import linalg

from .linalg import zoh


class StateSpaceModel(Protocol):
    """What the predictor needs of a plant model (e.g. :class:`tdeadrc.plants.lti.LTIPlant`)."""

    A: np.ndarray   # (n, n)
    B: np.ndarray   # (n,)
    C: np.ndarray   # (n,)

INPUT_UP = 0
INPUT_APPLIED = 1


def ackermann_observer(A: np.ndarray, C: np.ndarray, poles_poly: np.ndarray) -> np.ndarray:
    """Observer gain ``L`` with ``char(A − L C) = poles_poly`` (Ackermann's formula).

    Parameters
    ----------
    A : ndarray, shape (m, m)
    C : ndarray, shape (m,)
    poles_poly : ndarray, shape (m + 1,)
        Desired characteristic polynomial, highest power first (monic).

    Raises
    ------
    ValueError
        If ``(A, C)`` is not observable.
    """
    m = A.shape[0]
    with np.errstate(all="ignore"):
        O = np.vstack([C @ np.linalg.matrix_power(A, i) for i in range(m)])
    if not np.isfinite(O).all():
        # LAPACK would print to the terminal about the non-finite entries, then fail
        raise ValueError("espo: the observability matrix of the model overflows; its "
                         "entries are too large to place the predictor gains")
    if np.linalg.matrix_rank(O) < m:
        raise ValueError("espo: the augmented model (A, C) is not observable; "
                         "the predictor gains cannot be placed")
    phi = np.zeros_like(A)
    for coeff in poles_poly:
        phi = phi @ A + coeff * np.eye(m)
    e_last = np.zeros(m)
    e_last[-1] = 1.0
    return phi @ np.linalg.solve(O, e_last)


def model_based_gains(plant: StateSpaceModel, omega_e: float) -> np.ndarray:
    """Gains ``(Lx, ld)`` placing all poles of ``[[A, B], [0, 0]] − L [C, 0]`` at ``−ωe``.

    For ``G = 2/(s²+3s+2)``: ``(6, 25, 13.5)`` at ``ωe = 3`` and ``(9, 46, 32)`` at ``ωe = 4``.
    """
    Aa, _, Ca = _augmented(plant)
    m = Aa.shape[0]
    poly = np.array([math.comb(m, i) * omega_e**i for i in range(m + 1)])
    return ackermann_observer(Aa, Ca, poly)


def _augmented(plant: StateSpaceModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = plant.order
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n] = plant.A
    Aa[:n, n] = plant.B
    Ba = np.zeros(n + 1)
    Ba[:n] = plant.B
    Ca = np.zeros(n + 1)
    Ca[:n] = plant.C
    return Aa, Ba, Ca


def continuous(kind: str, omega_e: float, b0: float, model: StateSpaceModel | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Continuous-time predictor ``ξ̇ = Φ ξ + Γu u + Γi (y − c·ξ(t − τd))``, ``δ̂ = g·ξ``.

    Parameters
    ----------
    kind : {"model", "model_free"}
        Model-based (augmented nominal plant, ``model`` required) or model-free (a linear ESO
        on ``b0/s²``).
    omega_e : float
        Observer bandwidth [rad/s]; every pole at ``−ωe``.
    b0 : float
        Input gain of the model-free form.

    Returns
    -------
    Phi, Gu, Gi, c, g : ndarray
        State matrix, input column, innovation gains, output row, disturbance row.
    """
    if kind == "model_free":
        Phi = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
        return (Phi, np.array([0.0, b0, 0.0]),
                np.array([3.0 * omega_e, 3.0 * omega_e**2, omega_e**3]),
                np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0 / b0]))
    if model is None:
        raise ValueError("espo: the model-based predictor needs a nominal model")
    Aa, Ba, Ca = _augmented(model)
    g = np.zeros(model.order + 1)
    g[-1] = 1.0
    return Aa, Ba, model_based_gains(model, omega_e), Ca, g


@dataclass
class PredictorMatrices:
    """Discrete predictor observer in the layout the compiled loop reads.

    ``ξ⁺ = Phi ξ + Gu u + Gi (y − ŷ)``, ``ŷ = c · ξ(t − τd)``, ``δ̂ = g · ξ``.
    """

    Phi: np.ndarray
    Gu: np.ndarray
    Gi: np.ndarray
    c: np.ndarray
    g: np.ndarray
    gains: np.ndarray

    @classmethod
    def empty(cls) -> "PredictorMatrices":
        z = np.zeros(1)
        return cls(np.zeros((1, 1)), z, z.copy(), z.copy(), z.copy(), z.copy())


def model_based(plant: StateSpaceModel, omega_e: float, dt: float, discretization: str = "zoh",
                plant_zoh: tuple[np.ndarray, np.ndarray] | None = None) -> PredictorMatrices:
    """Discretise the model-based ESPO for ``plant`` (the nominal model).

    ``"zoh"``: the ``x̂`` equation is integrated exactly with ``u + d̂`` and the innovation
    held over the step (so its state matrices are the plant's own ZOH matrices, which makes
    the nominal prediction exact to the last bit); ``d̂`` by Euler.  ``"euler"``: explicit
    Euler for everything.  ``plant_zoh`` passes already computed ``(Ad, Bd)`` so both blocks
    share the very same numbers.
    """
    n = plant.order
    L = model_based_gains(plant, omega_e)
    Lx, ld = L[:n], L[n]
    Aa, Ba, Ca = _augmented(plant)
    if discretization == "euler":
        Phi = np.eye(n + 1) + dt * Aa
        Gu = dt * Ba
        Gi = dt * L
    elif discretization == "zoh":
        Ad, Bd = plant_zoh if plant_zoh is not None else zoh(plant.A, plant.B, dt)
        _, Gx = _zoh_matrix(plant.A, Lx[:, None], dt)
        Phi = np.eye(n + 1)
        Phi[:n, :n] = Ad
        Phi[:n, n] = Bd
        Gu = np.zeros(n + 1)
        Gu[:n] = Bd
        Gi = np.zeros(n + 1)
        Gi[:n] = Gx[:, 0]
        Gi[n] = dt * ld
    else:
        raise ValueError(f"espo.discretization = {discretization!r}: must be 'zoh' or 'euler'")
    g = np.zeros(n + 1)
    g[n] = 1.0
    return PredictorMatrices(np.ascontiguousarray(Phi), Gu, Gi, Ca, g, L)


def model_free(b0: float, omega_e: float, dt: float,
               discretization: str = "zoh") -> PredictorMatrices:
    """Discretise the model-free ESPO (a linear ESO on ``b0/s²`` with a delayed output)."""
    Aa, Ba, L, c, g = continuous("model_free", omega_e, b0)
    if discretization == "euler":
        Phi, Gu, Gi = np.eye(3) + dt * Aa, dt * Ba, dt * L
    elif discretization == "zoh":
        Phi, G = _zoh_matrix(Aa, np.column_stack([Ba, L]), dt)
        Gu, Gi = G[:, 0].copy(), G[:, 1].copy()
    else:
        raise ValueError(f"espo.discretization = {discretization!r}: must be 'zoh' or 'euler'")
    return PredictorMatrices(np.ascontiguousarray(Phi), Gu, Gi, c, g, L)


def _zoh_matrix(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = linalg.expm(M * dt)
    return E[:n, :n], np.ascontiguousarray(E[:n, n:])
