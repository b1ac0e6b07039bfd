"""A controller that runs outside the simulator, one sample per call.

:func:`realtime` builds a :class:`RealTimeController` from a scenario's controller.  Each
:meth:`~RealTimeController.step` runs :func:`tdeadrc.sim.controller.controller_step` (the
function the closed loop itself is made of) once, on state kept in a few numpy arrays, so
driving the object with the same ``(r, y)`` sequence as a simulation gives the simulation's
``u_sat`` bit for bit.

>>> import tdeadrc
>>> ctrl = tdeadrc.realtime(tdeadrc.load_scenario("paper-4.1"), "TDE-ADRC")
>>> u = ctrl.step(1.0, 0.0)      # reference and measurement of this sample -> actuator value

Bad samples.  A sensor that drops out (NaN), spikes (inf, 1e308) or a reference computed
from a broken source must not reach the observers: an ESO that has integrated one NaN
stays NaN until it is reset.  Every sample therefore passes a guard first
(:func:`tdeadrc.deploy.sample.guarded_step`): an input that is not finite or beyond
``input_limit`` in magnitude rejects the whole sample before anything is updated, the
actuator gets a fallback (the last output, ``"hold"``; or ``u_safe``, ``"safe"``; or
:class:`BadSampleError` is raised, ``"raise"``), the status word :attr:`RealTimeController.status` says which input was bad
and :attr:`RealTimeController.fault_count` counts the rejected samples.  A rejected sample
is one that never happened (the sample count does not advance), so the next good sample
continues where the last good one left off.  The exported C controller applies the same
guard with the same status bits (:mod:`tdeadrc.deploy.export_c`).
"""

from __future__ import annotations

import math
import operator
from typing import Any, Mapping

import numpy as np

from ..scenario.config import ConfigError, Controller, Scenario
from ..sim.build import compile_run
from ..sim.controller import ADRC, STATE_NAMES, controller_rings
from ..sim.layout import F_TS, F_Z01, F_Z02, F_Z03, I_PID
from .sample import (BAD_R, BAD_U_APPLIED, BAD_Y, G_COUNT, G_HOLD, G_LIMIT, G_LOST,
                     G_POLICY, G_SAFE, G_STATUS, INPUT_LIMIT, K_MAX, POLICIES, STATE_LIMIT,
                     STATE_LOST, STATUS_BITS, BadSampleError, guard_settings, guarded_step,
                     rt_run, rt_step)

