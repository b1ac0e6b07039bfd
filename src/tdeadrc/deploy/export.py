"""Linear controllers as discrete state-space models, for analysis in other tools.

:func:`to_statespace` returns a ``control.StateSpace(A, B, C, D, dt)`` with inputs
``(r, y)`` and output ``u`` for a controller that is linear as configured: no tracking
differentiator (``td.kind = "none"``), linear state feedback, linear ESO, no actuator
limits (LADRC, TDE-LADRC, PESO structures set up that way, and PID, SP-PID, FSP-PID
without limits).

The matrices are read off the controller sample itself
(:func:`tdeadrc.sim.controller.controller_step`, through :func:`tdeadrc.deploy.realtime.rt_step`):
the sample is affine in its state and inputs, so stepping it once from each unit state and
unit input, far from the start of the run, gives the columns of ``[A B; C D]``.  The state
is the controller's own: ESO and predictor states and every ring-buffer entry in lag
coordinates (the entry ``j`` samples back), so delays appear as exact shift chains; the
model is not reduced (``control.minreal`` does that if wanted).
"""

from __future__ import annotations

import numpy as np

from ..blocks import nlsef as nlsef_mod
from ..blocks import td as td_mod
from ..scenario.config import ConfigError, Controller, Scenario
from ..sim.controller import STATE_NAMES
from ..sim.controller import ADRC
from ..sim.layout import F_A2, F_A3, I_NLSEF, I_PID, I_REFD, I_SAT, I_TD
from .realtime import RealTimeController, rt_step

_NS = len(STATE_NAMES)


def _check_linear(rt: RealTimeController) -> None:
    name = rt.controller.name
    if rt.ip[I_SAT] != 0:
        raise ConfigError(f"controllers.{name}.saturation.enabled = true: actuator limits "
                          "are nonlinear; disable them for a linear model")
    if rt.ip[I_REFD] != 0:
        raise ConfigError("reference.derivatives = 'profile': the model (r, y) -> u has no "
                          "inputs for dr/dt and d2r/dt2; use reference.derivatives = 'td'")
    if rt.ip[I_PID] != ADRC:
        return  # PID, SP-PID, FSP-PID: linear as long as nothing limits them
    if rt.ip[I_TD] != td_mod.NONE:
        raise ConfigError(f"controllers.{name}.td.kind = 'han': the tracking differentiator "
                          "is nonlinear (fhan); set td.kind = 'none' for a linear model")
    if rt.ip[I_NLSEF] != nlsef_mod.LINEAR:
        raise ConfigError(f"controllers.{name}.nlsef.kind = 'fhan': nonlinear state feedback "
                          "has no state-space model; use nlsef.kind = 'linear'")
    if rt.fp[F_A2] != 1.0 or rt.fp[F_A3] != 1.0:
        raise ConfigError(f"controllers.{name}.eso.kind = 'nonlinear': fal makes the ESO "
                          "nonlinear; use eso.kind = 'linear'")


def to_statespace(scenario: Scenario, controller: str | Controller):
    """The controller ``(r, y) → u`` as a discrete ``control.StateSpace`` with ``dt`` [s].

    Raises
    ------
    ConfigError
        When a block of the controller is nonlinear as configured (the message names it).
    """
    import control

    rt = RealTimeController(scenario, controller)
    _check_linear(rt)
    m = rt.pred.shape[1]
    offs = rt.offs
    sizes = np.diff(offs)
    k0 = int(1 << 30)            # far from the start: no "zero before t = 0" reads
    n_ring = int(offs[-1])
    n = _NS + m + n_ring
    out = np.zeros(6)

    def load(vec: np.ndarray) -> None:
        rt.state[:] = 0.0
        rt.state[:_NS + m] = vec[:_NS + m]
        rt.rings[:] = 0.0
        for q in range(len(sizes)):
            size = int(sizes[q])
            for j in range(size):
                rt.rings[offs[q] + ((k0 - 1 - j) & (size - 1))] = vec[_NS + m + offs[q] + j]

    def read() -> np.ndarray:
        v = np.zeros(n)
        v[:_NS + m] = rt.state[:_NS + m]
        for q in range(len(sizes)):
            size = int(sizes[q])
            for j in range(size):
                v[_NS + m + offs[q] + j] = rt.rings[offs[q] + ((k0 - j) & (size - 1))]
        return v

    def step(vec: np.ndarray, r: float, y: float) -> tuple[np.ndarray, float]:
        load(vec)
        rt_step(rt.fp, rt.ip, rt.pred, rt.state, rt.rings, rt.offs, k0, r, 0.0, 0.0, y, False,
                0.0, out)
        return read(), float(out[0])

    A = np.zeros((n, n))
    C = np.zeros((1, n))
    for i in range(n):
        e = np.zeros(n)
        e[i] = 1.0
        A[:, i], C[0, i] = step(e, 0.0, 0.0)
    B = np.zeros((n, 2))
    D = np.zeros((1, 2))
    zero = np.zeros(n)
    B[:, 0], D[0, 0] = step(zero, 1.0, 0.0)
    B[:, 1], D[0, 1] = step(zero, 0.0, 1.0)
    rt.reset()
    return control.ss(A, B, C, D, rt.dt, inputs=["r", "y"], outputs=["u"])


__all__ = ["to_statespace"]
