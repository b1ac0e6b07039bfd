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

from ..output.files import atomic_write
from ..scenario.config import ConfigError, Controller, HysteresisLoop, Scenario
from . import loop
from .build import CompiledRun, check_memory, compile_run, n_steps, run_bytes, time_grid
from .metrics import BASE_METRICS, metric_vector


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
        Recorded channels (:data:`tdeadrc.sim.loop.CHANNELS`); only ``"y"`` when not recorded.
    stable : bool
        ``False`` when the output diverged (left ``simulation.divergence_bound`` or became
        non-finite); the run then stopped at ``diverged_at``.
    diverged_at : float or None
        Time of divergence [s].
    metrics : dict[str, float or None]
        ``itae, iae, ise, rise_time, settling_time`` and one entry per overshoot window;
        all ``None`` for an unstable run, and ``None`` for a level never reached or a
        response that never settles.
    """

    scenario: Scenario
    controller: Controller
    t: np.ndarray
    signals: dict[str, np.ndarray]
    stable: bool
    diverged_at: float | None
    metrics: dict[str, float | None] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.controller.name

    @property
    def y(self) -> np.ndarray:
        return self.signals["y"]

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: controller, stability and metrics."""
        return {"controller": self.name, "structure": self.controller.structure,
                "stable": self.stable, "diverged_at": self.diverged_at,
                "metrics": dict(self.metrics)}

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
        """The time series as a ``pandas.DataFrame`` indexed by ``t`` (needs pandas)."""
        import pandas as pd

        return pd.DataFrame(self.signals, index=pd.Index(self.t, name="t"))

    def to_dict(self) -> dict[str, list[float]]:
        """The time series as plain lists, ``{"t": [...], "y": [...], ...}``."""
        return {"t": self.t.tolist(), **{k: v.tolist() for k, v in self.signals.items()}}


def metrics_from_output(run: CompiledRun, y: np.ndarray) -> dict[str, float | None]:
    """Evaluate every index on a completed output ``y`` (see :func:`metric_vector`)."""
    out = np.empty(len(BASE_METRICS) + run.windows.shape[0])
    metric_vector(y, run.ref, run.dt, run.metric_settings, run.windows, out)
    names = BASE_METRICS + run.window_names
    return {n: (None if not math.isfinite(v) else float(v)) for n, v in zip(names, out)}


def execute(run: CompiledRun, record: bool = True) -> tuple[int, np.ndarray, np.ndarray]:
    """Run the compiled loop once; returns ``(steps completed, y, recorded channels)``."""
    N = run.n_steps
    y = np.zeros(N)
    rec = np.zeros((N if record else 0, loop.NREC))
    done = loop.run_loop(*run.kernel_args(), y, rec)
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
    done, y, rec = execute(run, record)
    N = run.n_steps
    stable = done == N
    t = time_grid(scenario)[:done]
    if record:
        signals = {name: rec[:done, i].copy() for i, name in enumerate(loop.CHANNELS)}
    else:
        signals = {"y": y[:done].copy()}
    if stable:
        metrics = metrics_from_output(run, y)
    else:
        names = BASE_METRICS + run.window_names
        metrics = {n: None for n in names}
    return Result(scenario, ctrl, t, signals, stable, None if stable else done * run.dt,
                  metrics)


def simulate_all(scenario: Scenario | dict, record: bool = True) -> dict[str, Result]:
    """Simulate every controller of ``scenario``; keyed by controller name.

    The results are kept together: :func:`check_run_memory` refuses, before the first
    run, a scenario whose results would not fit in memory.
    """
    scenario = as_scenario(scenario)
    check_run_memory(scenario, len(scenario.controllers), record)
    return {c.name: simulate(scenario, c, record) for c in scenario.controllers}
