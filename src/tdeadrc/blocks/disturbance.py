"""External disturbances.

Time-only signals (step, square, sine, seeded Gaussian noise) are sampled on the run's
grid before the loop starts and added at the plant input (after the hysteresis) or to the
measured output.  The state-dependent part of the paper's Eq. 26,

.. math::
    d_1(x, t) = 0.2\\,e^{\\cos x_2} + 0.1\\,u + 0.2\\,\\mathrm{sign}(\\sin(\\pi t / 8)),

is evaluated inside the loop (:func:`state_disturbance`); its square-wave term is the
time-only ``square`` signal with amplitude 0.2 and period 16 s.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit


def signal_samples(kind: str, t: np.ndarray, amplitude: float = 1.0, t_start: float = 0.0,
                   t_end: float = math.inf, period: float = 1.0, frequency: float = 1.0,
                   phase: float = 0.0, offset: float = 0.0, std: float = 1.0,
                   seed: int = 0) -> np.ndarray:
    """Sample one time-only signal on the grid ``t`` [s]; zero outside ``[t_start, t_end)``.

    Notes
    -----
    The kinds, each plus ``offset``:

    ==========  ==========================================================================
    ``step``    ``amplitude``
    ``square``  ``amplitude · sign(sin(2π (t − t_start) / period + phase))`` (Eq. 26's term)
    ``sine``    ``amplitude · sin(2π frequency (t − t_start) + phase)`` (frequency in Hz)
    ``noise``   Gaussian, standard deviation ``std``, from ``numpy.random.default_rng(seed)``
    ==========  ==========================================================================
    """
    tau = t - t_start
    if kind == "step":
        s = np.full_like(t, amplitude)
    elif kind == "square":
        s = amplitude * np.sign(np.sin(2.0 * np.pi * tau / period + phase))
    elif kind == "sine":
        s = amplitude * np.sin(2.0 * np.pi * frequency * tau + phase)
    elif kind == "noise":
        s = np.random.default_rng(seed).normal(0.0, std, size=t.shape)
    else:
        raise ValueError(f"disturbance kind = {kind!r}: must be step, square, sine or noise")
    s = s + offset
    active = (t >= t_start) & (t < t_end)
    return np.where(active, s, 0.0)


@jit
def state_disturbance(x: np.ndarray, state_index: int, exp_cos_gain: float, u: float,
                      control_gain: float) -> float:
    """State- and control-dependent input disturbance ``a e^{cos x_i} + b u`` (Eq. 26)."""
    return exp_cos_gain * math.exp(math.cos(x[state_index])) + control_gain * u
