"""Time responses: run a scenario's controllers through the compiled closed loop.

>>> import tdeadrc
>>> scn = tdeadrc.load_scenario("paper-4.1")
>>> res = tdeadrc.simulate(scn, "TDE-ADRC")
>>> round(res.metrics["itae"], 3)                           # doctest: +SKIP
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._jit import compile_once
from ..output.files import atomic_write
from ..scenario.config import ConfigError, Controller, HysteresisLoop, Scenario
from . import loop
from .build import CompiledRun, compile_run, time_grid
from .diagnosis import Cause, diagnose
from .limits import check_memory, n_steps, run_bytes
from .metrics import BASE_METRICS, metric_vector
from .status import CONVERGED, DIVERGED, S_TRACK, STATUS_NAMES, classify_run


@dataclass
class Result:
    """Outcome of one closed-loop run.

    Attributes
    ----------
    scenario : Scenario
        The configuration that produced it (with every default filled in).
    controller : Controller
        The controller that was simulated.
    t : ndarray
        Sample instants [s] up to the last completed step.
    signals : dict[str, ndarray]
        Recorded channels (:data:`tdeadrc.sim.layout.CHANNELS`); only ``"y"`` when not
        recorded.  One sample per instant of ``t``:

        - ``y``: measured plant output (delays and output disturbance included);
        - ``u``: controller output before the actuator limits;
        - ``u_A``: the ADRC law's part of the command (``u0`` through the control law);
        - ``u_p``: what reaches the plant (after limits, hysteresis and input disturbance);
        - ``z1, z2, z3``: ESO states (output, its rate, total disturbance; order 1: ``z2``
          is the disturbance and ``z3`` is 0; order 3: ``z3`` is ``ÿ`` and ``z4``, the
          disturbance, is not recorded);
        - ``y_hat``: output the ESO is fed, the predictor's delay-free estimate (``y``
          without a predictor);
        - ``delta_hat``: the predictor's delay-compensation term subtracted from ``u_A``
          (0 without one);
        - ``zeta_hat``: time-delay estimate of the lumped disturbance (0 without TDE);
        - ``w``: hysteresis output (0 without hysteresis);
        - ``u_sat``: the command after the actuator limits (``u`` when unlimited);
        - ``r``: reference; ``e``: tracking error ``r − y``;
        - ``y_true`` (only when ``disturbance.output`` has a ``noise`` signal): the output
          without the measurement noise, ``y − n`` (the plant's output with the other
          output disturbances; equal to it up to rounding).
    status : str
        ``"converged"``, ``"oscillating"`` or ``"diverged"`` (:mod:`tdeadrc.sim.status`).
        A run that left the divergence bound (or became non-finite) stopped there; a run
        whose oscillation grows is diverged although it ran to the end.
    diverged_at : float or None
        Time of divergence [s]: where the run stopped, or, for a growing oscillation, the
        first instant its envelope exceeded its earlier level; ``None`` unless diverged.
    metrics : dict[str, float or None]
        ``itae, iae, ise, rise_time, settling_time``, one entry per overshoot window,
        ``itae_<name>, iae_<name>, ise_<name>`` per ``[metrics] windows`` entry (over its
        ``[t0, t1]``, ITAE with ``t`` from 0), and the control-effort indices over the whole
        run (:data:`tdeadrc.sim.loop.EFFORT_METRICS`): ``peak_u`` (max ``|u_sat|``),
        ``tv_u`` (total variation ``Σ|Δu_sat|``), ``int_u2`` (``∫u_sat² dt``) and
        ``sat_time`` (time with the limits acting, ``u ≠ u_sat``) [s], and the command's
        ``peak_u_cmd``, ``tv_u_cmd``, ``int_u2_cmd`` (of ``u`` before the limits); ``sse`` is the
        steady-state error, the mean ``|r − y|`` over ``metrics.steady_state`` (default
        the last 10 % of the run).  Rise time, settling time and overshoot are measured
        around the reference's final value and only for a single move (a step, a
        trapezoid or S-curve move, a ramp to a hold); ``None`` for other references;
        all ``None`` for a run stopped at the divergence bound, and ``None`` for a level
        never reached or a response that never settles (an overshoot is never negative:
        a response short of its set point has none, :func:`tdeadrc.sim.metrics.overshoot`).  They are computed for every run
        that ran to the end, converged or not: read them with :attr:`status`.
    metrics_noise_free : dict or None
        With measurement noise (a ``noise`` signal in ``disturbance.output``): the indices
        of :attr:`metrics` that depend on the output (not the effort ones), computed on
        ``y_true`` instead of the measured ``y``; ``None`` without noise.
    cause : tdeadrc.sim.diagnosis.Cause or None
        For a run the loop stopped because a value became non-finite: which one, when and
        from what (:func:`tdeadrc.sim.diagnosis.diagnose`), e.g. a plant expression that
        is undefined there; ``None`` otherwise (also for a run that left the divergence
        bound with finite values, a plain divergence).
    """

    scenario: Scenario
    controller: Controller
    t: np.ndarray
    signals: dict[str, np.ndarray]
    status: str
    diverged_at: float | None
    metrics: dict[str, float | None] = field(default_factory=dict)
    metrics_noise_free: dict[str, float | None] | None = None
    cause: Cause | None = None

    @property
    def name(self) -> str:
        return self.controller.name

    @property
    def y(self) -> np.ndarray:
        return self.signals["y"]

    @property
    def converged(self) -> bool:
        """``status == "converged"``."""
        return self.status == STATUS_NAMES[CONVERGED]

    @property
    def stable(self):
        raise AttributeError("Result.stable was replaced by Result.status ('converged', "
                             "'oscillating' or 'diverged') and Result.converged")

    def status_text(self) -> str:
        """The status for tables: ``"diverged at t = 2.345 s"`` when diverged, followed by
        the cause in a few words when a value became non-finite (``": plant.f[1] not
        finite"``; the whole sentence is :attr:`cause`'s ``text()``)."""
        if self.diverged_at is not None:
            text = f"{self.status} at t = {self.diverged_at:.3f} s"
            return text if self.cause is None else f"{text}: {self.cause.short()}"
        return self.status

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: controller, status and metrics."""
        out = {"controller": self.name, "structure": self.controller.structure,
               "status": self.status, "converged": self.converged,
               "diverged_at": self.diverged_at,
               "diverged_cause": None if self.cause is None else self.cause.to_dict(),
               "metrics": dict(self.metrics)}
        if self.metrics_noise_free is not None:
            out["metrics_noise_free"] = dict(self.metrics_noise_free)
        return out

    def to_csv(self, path) -> None:
        """Write ``t`` and every recorded channel as CSV (atomically)."""
        names = ["t"] + list(self.signals)
        cols = [self.t] + [self.signals[n] for n in self.signals]

        def write(f):
            w = csv.writer(f)
            w.writerow(names)
            for row in zip(*cols):
                w.writerow([repr(float(v)) for v in row])

        atomic_write(path, write)

    def to_pandas(self):
        """The time series as a ``pandas.DataFrame``: index ``t`` (s), one column per signal.

        Needs pandas, the optional extra ``tdeadrc[pandas]``.
        """
        try:
            import pandas as pd
        except ModuleNotFoundError as e:
            raise ModuleNotFoundError("Result.to_pandas needs pandas: pip install "
                                      "'tdeadrc[pandas]' (or pandas>=2)", name=e.name) from None

        return pd.DataFrame(self.signals, index=pd.Index(self.t, name="t"))

    def step_info(self, yfinal: float | None = None, settling_threshold: float = 0.02,
                  rise_limits: tuple[float, float] = (0.1, 0.9)) -> dict[str, float]:
        """Step-response characteristics of ``y`` under python-control's ``step_info`` keys.

        ``SteadyStateValue`` is ``yfinal`` (default: the last sample, as python-control
        takes it for sampled data).  ``RiseTime`` [s]: from the first sample at or beyond
        ``rise_limits[0]·yfinal`` to the first at or beyond ``rise_limits[1]·yfinal`` (no
        interpolation, unlike the ``rise_time`` metric).  ``SettlingTime`` [s]: the first
        sample after the last one with ``|y/yfinal − 1| ≥ settling_threshold``.
        ``SettlingMin``/``SettlingMax``: extremes of ``y`` from the upper rise instant on,
        with ``yfinal`` included.  ``Overshoot``/``Undershoot`` [%] of ``|yfinal|``, in the
        direction of the step; ``Peak`` = max ``|y|`` at ``PeakTime`` [s].  A run that did
        not complete gives ``NaN`` for all.
        """
        y, t = self.y, self.t
        keys = ("RiseTime", "SettlingTime", "SettlingMin", "SettlingMax", "Overshoot",
                "Undershoot", "Peak", "PeakTime", "SteadyStateValue")
        fin = float(y[-1]) if yfinal is None and y.size else (
            math.nan if yfinal is None else float(yfinal))
        if not y.size or not math.isfinite(fin) or fin == 0.0 or \
                self.status == STATUS_NAMES[DIVERGED]:
            return dict.fromkeys(keys, math.nan)
        sgn = 1.0 if fin > 0 else -1.0
        above_lo = np.flatnonzero(sgn * (y - rise_limits[0] * fin) >= 0)
        above_hi = np.flatnonzero(sgn * (y - rise_limits[1] * fin) >= 0)
        k_lo = int(above_lo[0]) if above_lo.size else None
        k_hi = int(above_hi[0]) if above_hi.size else None
        rise = float(t[k_hi] - t[k_lo]) if k_lo is not None and k_hi is not None else math.nan
        out_band = np.flatnonzero(np.abs(y / fin - 1.0) >= settling_threshold)
        k_set = 0 if out_band.size == 0 else int(out_band[-1]) + 1
        settle = float(t[k_set]) if k_set < t.size else math.nan
        tail = y[k_hi:] if k_hi is not None else y[:0]
        smin = min(float(tail.min()), fin) if tail.size else math.nan
        smax = max(float(tail.max()), fin) if tail.size else math.nan
        over = abs(float((sgn * y).max())) - abs(fin)
        low = float(y[int(np.argmin(sgn * y))])
        k_pk = int(np.argmax(np.abs(y)))
        return {"RiseTime": rise, "SettlingTime": settle, "SettlingMin": smin,
                "SettlingMax": smax,
                "Overshoot": abs(100.0 * over / fin) if over > 0 else 0.0,
                "Undershoot": -100.0 * low / fin if sgn * low < 0 else 0.0,
                "Peak": float(abs(y[k_pk])), "PeakTime": float(t[k_pk]),
                "SteadyStateValue": fin}

    def plot(self, observer: bool = False):
        """Figure of the run: ``y`` and ``r`` on top, ``u`` and ``u_sat`` below, and with
        ``observer`` the ESO states ``z1, z2, z3`` in a third panel.  Returns the
        ``matplotlib`` figure (not shown or saved)."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        sig = self.signals
        n = 3 if observer else 2
        fig, axes = plt.subplots(n, 1, sharex=True, figsize=(7.0, 2.2 * n + 0.6),
                                 layout="constrained")
        ax = axes[0]
        ax.plot(self.t, sig["y"], label="y", color="C0")
        if "r" in sig:
            ax.plot(self.t, sig["r"], "--", label="r", color="k", lw=0.8)
        ax.set_ylabel("output")
        ax.legend(loc="best", fontsize=8)
        ax.set_title(f"{self.scenario.name} / {self.name}: {self.status_text()}", fontsize=9)
        ax = axes[1]
        for k, style in (("u", "-"), ("u_sat", "--")):
            if k in sig:
                ax.plot(self.t, sig[k], style, label=k, lw=0.9)
        ax.set_ylabel("control")
        ax.legend(loc="best", fontsize=8)
        if observer:
            for k in ("z1", "z2", "z3"):
                if k in sig:
                    axes[2].plot(self.t, sig[k], label=k, lw=0.9)
            axes[2].set_ylabel("observer")
            axes[2].legend(loc="best", fontsize=8)
        axes[-1].set_xlabel("t [s]")
        for a in axes:
            a.grid(True, alpha=0.3)
        return fig

    def to_dict(self) -> dict[str, list[float]]:
        """The time series as plain lists, ``{"t": [...], "y": [...], ...}``."""
        return {"t": self.t.tolist(), **{k: v.tolist() for k, v in self.signals.items()}}


def metrics_from_output(run: CompiledRun, y: np.ndarray) -> dict[str, float | None]:
    """Evaluate every index on a completed output ``y`` (see :func:`metric_vector`)."""
    out = np.empty(len(BASE_METRICS) + run.windows.shape[0])
    metric_vector(y, run.ref, run.dt, run.metric_settings, run.windows, out)
    names = BASE_METRICS + run.window_names
    return {n: (None if not math.isfinite(v) else float(v)) for n, v in zip(names, out)}


def check_outputs(n_steps: int, y: np.ndarray, rec: np.ndarray, eff: np.ndarray) -> None:
    """Refuse output arrays the compiled loop would write past the end of.

    The loop (:func:`tdeadrc.sim.loop.run_loop`) writes ``y[k]`` for ``k < N``, every
    column of ``rec`` when it has ``N`` rows, and ``NEFF`` effort indices, without bounds
    checks (numba has none by default): an array too small there is heap corruption,
    noticed later and elsewhere (``free(): invalid next size``), not an error here.

    Raises
    ------
    ValueError
        Naming the array, its shape and the shape the loop needs.
    """
    need = {"y": ((n_steps,), y.ndim == 1 and y.shape[0] >= n_steps),
            "rec": (("0 or N", loop.NREC), rec.ndim == 2 and rec.shape[1] == loop.NREC),
            "effort": ((loop.NEFF,), eff.ndim == 1 and eff.shape[0] >= loop.NEFF)}
    for name, arr in (("y", y), ("rec", rec), ("effort", eff)):
        shape, ok = need[name]
        if not ok or arr.dtype != np.float64:
            raise ValueError(f"{name}: float64 array of shape {shape} needed for the loop "
                             f"(N = {n_steps}), got {arr.dtype} {arr.shape}")


def execute(run: CompiledRun, record: bool = True, effort: np.ndarray | None = None
            ) -> tuple[int, np.ndarray, np.ndarray]:
    """Run the compiled loop once; returns ``(steps completed, y, recorded channels)``.

    ``effort``, shape ``(NEFF,)``, receives the effort indices of a completed run.

    Raises
    ------
    ValueError
        ``effort`` smaller than the loop writes (:func:`check_outputs`).
    """
    N = run.n_steps
    y = np.zeros(N)
    rec = np.zeros((N if record else 0, loop.NREC))
    eff = np.full(loop.NEFF, np.nan) if effort is None else effort
    check_outputs(N, y, rec, eff)
    args = (*run.kernel_args(), y, rec, eff)
    compile_once(run.kernel, args)     # one compilation per machine, not per process
    done = run.kernel(*args)
    return int(done), y, rec


def as_scenario(scenario: Any) -> Scenario:
    """``scenario`` as a validated :class:`Scenario`: a scenario itself, or a raw mapping,
    a TOML file or a shipped name, loaded by :func:`tdeadrc.load_scenario`.

    Raises
    ------
    ConfigError
        Anything that is not, or does not validate as, a closed-loop scenario.
    """
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, (dict, str)) or hasattr(scenario, "__fspath__"):
        from ..scenario.load import load_scenario

        scenario = load_scenario(scenario)
        if isinstance(scenario, Scenario):
            return scenario
    if isinstance(scenario, HysteresisLoop):
        raise ConfigError(f"scenario {scenario.name!r} is an open-loop hysteresis experiment, "
                          "not a closed-loop scenario")
    raise ConfigError(f"expected a Scenario, a mapping or a scenario file, not "
                      f"{type(scenario).__name__}")


