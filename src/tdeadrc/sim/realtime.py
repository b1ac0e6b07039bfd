"""A controller that runs outside the simulator, one sample per call.

:func:`realtime` builds a :class:`RealTimeController` from a scenario's controller.  Each
:meth:`~RealTimeController.step` runs :func:`tdeadrc.sim.controller.controller_step` (the
function the closed loop itself is made of) once, on state kept in a few numpy arrays, so
driving the object with the same ``(r, y)`` sequence as a simulation gives the simulation's
``u_sat`` bit for bit.

>>> import tdeadrc
>>> ctrl = tdeadrc.realtime(tdeadrc.load_scenario("paper-4.1"), "TDE-ADRC")
>>> u = ctrl.step(1.0, 0.0)      # reference and measurement of this sample -> actuator value
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from .._jit import jit
from ..scenario.config import ConfigError, Controller, Scenario
from .build import compile_run
from .controller import (ADRC, STATE_NAMES, controller_rings, controller_settings,
                         controller_step,
                         pid_settings, pid_step)
from .layout import F_TS, F_Z01, F_Z02, F_Z03, I_PID

# what one call reports besides the actuator value (layout of the `out` vector)
OUT_NAMES = ("u", "u_sat", "u_A", "y_hat", "delta_hat", "zeta_hat")
_NS = len(STATE_NAMES)


@jit
def _rings_of(buf, offs):
    return (buf[offs[0]:offs[1]], buf[offs[1]:offs[2]], buf[offs[2]:offs[3]],
            buf[offs[3]:offs[4]], buf[offs[4]:offs[5]])


@jit
def rt_step(fp: np.ndarray, ip: np.ndarray, pred: np.ndarray, state: np.ndarray,
            rings: np.ndarray, offs: np.ndarray, k: int, r: float, dr: float, ddr: float,
            y: float, external: bool, u_applied: float, out: np.ndarray) -> float:
    """One controller sample on packed state (the compiled entry for numba users).

    Parameters
    ----------
    fp, ip : ndarray
        Packed settings (:mod:`tdeadrc.sim.layout`).
    pred : ndarray, shape (5, m, m+?)
        Predictor observer packed as rows ``[Phi | Gu | Gi | c | g]`` (see
        :meth:`RealTimeController.arrays`).
    state : ndarray, shape (7 + 2 m,)
        Scalar state (:data:`~tdeadrc.sim.controller.STATE_NAMES`), then ``ξ`` and a
        scratch vector; updated in place.
    rings, offs : ndarray
        The five ring buffers laid end to end and their boundaries.
    k : int
        Sample index.
    r, y : float
        Reference and measured output of this sample.
    dr, ddr : float
        The reference's ``dr/dt`` [unit/s] and ``d²r/dt²`` [unit/s²]; read only when the
        scenario has ``reference.derivatives = "profile"``.
    external, u_applied : bool, float
        Feed the observers ``u_applied`` (the actuator is limited outside).
    out : ndarray, shape (6,)
        Receives :data:`OUT_NAMES`.

    Returns
    -------
    float
        What the actuator gets (``u_sat``; the command itself without limits).
    """
    m = pred.shape[1]
    Phi = pred[0]
    Gu = pred[1, 0]
    Gi = pred[2, 0]
    c = pred[3, 0]
    g = pred[4, 0]
    xi = state[_NS:_NS + m]
    xin = state[_NS + m:_NS + 2 * m]
    y_ring, ua_ring, u_ring, ydd_ring, yh_ring = _rings_of(rings, offs)
    if ip[I_PID] == ADRC:
        f, i = controller_settings(fp, ip)
        (u, va, z1, z2, z3, v1, v2, v_lim, z4, u_a, y_hat, d_hat, zeta, _z1, _z2,
         _z3) = controller_step(f, i, Phi, Gu, Gi, c, g, xi, xin, y_ring, ua_ring, u_ring,
                                ydd_ring, yh_ring, k, r, dr, ddr, y, state[0], state[1],
                                state[2], state[3], state[4], state[5], state[6], external,
                                u_applied)
    else:
        fq, iq = pid_settings(fp, ip)
        (u, va, z1, z2, z3, v1, v2, v_lim, z4, u_a, y_hat, d_hat, zeta, _z1, _z2,
         _z3) = pid_step(fq, iq, Phi, Gu, Gi, c, g, xi, xin, y_ring, ua_ring, u_ring,
                         ydd_ring, yh_ring, k, r, dr, ddr, y, state[0], state[1], state[2],
                         state[3], state[4], state[5], state[6], external, u_applied)
    state[0] = z1
    state[1] = z2
    state[2] = z3
    state[3] = v1
    state[4] = v2
    state[5] = v_lim
    state[6] = z4
    out[0] = u
    out[1] = va
    out[2] = u_a
    out[3] = y_hat
    out[4] = d_hat
    out[5] = zeta
    return va


@jit
def rt_run(fp, ip, pred, state, rings, offs, k0: int, r: np.ndarray, dr: np.ndarray,
           ddr: np.ndarray, y: np.ndarray, u_out: np.ndarray, out: np.ndarray) -> None:
    """:func:`rt_step` over whole traces ``r``, ``dr``, ``ddr``, ``y`` from sample ``k0``;
    ``u_out`` gets the actuator values."""
    for j in range(r.shape[0]):
        u_out[j] = rt_step(fp, ip, pred, state, rings, offs, k0 + j, r[j], dr[j], ddr[j],
                           y[j], False, 0.0, out)


def _pack_predictor(p) -> np.ndarray:
    m = p.Phi.shape[0]
    pred = np.zeros((5, m, m))
    pred[0] = p.Phi
    pred[1, 0] = p.Gu
    pred[2, 0] = p.Gi
    pred[3, 0] = p.c
    pred[4, 0] = p.g
    return pred


def _ring_sizes(ip: np.ndarray) -> list[int]:
    # the loop's own allocation decides the sizes
    return [int(r.shape[0]) for r in controller_rings(ip)]


class RealTimeController:
    """One configured controller, stepped one sample at a time.

    Parameters
    ----------
    scenario : Scenario
        Supplies the controller's settings, the sample time ``Ts`` [s] and,
        for PESO structures, the nominal plant of the predictor.
    controller : str or Controller
        A controller of ``scenario`` (by name) or a controller object.

    Notes
    -----
    The sample time is the controller's ``sample_time`` ``Ts`` (default the scenario's
    ``simulation.dt``), :attr:`dt`: call :meth:`step` every ``Ts`` seconds.  The state at
    construction is the one a simulation starts from (zero, but the ESO's ``eso.z0`` and
    ``eso.init``); :meth:`reset` returns to it.
    """

    def __init__(self, scenario: Scenario, controller: str | Controller) -> None:
        if not isinstance(scenario, Scenario):
            raise ConfigError(f"scenario = {type(scenario).__name__}: expected a Scenario "
                              "(see tdeadrc.load_scenario)")
        ctrl = controller if isinstance(controller, Controller) else \
            scenario.controller(controller)
        self.scenario = scenario
        self.controller = ctrl
        self._compile(ctrl)
        self.reset()

    # ---- construction ---------------------------------------------------------------------
    def _compile(self, ctrl: Controller) -> None:
        run = compile_run(self.scenario, ctrl)
        self.fp = run.fp.copy()
        self.ip = run.ip.copy()
        self.dt = float(run.fp[F_TS])     # the controller's own sample time Ts
        self.pred = _pack_predictor(run.predictor)
        sizes = _ring_sizes(self.ip)
        self.offs = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self._out = np.zeros(len(OUT_NAMES))

    def reset(self, y0: float = 0.0) -> None:
        """Zero every state, restart the sample count and take ``y0`` as the output origin.

        ``y0`` [output units], e.g. the measurement at switch-on: from then on the
        controller works on the deviations ``r − y0`` and ``y − y0`` (as the exported C
        controller's ``reset`` does), so a plant resting at ``y0`` with ``r = y0`` gets
        exactly zero, and neither the ESO nor the TDE sees a jump at the first sample.
        ``reset(0.0)`` is the state a simulation starts from (the ESO at ``eso.z0``, zeros
        by default; with ``eso.init = "output"`` ``z1`` takes the first measurement).
        """
        m = self.pred.shape[1]
        self.state = np.zeros(_NS + 2 * m)
        if self.ip[I_PID] == ADRC:
            self.state[:3] = self.fp[[F_Z01, F_Z02, F_Z03]]
        self.rings = np.zeros(int(self.offs[-1]))
        self.k = 0
        self.origin = float(y0)

    # ---- stepping -------------------------------------------------------------------------
    def step(self, r: float, y: float, u_applied: float | None = None, dr: float = 0.0,
             ddr: float = 0.0) -> float:
        """One sample: reference ``r`` and measured output ``y`` → actuator value.

        Parameters
        ----------
        r, y : float
            Reference and measurement of this sample (output units).
        dr, ddr : float
            ``dr/dt`` [unit/s] and ``d²r/dt²`` [unit/s²] of the reference, used when the
            scenario has ``reference.derivatives = "profile"`` (ignored otherwise).
        u_applied : float, optional
            What the actuator actually applies over this sample when it is limited outside
            the controller (anti-windup input): the observers and the TDE are fed it instead
            of the controller's own limited command.

        Returns
        -------
        float
            The value for the actuator (``u_sat``: the command after the configured limits;
            with ``u_applied`` the command itself).  :attr:`last` has every signal.
        """
        ext = u_applied is not None
        va = rt_step(self.fp, self.ip, self.pred, self.state, self.rings, self.offs, self.k,
                     float(r) - self.origin, float(dr), float(ddr), float(y) - self.origin, ext,
                     float(u_applied) if ext else 0.0, self._out)
        self.k += 1
        return float(self._out[0]) if ext else float(va)

    def run(self, r: Any, y: Any, dr: Any = None, ddr: Any = None) -> np.ndarray:
        """Step through whole traces ``r`` and ``y`` (same length) and, with
        ``reference.derivatives = "profile"``, the reference's ``dr``, ``ddr`` (default 0);
        returns the actuator values."""
        r = np.ascontiguousarray(r, dtype=float)
        y = np.ascontiguousarray(y, dtype=float)
        if r.ndim != 1 or r.shape != y.shape:
            raise ConfigError(f"run: r and y must be 1-D of the same length (got shapes "
                              f"{r.shape} and {y.shape})")
        ders = []
        for name, v in (("dr", dr), ("ddr", ddr)):
            v = np.zeros_like(r) if v is None else np.ascontiguousarray(v, dtype=float)
            if v.shape != r.shape:
                raise ConfigError(f"run: {name} must have the shape of r ({r.shape}); got "
                                  f"{v.shape}")
            ders.append(v)
        if self.origin != 0.0:
            r = r - self.origin
            y = y - self.origin
        u = np.empty_like(r)
        rt_run(self.fp, self.ip, self.pred, self.state, self.rings, self.offs, self.k, r,
               ders[0], ders[1], y, u, self._out)
        self.k += r.shape[0]
        return u

    @property
    def last(self) -> dict[str, float]:
        """Signals of the last sample: :data:`OUT_NAMES`."""
        return dict(zip(OUT_NAMES, self._out.tolist()))

    # ---- state and parameters -------------------------------------------------------------
    @property
    def state_dict(self) -> dict[str, Any]:
        """The named state: ESO ``z1..z3`` (and ``z4``, order 3), TD ``v1, v2``, the rate
        limiter's memory ``u_sat_prev``, the predictor state ``xi`` and the sample count
        ``k``."""
        m = self.pred.shape[1]
        out: dict[str, Any] = dict(zip(STATE_NAMES, self.state[:_NS].tolist()))
        out["xi"] = self.state[_NS:_NS + m].copy()
        out["k"] = self.k
        return out

    def set_state(self, **values: Any) -> None:
        """Set named state entries (see :attr:`state_dict`), e.g. ``set_state(z3=0.2)``."""
        m = self.pred.shape[1]
        for name, v in values.items():
            if name in STATE_NAMES:
                x = float(v)
                if not math.isfinite(x):
                    raise ConfigError(f"state.{name} = {v!r}: must be a finite number")
                self.state[STATE_NAMES.index(name)] = x
            elif name == "xi":
                a = np.asarray(v, dtype=float)
                if a.shape != (m,) or not np.all(np.isfinite(a)):
                    raise ConfigError(f"state.xi: expected {m} finite values, got {a.shape}")
                self.state[_NS:_NS + m] = a
            elif name == "k":
                if int(v) < 0:
                    raise ConfigError(f"state.k = {v!r}: must be >= 0")
                self.k = int(v)
            else:
                raise ConfigError(f"state.{name}: unknown (have {list(STATE_NAMES)}, xi, k)")

    def set_params(self, assignments: Mapping[str, Any]) -> None:
        """Change settings between samples, keeping the state (no jump in the estimates).

        ``assignments`` maps controller field paths to values, e.g.
        ``{"nlsef.omega_c": 3.0, "tde.eta": 0.002}``.  Settings that change the size of the
        state (a delay, the predictor) are refused: call :meth:`reset` with a new object.
        """
        from ..scenario.load import with_values

        idx = self.scenario.controllers.index(self.controller) \
            if self.controller in self.scenario.controllers else None
        if idx is None:
            raise ConfigError("set_params: the controller is not part of its scenario")
        scn = with_values(self.scenario, {f"controllers.{idx}.{k}": v
                                          for k, v in assignments.items()})
        before = (self.fp, self.ip, self.pred, self.offs, self.dt, self.scenario,
                  self.controller)
        self.scenario, self.controller = scn, scn.controllers[idx]
        try:
            self._compile(self.controller)
            if not (np.array_equal(before[3], self.offs) and before[2].shape == self.pred.shape
                    and before[4] == self.dt):
                raise ConfigError(f"set_params {dict(assignments)}: changes a delay, the step "
                                  "or the predictor, which changes the controller's state; "
                                  "build a new controller instead")
        except Exception:
            (self.fp, self.ip, self.pred, self.offs, self.dt, self.scenario,
             self.controller) = before
            raise

    def arrays(self) -> dict[str, Any]:
        """The packed arrays :func:`rt_step` takes, for calling it from numba code."""
        return {"fp": self.fp, "ip": self.ip, "pred": self.pred, "state": self.state,
                "rings": self.rings, "offs": self.offs, "k": self.k}


def realtime(scenario: Scenario, controller: str | Controller) -> RealTimeController:
    """A :class:`RealTimeController` for ``controller`` of ``scenario``."""
    return RealTimeController(scenario, controller)


__all__ = ["OUT_NAMES", "RealTimeController", "realtime", "rt_run", "rt_step"]
