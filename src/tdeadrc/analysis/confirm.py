"""Margins confirmed by the nonlinear simulation, and the honesty of the operating point.

A linear margin rests on a linearisation: of a nonlinear plant at one operating point,
of saturation assumed inactive, of fhan and fal inside their linear zones.  Where the loop
holds any of these (:func:`nonlinear_elements`), the margin the simulated loop really has
is measured here, with the simulator's own run classifier (:func:`tdeadrc.sim.status.classify`
with the scenario's ``[status]`` thresholds and horizon) judging the *trend* of each run,
as :func:`tdeadrc.analysis.stability.convergence` does with ``swing = inf, band = 0``: a
run whose oscillation does not decay has lost stability even when fhan's saturation keeps
that oscillation small enough for the settling band (a limit cycle, which ``run`` may
still call converged):

* **delay margin** — the largest extra plant *output* delay, in whole samples, at which
  the run still converges, and the next sample, at which it does not;
* **gain margin** — the largest factor ``k ≥ 1`` on the plant input (the signal the
  actuator delivers is multiplied by ``k`` before the plant and its input delay) at which
  the run still converges, in dB (``20 log10 k``), and the first factor at which it does
  not.

Both are found by a forward scan around the linear prediction followed by bracketing
rounds; every run goes through the loop compiled for the scenario (the one ``run`` and
``compare`` use, so a margin search compiles nothing new but the plant-gain variant
below where the loop is specialised for one controller); the scan moves upward from zero and keeps the
first failure, so where stability is lost and regained (it can be, with a nonlinear loop)
the *smallest* destabilising change is the one reported.  The plant-gain factor is one
runtime parameter of the compiled loop: the Eq. 26 input term ``control_gain·u`` with its
other terms zero, so ``u_p = u + (k − 1) u = k u`` (when the scenario already has Eq. 26
on, its ``control_gain b`` becomes ``k (1 + b) − 1``: the control's whole path to the plant
is scaled).  With hysteresis in series or added at the actuator the factor would not be a
plant gain, and the gain margin is not simulated (the reason is returned).

:func:`operating_point_check` compares the plant's Jacobian at the operating point that
the linear model uses with its values along the simulated nominal trajectory (for tanh
friction at rest the slope is ``Tc/w_s``, far steeper than anywhere the moving shaft sees).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..scenario.config import Controller, Scenario

#: a linear delay margin is the headline where it agrees with the simulated one within
#: this relative difference (plus the bracket: one sample)
SIM_DM_REL_TOL = 0.10
#: a linear gain margin is the headline where it agrees with the simulated one within
#: this many dB (plus the bracket)
SIM_GM_DB_TOL = 1.0
#: shortest run of a margin search [s]
MIN_HORIZON_S = 10.0
#: resolution of the simulated gain margin [dB]
GM_RESOLUTION_DB = 0.05
#: a Jacobian further than this (relative Frobenius distance) from the operating point's...
JACOBIAN_FAR = 0.5
#: ...for more than this fraction of the nominal run gets a warning
JACOBIAN_FAR_FRACTION = 0.2


def nonlinear_elements(scn: Scenario, ctrl: Controller) -> list[str]:
    """The parts of the loop that its linear model replaces by a linearisation.

    The tracking differentiator is left out: it shapes the reference only and is no part
    of the feedback loop whose margins are asked for.
    """
    out = []
    if scn.plant.kind == "nonlinear":
        out.append("nonlinear plant")
    if ctrl.saturation.enabled:
        out.append("actuator saturation")
    if scn.hysteresis.enabled:
        out.append(f"hysteresis ({scn.hysteresis.placement})")
    if scn.disturbance.eq26.enabled:
        out.append("Eq. 26 disturbance")
    if not ctrl.is_pid:
        if ctrl.nlsef.kind in ("fhan", "fal"):
            out.append(f"{ctrl.nlsef.kind} NLSEF")
        if ctrl.eso.kind == "nonlinear":
            out.append("fal ESO")
    return out


@dataclass
class SimulatedMargin:
    """One margin measured by simulation: the last change that converges and the first that
    does not.

    Attributes
    ----------
    name : {"delay", "gain"}
    last_converging : float or None
        Extra delay [s] / plant-gain factor [dB] of the last converging run (``None``: the
        nominal run itself does not converge).
    first_failing : float or None
        The next one tried, which does not converge (``None``: none failed up to
        ``searched_to``).
    first_failing_status : str or None
        Its run status (``"oscillating"`` or ``"diverged"``).
    searched_to : float
    resolution : float
        Width of the final bracket (one sample [s], or :data:`GM_RESOLUTION_DB` [dB]).
    runs : int
    available : bool
        ``False`` when this margin cannot be simulated here (see ``reason``).
    reason : str
    """

    name: str
    last_converging: float | None
    first_failing: float | None
    first_failing_status: str | None
    searched_to: float
    resolution: float
    runs: int
    available: bool = True
    reason: str = ""

    @property
    def value(self) -> float | None:
        """The simulated margin: :attr:`last_converging` (``None`` when unavailable)."""
        return self.last_converging if self.available else None

    def to_dict(self) -> dict[str, Any]:
        unit = "s" if self.name == "delay" else "db"
        return {f"last_converging_{unit}": _num(self.last_converging),
                f"first_failing_{unit}": _num(self.first_failing),
                "first_failing_status": self.first_failing_status,
                f"searched_to_{unit}": _num(self.searched_to),
                f"resolution_{unit}": self.resolution, "runs": self.runs,
                "available": self.available, "reason": self.reason}


@dataclass
class SimulatedMargins:
    """Delay and gain margins of the simulated loop (see the module docstring)."""

    nominal_status: str
    delay: SimulatedMargin
    gain: SimulatedMargin
    horizon_s: float
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"nominal_status": self.nominal_status, "horizon_s": self.horizon_s,
                "delay": self.delay.to_dict(), "gain": self.gain.to_dict(),
                "seconds": round(self.seconds, 3)}


def _num(v):
    return None if v is None or not math.isfinite(v) else float(v)


def _status(scn: Scenario, name: str) -> str:
    """Status of one run by the trend of its oscillation (module docstring)."""
    from ..sim.timeresp import simulate
    from .delaysweep import convergence

    return convergence(simulate(scn, name), swing=math.inf, band=0.0).status


def _statuses(scenarios, name: str) -> list[str]:
    """:func:`_status` of each scenario, one run after the other through the compiled loop
    (the one ``run`` and ``compare`` compile for this scenario: nothing new to compile)."""
    import warnings

    with warnings.catch_warnings():     # rounded delays are expected: whole samples
        warnings.simplefilter("ignore")
        return [_status(s, name) for s in scenarios]


def in_scenario(scn: Scenario, ctrl: Controller) -> Scenario:
    """``scn`` holding ``ctrl`` under its name, beside the scenario's other controllers.

    The runs then use the loop the scenario's own runs use: its specialisation depends on
    the controllers around (:func:`tdeadrc.sim.build.specialisation`).
    """
    if any(c is ctrl for c in scn.controllers):
        return scn
    ctrls = [ctrl if c.name == ctrl.name else c for c in scn.controllers]
    if not any(c is ctrl for c in ctrls):
        ctrls.append(ctrl)
    return scn.model_copy(update={"controllers": ctrls})


def _bracket(check, grid: list[float], refine, stop) -> tuple[float | None, float | None,
                                                              str | None, int]:
    """Forward scan of ``grid`` (ascending, first entry the nominal), then rounds of
    ``refine(lo, hi)`` points inside the first failing interval until ``stop(lo, hi)``.

    ``check(values) -> statuses``.  Returns ``(last_converging, first_failing, its status,
    runs)``.
    """
    st = check(grid)
    runs = len(grid)
    if st[0] != "converged":
        return None, grid[0], st[0], runs
    bad = next((i for i, s in enumerate(st) if s != "converged"), None)
    if bad is None:
        return grid[-1], None, None, runs
    lo, hi, hs = grid[bad - 1], grid[bad], st[bad]
    while not stop(lo, hi):
        pts = refine(lo, hi)
        if not pts:
            break
        st = check(pts)
        runs += len(pts)
        bad = next((i for i, s in enumerate(st) if s != "converged"), None)
        if bad is None:
            lo = pts[-1]
        else:
            hi, hs = pts[bad], st[bad]
            if bad > 0:
                lo = pts[bad - 1]
    return lo, hi, hs, runs


def _delay_grid(pred_n: float | None, n_max: int) -> list[int]:
    if pred_n is None or not math.isfinite(pred_n) or pred_n <= 0:
        base = [1, 2, 5, 10, 20, 35, 50, 75, 100, 150, 200, 300, 500, 1000]
    else:
        f = (0.1, 0.25, 0.4, 0.55, 0.7, 0.8, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0, 3.0, 5.0)
        base = [max(1, int(round(pred_n * x))) for x in f]
    return [0] + sorted({n for n in base if n <= n_max})


def simulated_margins(scn: Scenario, ctrl: Controller, *, predicted_dm_s: float | None = None,
                      predicted_gm_db: float | None = None, max_extra_delay_s: float | None = None,
                      max_gain_db: float = 40.0, points: int = 4,
                      horizon_s: float | None = None) -> SimulatedMargins:
    """Delay and gain margins of the simulated loop, by scan and bracketing (module docstring).

    Parameters
    ----------
    scn : Scenario
        The scenario as configured (its ``[status]`` thresholds judge each run).
    ctrl : Controller
    predicted_dm_s, predicted_gm_db : float, optional
        Linear predictions [s], [dB]: they centre the first scan (none: a generic grid).
    max_extra_delay_s : float, optional
        Largest extra delay tried [s] (default: half the horizon).
    max_gain_db : float
        Largest plant-gain factor tried [dB].
    points : int
        Runs per bracketing round.
    horizon_s : float, optional
        Length of each run [s] (default: the scenario's, at least :data:`MIN_HORIZON_S`:
        whether an oscillation decays is not decided in a couple of seconds).
    """
    import time

    from .delaysweep import with_extra_delay

    t0 = time.perf_counter()
    scn = in_scenario(scn, ctrl)
    dt = scn.simulation.dt
    horizon = margin_horizon(scn) if horizon_s is None else float(horizon_s)
    n_max = int(round((max_extra_delay_s if max_extra_delay_s else 0.5 * horizon) / dt))

    def check_delay(ns):
        return _statuses([with_extra_delay(scn, n * dt, horizon) for n in ns], ctrl.name)

    def refine_delay(lo, hi):
        k = min(points, hi - lo - 1)
        return sorted({int(round(lo + (hi - lo) * (i + 1) / (k + 1))) for i in range(k)}
                      - {lo, hi})

    pred_n = None if predicted_dm_s is None else predicted_dm_s / dt
    lo, hi, hs, runs = _bracket(check_delay, _delay_grid(pred_n, n_max), refine_delay,
                                lambda a, b: b - a <= 1)
    nominal = "converged" if lo is not None else (hs or "unknown")
    delay = SimulatedMargin("delay", None if lo is None else lo * dt,
                            None if hi is None else hi * dt, hs, n_max * dt, dt, runs)
    gain = _gain_margin(with_extra_delay(scn, 0.0, horizon), ctrl, predicted_gm_db,
                        max_gain_db, points, nominal)
    return SimulatedMargins(nominal, delay, gain, horizon, time.perf_counter() - t0)


def margin_horizon(scn: Scenario) -> float:
    """Length of the margin runs [s]: the scenario's, at least :data:`MIN_HORIZON_S`."""
    return max(scn.simulation.t_final, MIN_HORIZON_S)