# what one call reports besides the actuator value (layout of the `out` vector)
OUT_NAMES = ("u", "u_sat", "u_A", "y_hat", "delta_hat", "zeta_hat")
_NS = len(STATE_NAMES)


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
    on_bad_input : {"hold", "safe", "raise"}
        What a sample with a bad input (see :func:`guarded_step`) gives: the last value
        returned (``"hold"``, the default), ``u_safe`` (``"safe"``), or
        :class:`BadSampleError` (``"raise"``).  In every case the sample is rejected
        before any state changes and counted in :attr:`fault_count`.
    u_safe : float, optional
        The fallback value [u]: the output under ``"safe"``, and under ``"hold"`` before
        the first good sample.  Default 0, moved into the actuator limits; a given value
        must lie inside them.
    input_limit : float
        Largest ``|r|``, ``|y|``, ``|u_applied|`` accepted [their units], default
        :data:`INPUT_LIMIT`.

    Notes
    -----
    The sample time is the controller's ``sample_time`` ``Ts`` (default the scenario's
    ``simulation.dt``), :attr:`dt`: call :meth:`step` every ``Ts`` seconds.  The state at
    construction is the one a simulation starts from (zero, but the ESO's ``eso.z0`` and
    ``eso.init``); :meth:`reset` returns to it.  On good samples the guard changes nothing:
    the outputs are the simulation's bit for bit.  The output is always finite, and inside
    the actuator limits when they are enabled (except with ``u_applied``, where the
    command itself is returned).
    """

    def __init__(self, scenario: Scenario, controller: str | Controller,
                 on_bad_input: str = "hold", u_safe: float | None = None,
                 input_limit: float = INPUT_LIMIT) -> None:
        if not isinstance(scenario, Scenario):
            raise ConfigError(f"scenario = {type(scenario).__name__}: expected a Scenario "
                              "(see tdeadrc.load_scenario)")
        ctrl = controller if isinstance(controller, Controller) else \
            scenario.controller(controller)
        self.scenario = scenario
        self.controller = ctrl
        self._policy = on_bad_input
        self._u_safe_arg = u_safe
        self._limit_arg = input_limit
        self._guard = np.zeros(7)
        self._set_guard(ctrl)
        self._compile(ctrl)
        self.reset()

    # ---- construction ---------------------------------------------------------------------
    def _set_guard(self, ctrl: Controller) -> None:
        code, safe, lim = guard_settings(self.scenario, ctrl, self._policy,
                                         self._u_safe_arg, self._limit_arg)
        self._guard[G_POLICY] = code
        self._guard[G_SAFE] = safe
        self._guard[G_LIMIT] = lim

    def _compile(self, ctrl: Controller) -> None:
        run = compile_run(self.scenario, ctrl)
        self.fp = run.fp.copy()
        self.ip = run.ip.copy()
        self._dt = float(run.fp[F_TS])     # the controller's own sample time Ts
        self.pred = _pack_predictor(run.predictor)
        sizes = _ring_sizes(self.ip)
        self.offs = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self._out = np.zeros(len(OUT_NAMES))

    @property
    def dt(self) -> float:
        """The controller's sample time ``Ts`` [s].  Read-only: every discretisation and
        delay was compiled for it; for another ``sample_time`` build a new object."""
        return self._dt

    @dt.setter
    def dt(self, value: Any) -> None:
        raise AttributeError(f"dt = {value!r}: read-only (the controller was discretised for "
                             f"Ts = {self._dt!r} s; set controllers.<name>.sample_time and "
                             "build a new controller)")

    @property
    def on_bad_input(self) -> str:
        """The guard's policy: ``"hold"``, ``"safe"`` or ``"raise"`` (read-only)."""
        return self._policy

    @property
    def u_safe(self) -> float:
        """The fallback output [u] (read-only)."""
        return float(self._guard[G_SAFE])

    @property
    def input_limit(self) -> float:
        """Largest accepted ``|r|``, ``|y|``, ``|u_applied|`` (read-only)."""
        return float(self._guard[G_LIMIT])

    @property
    def status(self) -> int:
        """Status word of the last sample: 0 when it was accepted, else the OR of
        :data:`BAD_Y`, :data:`BAD_R`, :data:`BAD_U_APPLIED`, :data:`STATE_LOST`."""
        return int(self._guard[G_STATUS])

    @property
    def fault(self) -> bool:
        """Whether the last sample was rejected (its output was the fallback)."""
        return self._guard[G_STATUS] != 0.0

    @property
    def fault_count(self) -> int:
        """Samples rejected since the last :meth:`reset`."""
        return int(self._guard[G_COUNT])

    @property
    def status_names(self) -> list[str]:
        """The bits of :attr:`status` by name, e.g. ``["BAD_Y"]``."""
        st = self.status
        return [n for n, b in STATUS_BITS.items() if st & b]

    def reset(self, y0: float = 0.0) -> None:
        """Zero every state, restart the sample count and take ``y0`` as the output origin.

        ``y0`` [output units], e.g. the measurement at switch-on: from then on the
        controller works on the deviations ``r − y0`` and ``y − y0`` (as the exported C
        controller's ``reset`` does), so a plant resting at ``y0`` with ``r = y0`` gets
        exactly zero, and neither the ESO nor the TDE sees a jump at the first sample.
        ``reset(0.0)`` is the state a simulation starts from (the ESO at ``eso.z0``, zeros
        by default; with ``eso.init = "output"`` ``z1`` takes the first measurement).
        The guard starts afresh: status 0, no fault counted, the held value ``u_safe``.
        ``y0`` must be finite and within :attr:`input_limit`.
        """
        try:
            origin = float(y0)
        except (TypeError, ValueError):
            raise ConfigError(f"reset: y0 = {y0!r}: must be a number") from None
        if not abs(origin) <= self._guard[G_LIMIT]:
            raise ConfigError(f"reset: y0 = {y0!r}: must be finite with |y0| <= "
                              f"input_limit = {self.input_limit!r}")
        m = self.pred.shape[1]
        self.state = np.zeros(_NS + 2 * m)
        if self.ip[I_PID] == ADRC:
            self.state[:3] = self.fp[[F_Z01, F_Z02, F_Z03]]
        self.rings = np.zeros(int(self.offs[-1]))
        self.k = 0
        self.origin = origin
        self.statuses = np.zeros(0, dtype=np.int64)   # of the last run()
        self._guard[G_HOLD] = self._guard[G_SAFE]
        self._guard[G_STATUS] = 0.0
        self._guard[G_COUNT] = 0.0
        self._guard[G_LOST] = 0.0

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
        vals = []
        for name, v in (("r", r), ("y", y), ("dr", dr), ("ddr", ddr),
                        ("u_applied", u_applied if ext else 0.0)):
            try:
                vals.append(float(v))
            except (TypeError, ValueError):
                raise ConfigError(f"step: {name} = {v!r}: must be a number") from None
        value, ok = guarded_step(self.fp, self.ip, self.pred, self.state, self.rings,
                                 self.offs, self.k, vals[0], vals[2], vals[3], vals[1], ext,
                                 vals[4], self.origin, self._out, self._guard)
        if ok:
            self.k += 1
        elif self._policy == "raise":
            raise BadSampleError(self._fault_text(vals, ext))
        return float(value)

    def _fault_text(self, vals: list[float], ext: bool) -> str:
        if self.status & STATE_LOST:
            return ("step: the controller's state is no longer finite (a command or an "
                    "estimate overflowed); call reset()")
        lim = self.input_limit
        bad = []
        for name, v in zip(("r", "y", "dr", "ddr", "u_applied"), vals):
            if name in ("dr", "ddr"):
                if not math.isfinite(v):
                    bad.append(f"{name} = {v!r}: must be finite")
            elif (name != "u_applied" or ext) and not abs(v) <= lim:
                bad.append(f"{name} = {v!r}: must be finite with |{name}| <= "
                           f"input_limit = {lim!r}")
        return "step: sample refused: " + "; ".join(bad)

    def run(self, r: Any, y: Any, dr: Any = None, ddr: Any = None) -> np.ndarray:
        """Step through whole traces ``r`` and ``y`` (same length) and, with
        ``reference.derivatives = "profile"``, the reference's ``dr``, ``ddr`` (default 0);
        returns the actuator values.  The guard acts per sample as in :meth:`step`; under
        ``"raise"`` a trace with a bad sample is refused before any sample is stepped.
        :attr:`statuses` has the status word of every sample of the last call."""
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
        if self._policy == "raise":
            lim = self.input_limit
            for name, v, bound in (("r", r, True), ("y", y, True), ("dr", ders[0], False),
                                   ("ddr", ders[1], False)):
                bad = ~(np.abs(v) <= lim) if bound else ~np.isfinite(v)
                if bad.any():
                    j = int(np.flatnonzero(bad)[0])
                    raise BadSampleError(
                        f"run: {name}[{j}] = {float(v[j])!r}: must be finite"
                        + (f" with |{name}| <= input_limit = {lim!r}" if bound else "")
                        + f" ({int(bad.sum())} such samples); nothing was stepped")
        u = np.empty_like(r)
        self.statuses = np.zeros(r.shape[0], dtype=np.int64)
        n, accepted = rt_run(self.fp, self.ip, self.pred, self.state, self.rings, self.offs,
                             self.k, r, ders[0], ders[1], y, self.origin, u, self.statuses,
                             self._out, self._guard)
        self.k += accepted
        if n < r.shape[0]:       # raise: the state was lost at sample n - 1
            raise BadSampleError(f"run: sample {n - 1}: the controller's state is no longer "
                                 "finite (a command or an estimate overflowed); call "
                                 f"reset() ({n - 1} samples were stepped)")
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
        new_state = self.state.copy()
        new_k = self.k
        for name, v in values.items():
            if name in STATE_NAMES:
                try:
                    x = float(v)
                except (TypeError, ValueError):
                    raise ConfigError(f"state.{name} = {v!r}: must be a number") from None
                if not abs(x) <= STATE_LIMIT:
                    raise ConfigError(f"state.{name} = {v!r}: must be finite with "
                                      f"|{name}| <= {STATE_LIMIT:g}")
                new_state[STATE_NAMES.index(name)] = x
            elif name == "xi":
                try:
                    a = np.asarray(v, dtype=float)
                except (TypeError, ValueError):
                    raise ConfigError(f"state.xi = {v!r}: must be {m} numbers") from None
                if a.shape != (m,) or not np.all(np.abs(a) <= STATE_LIMIT):
                    raise ConfigError(f"state.xi: expected {m} finite values with |x| <= "
                                      f"{STATE_LIMIT:g}, got shape {a.shape}")
                new_state[_NS:_NS + m] = a
            elif name == "k":
                try:
                    kk = operator.index(v)
                except TypeError:
                    raise ConfigError(f"state.k = {v!r}: must be a whole number") from None
                if not 0 <= kk < K_MAX:
                    raise ConfigError(f"state.k = {v!r}: must be >= 0 and < 2**62")
                new_k = int(kk)
            else:
                raise ConfigError(f"state.{name}: unknown (have {list(STATE_NAMES)}, xi, k)")
        # all or nothing: a refused entry leaves the state as it was
        self.state[:] = new_state
        self.k = new_k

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
                  self.controller, self._guard.copy())
        self.scenario, self.controller = scn, scn.controllers[idx]
        try:
            self._set_guard(self.controller)
            self._compile(self.controller)
            if not (np.array_equal(before[3], self.offs) and before[2].shape == self.pred.shape
                    and before[4] == self.dt):
                raise ConfigError(f"set_params {dict(assignments)}: changes a delay, the step "
                                  "or the predictor, which changes the controller's state; "
                                  "build a new controller instead")
        except Exception:
            (self.fp, self.ip, self.pred, self.offs, self._dt, self.scenario,
             self.controller) = before[:7]
            self._guard[:] = before[7]
            raise

    def arrays(self) -> dict[str, Any]:
        """The packed arrays :func:`rt_step` takes, for calling it from numba code."""
        return {"fp": self.fp, "ip": self.ip, "pred": self.pred, "state": self.state,
                "rings": self.rings, "offs": self.offs, "k": self.k}


def realtime(scenario: Scenario, controller: str | Controller, on_bad_input: str = "hold",
             u_safe: float | None = None, input_limit: float = INPUT_LIMIT
             ) -> RealTimeController:
    """A :class:`RealTimeController` for ``controller`` of ``scenario`` (the guard's
    settings as there)."""
    return RealTimeController(scenario, controller, on_bad_input=on_bad_input,
                              u_safe=u_safe, input_limit=input_limit)


# the compiled entries and the guard's names, where users of this module found them
__all__ = ["BAD_R", "BAD_U_APPLIED", "BAD_Y", "BadSampleError", "INPUT_LIMIT", "OUT_NAMES",
           "POLICIES", "RealTimeController", "STATE_LOST", "STATUS_BITS", "guard_settings",
           "guarded_step", "realtime", "rt_run", "rt_step"]
