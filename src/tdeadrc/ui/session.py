"""What one page of the tuner holds and computes, without any web code.

A :class:`Design` is a scenario source (a shipped name, a TOML file, a mapping or a
scenario object, anything :func:`tdeadrc.load_scenario` accepts) plus the values the user
set, per controller, as controller-relative field paths.  Every figure it produces comes
from the package's public functions, called as the CLI calls them:

* the scenario is ``load_scenario(source, overrides)`` with the overrides of
  :meth:`Design.overrides`, exactly the ``--set`` arguments of :meth:`Design.cli_line`,
  so ``tdeadrc run SOURCE --set ...`` gives the same numbers bit for bit;
* a response is :func:`tdeadrc.simulate`; a robustness band is
  :func:`tdeadrc.simulate_batch`; the margins are
  :func:`tdeadrc.analysis.stability.analyse` (its ``to_dict()`` shown as it is), in the two
  steps of :func:`tdeadrc.analysis.stability.analysis_stages`, and the frequency response
  of the loop it chose.

Changing a gain never recompiles the loop: the gains are run-time arrays of the compiled
loop, which is chosen by the controller's structure and the scenario's other controllers
only (:func:`tdeadrc.sim.build.specialisation`); the page keeps the scenario's controllers
as they are and simulates baselines in a scenario of their own.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from ..scenario.config import HysteresisLoop, Scenario
from ..scenario.load import load_scenario
from ..sim.timeresp import Result, simulate
from .knobs import Knob, knobs

#: one analysis, batch or optimisation at a time per process, whichever tab or thread asks
#: (they share the processor's two cores badly and some of them set process-wide state,
#: such as the optimiser's warning filters).  The simulation of a shown design
#: (:meth:`Design.evaluate`) does not take it: it runs beside an analysis, whose numbers it
#: leaves bit for bit as they are (tests/test_ui_worker.py runs the two together)
COMPUTE_LOCK = threading.RLock()


@dataclass
class Evaluation:
    """One evaluated design of one controller.

    Attributes
    ----------
    scenario : Scenario
        The validated scenario with every override in place.
    controller : str
    result : Result
        :func:`tdeadrc.simulate` of the controller.
    elapsed_s : float
        Time to validate and simulate [s].
    """

    scenario: Scenario
    controller: str
    result: Result
    elapsed_s: float
    #: processor time of this thread for it [s] (``elapsed_s`` includes waiting for it)
    cpu_s: float = 0.0

    @property
    def status_text(self) -> str:
        """``converged`` / ``oscillating`` / ``diverged at t = … s``, with the value that
        became non-finite when one did (``Result.cause``)."""
        r = self.result
        if r.status == "diverged" and r.diverged_at is not None:
            text = f"diverged at t = {r.diverged_at:.4g} s"
            return text if r.cause is None else f"{text}: {r.cause.short()}"
        return r.status

    def disturbance_estimate(self) -> np.ndarray:
        """The ESO's total-disturbance state: ``z3`` (order 2), ``z2`` (order 1); zeros for
        PID structures and order 3 (whose disturbance state is not recorded)."""
        ctrl = self.result.controller
        s = self.result.signals
        if ctrl.is_pid or ctrl.eso.order == 3:
            return np.zeros_like(s["y"])
        return s["z2"] if ctrl.eso.order == 1 else s["z3"]


@dataclass
class Analysis:
    """Margins and frequency response of one design (``None`` entries: not available)."""

    report: dict[str, Any] | None
    error: str | None
    omega: np.ndarray | None = None
    loop: np.ndarray | None = None
    mode: str = ""
    elapsed_s: float = 0.0
    #: what the analysis has still to compute (a first step of
    #: :func:`tdeadrc.analysis.stability.analysis_stages`); empty when complete
    pending: tuple[str, ...] = ()
    #: processor time of the computing thread for this step [s]
    cpu_s: float = 0.0


class Design:
    """A scenario and the values set on its controllers.

    Parameters
    ----------
    source : str, Path, mapping or Scenario
        What :func:`tdeadrc.load_scenario` accepts.
    controller : str, optional
        Controller first shown (default: the scenario's last, usually the one studied).

    Raises
    ------
    ConfigError
        The scenario does not load (the message is the CLI's).
    """

    def __init__(self, source: Any, controller: str | None = None) -> None:
        self.source = source
        self.base = load_scenario(source)
        self.values: dict[str, dict[str, float]] = {}
        if isinstance(self.base, HysteresisLoop):
            self.controller = ""
            return
        names = self.names
        self.controller = names[-1] if controller is None else self.base.controller(
            controller).name

    # ---- what is set -------------------------------------------------------------------
    @property
    def tunable(self) -> bool:
        """The scenario has controllers (a hysteresis-loop experiment has none)."""
        return isinstance(self.base, Scenario)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.base.controllers] if self.tunable else []

    @property
    def label(self) -> str:
        """The source as the CLI takes it (a shipped name or a file path)."""
        if isinstance(self.source, (str, Path)):
            return str(self.source)
        return self.base.name

    def overrides(self, values: dict[str, dict[str, float]] | None = None) -> list[str]:
        """``--set`` assignments of every value set, every controller."""
        values = self.values if values is None else values
        return [f"controllers.{name}.{path}={float(v)!r}"
                for name in self.names for path, v in values.get(name, {}).items()]

    def scenario(self, values: dict[str, dict[str, float]] | None = None) -> Scenario:
        """``load_scenario(source, overrides)``; raises :class:`ConfigError`."""
        return load_scenario(self.source, self.overrides(values))

    def knobs(self, scn: Scenario | None = None, controller: str | None = None) -> list[Knob]:
        """The tunable fields of a controller (default: the one shown) in ``scn``."""
        return knobs(scn if scn is not None else self.scenario(), controller or self.controller)

    def with_value(self, path: str, value: float, controller: str | None = None
                   ) -> dict[str, dict[str, float]]:
        """The values with ``path = value`` set on a controller (not applied)."""
        name = controller or self.controller
        new = {k: dict(v) for k, v in self.values.items()}
        new.setdefault(name, {})[path] = float(value)
        return new

    def try_values(self, values: dict[str, dict[str, float]]) -> Scenario:
        """Validate ``values``; on success they become the design's values.

        Raises
        ------
        ConfigError
            The values do not validate; the design keeps its previous values.
        """
        scn = self.scenario(values)
        self.values = values
        return scn

    # ---- computing ---------------------------------------------------------------------
    def evaluate(self, scn: Scenario, controller: str | None = None) -> Evaluation:
        """Simulate one controller of ``scn`` (recorded).

        Without :data:`COMPUTE_LOCK`: the page simulates a change while the analysis of the
        same change computes its margins (the compiled loop runs without the interpreter
        lock), so the plots do not wait for the margins nor the margins for the plots.
        """
        name = controller or self.controller
        t0, c0 = time.perf_counter(), time.thread_time()
        res = simulate(scn, name, record=True)
        return Evaluation(scn, name, res, time.perf_counter() - t0, time.thread_time() - c0)

    @staticmethod
    def analyse(scn: Scenario, controller: str, n: int = 600) -> Analysis:
        """:func:`tdeadrc.analysis.stability.analyse` with its defaults, and the loop's
        frequency response on ``n`` points of its default grid.  An analysis that is not
        available (a loop that cannot be linearised) is reported, not raised."""
        for an in Design.analyse_stages(scn, controller, n):
            pass
        return an

    @staticmethod
    def analyse_stages(scn: Scenario, controller: str, n: int = 600) -> Iterator[Analysis]:
        """:meth:`analyse` in the steps of :func:`tdeadrc.analysis.stability.analysis_stages`:
        first the chosen model's margins and the frequency response (``pending`` names
        what is still to come), then the complete analysis, which is
        ``analyse(scn, controller).to_dict()`` as ``tdeadrc margins`` computes it.

        Each step holds :data:`COMPUTE_LOCK` while it computes, not while the caller draws
        it; a caller that stops iterating skips the rest.
        """
        from ..analysis.stability import analysis_stages

        t0 = time.perf_counter()
        steps = analysis_stages(scn, controller)
        w = L = None
        mode = ""
        while True:
            # never yield while holding the lock: a caller that stops iterating would
            # leave it held until the generator is collected, perhaps in another thread
            with COMPUTE_LOCK:
                c0 = time.thread_time()
                try:
                    cs = next(steps, None)
                    failed = None
                except Exception as e:  # noqa: BLE001  (shown on the page as the reason)
                    failed = f"{type(e).__name__}: {e}"
            if failed is not None:
                yield Analysis(None, failed, elapsed_s=time.perf_counter() - t0)
                return
            if cs is None:
                return
            with COMPUTE_LOCK:
                report = cs.to_dict()
                error = None
                if w is None:
                    try:
                        # the loop the analysis chose, on the time base of the loop that runs
                        ll = cs.loop
                        w = ll.default_grid(n)
                        L = ll.loop(w)
                        mode = ll.mode
                    except Exception as e:  # noqa: BLE001
                        error = f"frequency response: {type(e).__name__}: {e}"
                an = Analysis(report, error, w, L, mode, time.perf_counter() - t0,
                              tuple(cs.pending), time.thread_time() - c0)
            yield an

    # ---- reproducing -------------------------------------------------------------------
    def cli_line(self, controller: str | None = None) -> str:
        """The ``tdeadrc run`` command that reproduces the design's figures."""
        import shlex

        name = controller or self.controller
        parts = ["tdeadrc", "run", shlex.quote(self.label), "--json", "--controller",
                 shlex.quote(name)]
        for ov in self.overrides():
            parts += ["--set", shlex.quote(ov)]
        return " ".join(parts)

    def python_line(self, controller: str | None = None) -> str:
        """The Python statement that reproduces the design's run."""
        name = controller or self.controller
        return (f"tdeadrc.simulate(tdeadrc.load_scenario({self.label!r}, "
                f"{self.overrides()!r}), {name!r})")


def metric_keys(results: list[Result]) -> list[str]:
    """Metric keys of ``tdeadrc run --json`` (each run's ``metrics``), in their order."""
    keys: list[str] = []
    for r in results:
        for k in r.summary()["metrics"]:
            if k not in keys:
                keys.append(k)
    return keys


def format_metric(v: Any) -> str:
    """A metric for the table: ``—`` where undefined."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.6g}" if isinstance(v, float) else str(v)


__all__ = ["Analysis", "COMPUTE_LOCK", "Design", "Evaluation", "format_metric", "metric_keys"]