def gain_scenario(scn: Scenario) -> tuple[Scenario | None, float, str]:
    """``(scenario, b, reason)``: ``scn`` with the plant-gain factor available as
    ``disturbance.eq26.control_gain`` (factor ``k`` ↔ ``k (1 + b) − 1``); ``None`` and the
    reason where a factor there would not be a plant gain."""
    from ..scenario.load import with_values

    hy = scn.hysteresis
    if hy.enabled and hy.placement in ("series", "additive"):
        return None, 0.0, (f"hysteresis ({hy.placement}) sits between the command and the "
                           "plant: a factor there is not a plant gain")
    eq = scn.disturbance.eq26
    if eq.enabled:
        return scn, float(eq.control_gain), ""
    s = with_values(scn, {"disturbance.eq26.enabled": True,
                          "disturbance.eq26.exp_cos_gain": 0.0,
                          "disturbance.eq26.square_amplitude": 0.0,
                          "disturbance.eq26.control_gain": 0.0,
                          "disturbance.eq26.state_index": 0})
    return s, 0.0, ""


def with_plant_gain(scn: Scenario, factor: float) -> Scenario:
    """Copy of ``scn`` whose plant receives ``factor`` times the applied control.

    The same scenario :func:`simulated_margins` runs for its gain margin (see
    :func:`gain_scenario`); raises ``ValueError`` where that is not a plant gain.
    """
    from ..scenario.load import with_values

    s, b, why = gain_scenario(scn)
    if s is None:
        raise ValueError(why)
    return with_values(s, {"disturbance.eq26.control_gain": factor * (1.0 + b) - 1.0})


