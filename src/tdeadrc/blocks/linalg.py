"""Linear algebra shared by the plant and the predictor observer: exact ZOH discretisation
and small compiled kernels.

They are written as explicit loops, in one fixed summation order, so that two blocks fed
the same matrices and inputs produce the same floating-point numbers (the nominal
PESO-ADRC invariant relies on it).
"""

from __future__ import annotations

import numpy as np
from scipy import linalg

from .._jit import jit


@jit
def affine_step(Phi: np.ndarray, x: np.ndarray, G1: np.ndarray, u1: float, G2: np.ndarray,
                u2: float, out: np.ndarray) -> None:
    """``out = Phi @ x + G1 u1 + G2 u2`` with a fixed summation order (``out`` may not alias ``x``)."""
    n = x.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += Phi[i, j] * x[j]
        acc += G1[i] * u1
        acc += G2[i] * u2
        out[i] = acc


@jit
def dot(c: np.ndarray, x: np.ndarray) -> float:
    """``c @ x`` with a fixed summation order."""
    acc = 0.0
    for i in range(x.shape[0]):
        acc += c[i] * x[i]
    return acc


@jit
def affine_step_at(Phi: np.ndarray, G1: np.ndarray, G2: np.ndarray, s: int, x: np.ndarray,
                   u1: float, u2: float, out: np.ndarray) -> None:
    """:func:`affine_step` on the ``s``-th matrices of stacked tables ``Phi[s], G1[s], G2[s]``.

    Indexing the stacks directly (instead of slicing out views) keeps the hot loop free of
    per-step array bookkeeping.
    """
    n = x.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += Phi[s, i, j] * x[j]
        acc += G1[s, i] * u1
        acc += G2[s, i] * u2
        out[i] = acc


@jit
def dot_at(c: np.ndarray, s: int, x: np.ndarray) -> float:
    """``c[s] @ x`` with the same summation order as :func:`dot`."""
    acc = 0.0
    for i in range(x.shape[0]):
        acc += c[s, i] * x[i]
    return acc


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation ``(e^{A dt}, ∫₀^dt e^{As} ds B)``.

    Uses one matrix exponential of the block matrix ``[[A, B], [0, 0]] dt`` (Van Loan).
    """
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A
    M[:n, n] = B
    E = linalg.expm(M * dt)
    return np.ascontiguousarray(E[:n, :n]), np.ascontiguousarray(E[:n, n])
