"""Smith predictor and filtered Smith predictor around a primary PID.

The primary controller (:mod:`tdeadrc.blocks.pid`) is fed, instead of the measured ``y``,
the *predicted* output

.. math::
    y_p = G_m u + F_r(s)\\,\\bigl(y - G_m e^{-\\theta_m s} u\\bigr)

where ``G_m`` is the delay-free internal model, ``θm`` its delay and ``F_r`` the
robustness filter: ``F_r = 1`` for the Smith predictor (SP), and for Normey-Rico's
filtered Smith predictor (FSP) ``F_r(s) = (λ s + 1)/(T_f s + 1)`` (unit static gain, so
disturbances are still rejected without offset; ``T_f`` trades robustness to delay
mismatch for disturbance-rejection speed, ``λ`` is an optional lead that can cancel a slow
model pole).  With a nominal model (``G_m e^{-θm s}`` = plant) the prediction error is
zero and the loop behaves as the delay-free loop delayed by ``θm``.

Discretisation at the step ``h``, sample ``k``:

* model: exact zero-order hold, like the plant (:func:`tdeadrc.blocks.linalg.zoh`),
  ``x_{m,k+1} = Φ x_{m,k} + Γ v_k`` fed with the *applied* control ``v_k`` (so actuator
  limits do not create a prediction error), ``y_{m,k} = C x_{m,k}``;
* delay: an integer-sample ring buffer, ``n = θm / h`` samples;
* filter: backward Euler, as the PID's derivative filter,
  ``x_{f,k} = (T_f x_{f,k−1} + h ε_k)/(T_f + h)`` with ``ε_k = y_k − y_{m,k−n}``, and
  ``y_{p,k} = y_{m,k} + (λ/T_f) ε_k + (1 − λ/T_f) x_{f,k}`` (SP: ``y_{p,k} = y_{m,k} + ε_k``).

The model, its delay line and the filter run in the same summation order as the plant, so a
nominal model reproduces the plant's output to the last bit.
"""

from __future__ import annotations

import numpy as np

from .._jit import jit
from .espo import PredictorMatrices
from .linalg import zoh


def model_matrices(A: np.ndarray, B: np.ndarray, C: np.ndarray, dt: float,
                   plant_zoh: tuple[np.ndarray, np.ndarray] | None = None
                   ) -> PredictorMatrices:
    """The internal model in the predictor-matrix layout the compiled loop reads.

    ``Phi, Gu`` are the ZOH matrices of ``(A, B)`` at ``dt`` (or ``plant_zoh`` when given,
    so a nominal model shares the plant's very numbers), ``c = C``; the innovation and
    disturbance columns ``Gi, g`` are zero (the Smith model runs open loop).
    """
    A = np.atleast_2d(np.asarray(A, float))
    n = A.shape[0]
    if plant_zoh is not None:
        Phi, Gu = (np.ascontiguousarray(m, dtype=float) for m in plant_zoh)
    else:
        Phi, Gu = zoh(A, np.asarray(B, float).reshape(n), dt)
    z = np.zeros(n)
    return PredictorMatrices(Phi, Gu, z.copy(), np.ascontiguousarray(C, dtype=float).reshape(n),
                             z.copy(), z.copy())


@jit
def predicted_output(y_model: float, err: float, xf_prev: float, filtered: bool, tf: float,
                     lead_ratio: float, h: float, inv: float) -> tuple[float, float]:
    """``(y_p, x_f)``: the fed-back prediction and the new filter state (see module)."""
    if filtered:
        xf = (tf * xf_prev + h * err) * inv
        return y_model + (lead_ratio * err + (1.0 - lead_ratio) * xf), xf
    return y_model + err, 0.0


__all__ = ["model_matrices", "predicted_output"]
