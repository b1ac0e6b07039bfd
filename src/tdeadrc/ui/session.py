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
  :func:`tdeadrc.analysis.stability.analyse` (its ``to_dict()`` shown as it is) and the
  frequency response :func:`tdeadrc.analysis.freqresp.linearize`.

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
from typing import Any

import numpy as np

from ..scenario.config import HysteresisLoop, Scenario
from ..scenario.load import load_scenario
from ..sim.timeresp import Result, simulate
from .knobs import Knob, knobs

#: one computation at a time per process, whichever tab or thread asks: the linear algebra
#: libraries under the analysis are not safe to enter from two threads at once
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
        """Simulate one controller of ``scn`` (recorded)."""
        name = controller or self.controller
        with COMPUTE_LOCK:
            t0 = time.perf_counter()
            res = simulate(scn, name, record=True)
            return Evaluation(scn, name, res, time.perf_counter() - t0)

    @staticmethod
    def analyse(scn: Scenario, controller: str, n: int = 600) -> Analysis:
        """:func:`tdeadrc.analysis.stability.analyse` with its defaults, and the loop's
        frequency response on ``n`` points of its default grid.  An analysis that is not
        available (a loop that cannot be linearised) is reported, not raised."""
        with COMPUTE_LOCK:
            return Design._analyse(scn, controller, n)

    @staticmethod
    def _analyse(scn: Scenario, controller: str, n: int) -> Analysis:
        from ..analysis.freqresp import linearize
        from ..analysis.stability import analyse

        t0 = time.perf_counter()
        try:
            report = analyse(scn, controller).to_dict()
        except Exception as e:  # noqa: BLE001  (shown on the page as the reason)
            return Analysis(None, f"{type(e).__name__}: {e}",
                            elapsed_s=time.perf_counter() - t0)
        try:
            # the time base the analysis chose for the loop that runs
            mode = report.get("mode") if report.get("mode") in ("continuous", "discrete") \
                else "continuous"
            ll = linearize(scn, controller, mode)
            w = ll.default_grid(n)
            L = ll.loop(w)
            mode = ll.mode
        except Exception as e:  # noqa: BLE001
            return Analysis(report, f"frequency response: {type(e).__name__}: {e}",
                            elapsed_s=time.perf_counter() - t0)
        return Analysis(report, None, w, L, mode, time.perf_counter() - t0)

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