def _gain_margin(scn, ctrl, pred_db, max_db, points, nominal) -> SimulatedMargin:
    from ..scenario.load import with_values

    s, b, why = gain_scenario(scn)
    if s is None:
        return SimulatedMargin("gain", None, None, None, 0.0, GM_RESOLUTION_DB, 0, False, why)
    if nominal != "converged":
        return SimulatedMargin("gain", None, 0.0, nominal, 0.0, GM_RESOLUTION_DB, 0, True,
                               "the nominal run does not converge")

    def check(dbs):
        return _statuses([with_values(s, {"disturbance.eq26.control_gain":
                                          10.0 ** (g / 20.0) * (1.0 + b) - 1.0})
                          for g in dbs], ctrl.name)

    if pred_db is not None and math.isfinite(pred_db) and pred_db > 0:
        f = (0.25, 0.5, 0.75, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0, 3.0)
        grid = sorted({round(pred_db * x, 4) for x in f if pred_db * x <= max_db})
    else:
        grid = [1.0, 2.0, 3.0, 4.5, 6.0, 8.0, 10.0, 14.0, 20.0, 30.0, max_db]
    grid = [0.0] + [g for g in grid if 0.0 < g <= max_db]

    def refine(lo, hi):
        return [lo + (hi - lo) * (i + 1) / (points + 1) for i in range(points)]

    # the nominal run (factor 1) was judged by the delay scan already
    lo, hi, hs, runs = _bracket(lambda g: ["converged"] + check(g[1:]) if g and g[0] == 0.0
                                else check(g), grid, refine,
                                lambda a, c: c - a <= GM_RESOLUTION_DB)
    return SimulatedMargin("gain", lo, hi, hs, grid[-1], GM_RESOLUTION_DB, runs - 1)