def _controller(scn: Scenario, controller: str | Controller | None) -> Controller:
    if controller is None:
        if len(scn.controllers) != 1:
            raise ConfigError(f"scenario {scn.name!r} has {len(scn.controllers)} controllers "
                              f"({', '.join(c.name for c in scn.controllers)}); name one")
        return scn.controllers[0]
    if isinstance(controller, Controller):
        return controller
    if not isinstance(controller, str):
        raise ConfigError(f"controller {controller!r}: expected a controller name or a "
                          "Controller")
    return scn.controller(controller)


def check_run_memory(scn: Scenario, runs: int = 1, record: bool = True,
                     extra_per_sample: int = 0) -> None:
    """Refuse ``runs`` results of ``scn`` kept together when they would not fit in memory.

    Each kept result holds ``N`` samples of its channels (``N × (NREC + 1)`` numbers with
    ``record``, else 2: ``y`` and ``t``) plus ``extra_per_sample`` numbers per sample for
    what is made of it (figures: about 6); one run's working memory (:func:`run_bytes`,
    whichever controller needs most) comes on top.

    Raises
    ------
    tdeadrc.sim.build.MemoryLimitError
    """
    N = n_steps(scn)
    kept = 8 * N * ((loop.NREC + 1) if record else 2)
    peak = max(run_bytes(scn, c, record) for c in scn.controllers)
    what = (f"{runs} run{'s' if runs != 1 else ''} of {N} steps"
            + (f" recording {loop.NREC} channels" if record else ""))
    advice = "shorten simulation.t_final or increase simulation.dt"
    if record:
        advice += " (or do not record every channel: record=False, `tdeadrc run` without --out)"
    check_memory(max(0, runs - 1) * kept + peak + runs * 8 * N * extra_per_sample, what,
                 advice)