# ---- operating point ------------------------------------------------------------------------
@dataclass
class OperatingPointCheck:
    """The plant Jacobian at the operating point against its values along the nominal run.

    Attributes
    ----------
    far_fraction : float
        Part of the judged run (its transient) where ``‖J(t) − J*‖_F / ‖J*‖_F > JACOBIAN_FAR`` (``J = [A | B]``).
    median_distance : float
    entry : str
        The entry of ``J`` that differs most (median over the run), e.g. ``"A[1,1]"``.
    at_operating_point, along_run : float
        That entry at the operating point and its median along the run.
    warning : str or None
    """

    far_fraction: float
    median_distance: float
    entry: str
    at_operating_point: float
    along_run: float
    warning: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _rhs_function(nl):
    """``f(x, u)`` of the plant at ``t = 0`` with its own parameters, called directly."""
    p = nl.param_vector(None)
    if nl.expressions is None and nl._arity["f"] == 5:
        n = nl.order

        def f(x, u):
            out = np.zeros(n)
            nl._f(0.0, x, float(u), p, out)
            return out
        return f
    return lambda x, u: np.asarray(nl._f(0.0, x, float(u), p), dtype=float).reshape(-1)


def _jacobian_function(nl):
    """``[A | B](x, u)`` of the plant, its generated functions fetched once."""
    n = nl.order
    if nl.expressions is None:
        def jac(x, u):
            A, B, _, _ = nl.jacobians(x, u)
            return np.hstack([A, B[:, None]])
        return jac
    jf = nl.expressions.functions(jacobians=True)
    p = nl.param_vector(None)

    def jac(x, u):
        J = np.zeros((n, n + 1))
        A = np.zeros((n, n))
        B = np.zeros(n)
        jf["dfdx"](0.0, x, float(u), p, A)
        jf["dfdu"](0.0, x, float(u), p, B)
        J[:, :n], J[:, n] = A, B
        return J
    return jac


def operating_point_check(result, max_points: int = 400) -> OperatingPointCheck | None:
    """Compare the Jacobian used by the linear model with the one the run passes through.

    The plant states are re-integrated (classical Runge-Kutta, one step per sample) from
    the recorded plant input ``u_p``, delayed by the plant's input delay; ``None`` for a
    linear plant.

    Parameters
    ----------
    result : Result
        Recorded nominal run (``record=True``).
    max_points : int
        Samples of the run at which the Jacobian is evaluated.
    """
    from ..sim.build import operating_point

    scn = result.scenario
    if scn.plant.kind != "nonlinear":
        return None
    nl = scn.plant.nonlinear()
    x_op, u_op = operating_point(scn)
    A0, B0, _, _ = nl.jacobians(x_op, u_op)
    J0 = np.hstack([A0, B0[:, None]])
    dt = scn.simulation.dt
    up = np.asarray(result.signals["u_p"], float)
    n_in = int(round(scn.plant.input_delay / dt))
    u = np.concatenate([np.zeros(n_in), up])[:up.size]
    # the judged part: the transient up to settling (at least a tenth of the run), where
    # the loop moves; at rest the Jacobian is the operating point's by construction
    ts = result.metrics.get("settling_time")
    n_end = up.size if ts is None or not math.isfinite(ts) else \
        min(up.size, max(int(ts / dt) + 1, up.size // 10))
    x = np.asarray(nl.x0, float).copy()
    every = max(1, n_end // max_points)
    f = _rhs_function(nl)
    jac = _jacobian_function(nl)
    dist, Js = [], []
    for k in range(n_end):
        if k % every == 0:
            J = jac(x, u[k])
            Js.append(J)
            dist.append(np.linalg.norm(J - J0) / max(np.linalg.norm(J0), 1e-300))
        uk = u[k]
        k1 = f(x, uk)
        k2 = f(x + 0.5 * dt * k1, uk)
        k3 = f(x + 0.5 * dt * k2, uk)
        k4 = f(x + dt * k3, uk)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        if not np.all(np.isfinite(x)):
            break
    d = np.asarray(dist)
    med = np.median(np.asarray(Js), axis=0)
    i, j = np.unravel_index(int(np.argmax(np.abs(med - J0))), J0.shape)
    name = f"A[{i},{j}]" if j < A0.shape[1] else f"B[{i}]"
    far = float((d > JACOBIAN_FAR).mean())
    chk = OperatingPointCheck(far, float(np.median(d)), name, float(J0[i, j]),
                              float(med[i, j]))
    if far > JACOBIAN_FAR_FRACTION:
        chk.warning = (f"the plant Jacobian at the operating point is far from its values "
                       f"along the simulated run ({100 * far:.0f} % of the run more than "
                       f"{100 * JACOBIAN_FAR:.0f} % away; {name} = {J0[i, j]:.4g} at the "
                       f"operating point, {med[i, j]:.4g} typically along the run): the "
                       "linear figures describe a loop that is not the one simulated")
    return chk


__all__ = ["JACOBIAN_FAR", "OperatingPointCheck", "SIM_DM_REL_TOL", "SIM_GM_DB_TOL",
           "MIN_HORIZON_S", "SimulatedMargin", "SimulatedMargins", "gain_scenario",
           "in_scenario", "margin_horizon", "nonlinear_elements",
           "operating_point_check", "simulated_margins", "with_plant_gain"]