def simulate(scenario: Scenario | dict, controller: str | Controller | None = None,
             record: bool = True) -> Result:
    """Simulate one controller of ``scenario`` and measure its response.

    Parameters
    ----------
    scenario : Scenario, mapping or path
        Validated scenario (see :func:`tdeadrc.load_scenario`), or what that function
        accepts (a raw mapping, a TOML file, a shipped name).
    controller : str or Controller, optional
        Controller name in the scenario, or a controller object; may be omitted when the
        scenario has exactly one.
    record : bool
        Keep every channel of :data:`tdeadrc.sim.loop.CHANNELS` (else only ``y``).

    Returns
    -------
    Result

    Raises
    ------
    ConfigError, tdeadrc.sim.build.CompileError
        Before any run: an invalid scenario, or one that cannot be simulated (a delay
        longer than the run, more memory than the budget, non-finite numbers).
    """
    scenario = as_scenario(scenario)
    ctrl = _controller(scenario, controller)
    if record:
        check_memory(run_bytes(scenario, ctrl, True), f"a run of {ctrl.name} recording "
                     f"{loop.NREC} channels", "shorten simulation.t_final, increase "
                     "simulation.dt or do not record every channel (record=False)")
    run = compile_run(scenario, ctrl)
    eff = np.full(loop.NEFF, np.nan)
    done, y, rec = execute(run, record, eff)
    N = run.n_steps
    judged = y - run.ref[:N] if run.status_settings[S_TRACK] != 0.0 else y
    code, k_div = classify_run(judged, done, N, run.dt, run.status_settings)
    t = time_grid(scenario)[:done]
    if record:
        signals = {name: rec[:done, i].copy() for i, name in enumerate(loop.CHANNELS)}
    else:
        signals = {"y": y[:done].copy()}
    clean = None
    if run.noise is not None:
        # the loop measures y = plant output + output disturbances + noise
        y_true = y - run.noise
        signals["y_true"] = y_true[:done].copy()
        clean = (metrics_from_output(run, y_true) if done == N else
                 {n: None for n in BASE_METRICS + run.window_names})
    if done == N:
        metrics = metrics_from_output(run, y)
        metrics.update({n: (float(v) if math.isfinite(v) else None)
                        for n, v in zip(loop.EFFORT_METRICS, eff)})
    else:
        names = BASE_METRICS + run.window_names + loop.EFFORT_METRICS
        metrics = {n: None for n in names}
    # a run the loop stopped: which value became non-finite, worked out after the fact
    cause = diagnose(scenario, run, done) if done < N else None
    return Result(scenario, ctrl, t, signals, STATUS_NAMES[code],
                  k_div * run.dt if code == DIVERGED else None, metrics, clean, cause)


def simulate_all(scenario: Scenario | dict, record: bool = True) -> dict[str, Result]:
    """Simulate every controller of ``scenario``; keyed by controller name.

    The results are kept together: :func:`check_run_memory` refuses, before the first
    run, a scenario whose results would not fit in memory.
    """
    scenario = as_scenario(scenario)
    check_run_memory(scenario, len(scenario.controllers), record)
    return {c.name: simulate(scenario, c, record) for c in scenario.controllers}
