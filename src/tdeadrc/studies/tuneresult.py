"""The outcome of a tuning run: :class:`TuneResult` (best point, history, the tuned
scenario, its replay, margins and files) and :class:`TuneProgress` (one generation)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .objective import objective_values
from ..scenario.config import Scenario
from ..scenario.fields import resolve_field
from ..scenario.load import with_values
from ..sim.batch import simulate_batch
from ..sim.executor import get_executor
from .tally import TuneError


@dataclass
class TuneProgress:
    """State handed to the progress display and the user's callback after each batch."""

    generation: int
    nfev: int
    best: float
    best_params: dict[str, float]
    elapsed_s: float


@dataclass
class TuneResult:
    """Outcome of :func:`tune` (also written as ``tune.json``).

    Attributes
    ----------
    best : dict
        Best parameters found, by the names given (aliases as given).
    paths : dict
        Name → dotted field path.
    objective : float
        Objective value of ``best``, a converged run (``inf`` if no candidate converged,
        which :func:`tune` reports as :class:`TuneError`).
    metrics : dict
        Every index of the best run.
    candidates : dict
        How many candidates were converged, oscillating, diverged, invalid, or converged
        with the objective undefined.
    on_bound : list of str
        Tuned parameters whose best value sits on a bound (see :class:`BoundWarning`).
    history : list of dict
        ``{"generation", "nfev", "best", "elapsed_s"}`` after each generation.
    stop : str
        Why the search ended (``"converged"``, ``"stall"``, ``"max generations"``,
        ``"stopped by callback"``, ``"interrupted"``, ``"failed: …"``).
    """

    method: str
    seed: int | None
    names: list[str]
    paths: dict[str, str]
    bounds: dict[str, tuple[float, float]]
    best: dict[str, float]
    objective: float
    metrics: dict[str, float | None]
    history: list[dict[str, float]]
    nfev: int
    generations: int
    elapsed_s: float
    stop: str
    config: dict[str, Any]
    base_scenario: Scenario = field(repr=False, default=None)
    controller: str = ""
    candidates: dict[str, int] = field(default_factory=dict)
    on_bound: list[str] = field(default_factory=list)
    tuned_margins: dict[str, float | None] = field(default_factory=dict)
    problem: Any = field(repr=False, default=None)
    #: the scenario as given to :func:`tune` (before the horizon): ``tuned.toml`` is its
    #: file with the tuned keys changed
    source: Any = field(repr=False, default=None)

    def changes(self) -> dict[str, float]:
        """The tuned values by scenario path (``controllers.LADRC.nlsef.omega_c``)."""
        from .evaluate import dotted_path

        if not self.best:
            raise TuneError("no tuned values: the search found no feasible candidate")
        scn = self.base_scenario
        c = scn.controller(self.controller)
        return {dotted_path(scn, resolve_field(scn, c, n).keys): float(v)
                for n, v in self.best.items()}

    def scenario(self) -> Scenario:
        """The base scenario (horizon applied) with :attr:`best` in place; simulating it
        reproduces :attr:`objective` exactly.  ``tuned.toml`` (:meth:`toml`) is the
        scenario's own file with the same values, without the tuning horizon."""
        return with_values(self.base_scenario, self.changes())

    def simulate(self, record: bool = True):
        """:func:`tdeadrc.simulate` of the tuned controller on :meth:`scenario`."""
        from ..sim.timeresp import simulate

        return simulate(self.scenario(), self.controller, record=record)

    def margins(self):
        """:class:`~tdeadrc.analysis.margins.Margins` of the tuned loop (exact delays, loop
        broken at the plant input, on the model that matches the simulated controller:
        :func:`tdeadrc.analysis.stability.analyse`)."""
        from ..analysis.stability import analyse

        return analyse(self.scenario(), self.controller, discrete_check=False,
                       small_signal=False, confirm=False, paper_style=False).margins

    def toml(self, dest_dir=None) -> str:
        """``tuned.toml``: the scenario's own file (or the shipped one's text) with only the
        tuned keys changed, comments and layout kept, headed by what was tuned
        (:func:`tdeadrc.scenario.toml.tuned_text`)."""
        from ..scenario.toml import TUNED_HEAD, tuned_text

        changes = self.changes()
        head = [f"{TUNED_HEAD} tune ({self.method}, seed {self.seed}): "
                f"{self.config['objective_text']} = {self.objective!r}"]
        t_final = self.config.get("t_final")
        if t_final is not None:
            head.append(f"#   over t_final = {t_final!r} s (metrics.horizon = "
                        f"{self.config.get('horizon')!r} s); changed: "
                        + ", ".join(f"{k} = {v!r}" for k, v in changes.items()))
        return tuned_text(self.source if self.source is not None else self.base_scenario,
                          changes, "\n".join(head), dest_dir)

    def constraint_status(self) -> list[tuple[str, str]]:
        """Each constraint of the search and how the result meets it, in the words
        ``tdeadrc tune`` prints after ``constraints met:``.

        A margin constraint was checked on the linear model during the search and
        confirmed by simulation on the returned design
        (:func:`tdeadrc.studies.confirmation.confirm_design`): ``"met on the <model>
        model, confirmed by simulation[; notes]"``; any other constraint holds on every
        plant variant of the search: ``"met on every variant"``.  A design the simulation
        contradicts is never a result (:func:`tune` raises :class:`TuneError`), so every
        constraint listed here is met.

        Returns
        -------
        list of (str, str)
            ``(constraint text, how it is met)``, in the order given.
        """
        chk = self.config.get("margins_check") or {}
        confirmed = {r["constraint"]: r for r in chk.get("constraints", [])}
        out = []
        for text in self.config.get("require") or []:
            r = confirmed.get(text)
            if r is None:
                out.append((text, "met on every variant"))
            else:
                out.append((text, f"met on the {chk['model']} model, confirmed by simulation"
                            + ("; " + "; ".join(r["notes"]) if r["notes"] else "")))
        return out

    @property
    def interrupted(self) -> bool:
        return self.stop == "interrupted"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (finite numbers or ``None``)."""
        def num(v):
            return None if v is None or not math.isfinite(v) else float(v)

        return {
            "method": self.method, "seed": self.seed, "stop": self.stop,
            "objective": num(self.objective),
            "best": {k: float(v) for k, v in self.best.items()},
            "best_paths": {self.paths[k]: float(v) for k, v in self.best.items()},
            "bounds": {k: [float(a), float(b)] for k, (a, b) in self.bounds.items()},
            "metrics": {k: num(v) for k, v in self.metrics.items()},
            "nfev": self.nfev, "generations": self.generations,
            "candidates": dict(self.candidates), "on_bound": list(self.on_bound),
            "margins": {k: num(v) for k, v in self.tuned_margins.items()},
            "elapsed_s": self.elapsed_s,
            "history": [{k: num(v) if isinstance(v, float) else v for k, v in h.items()}
                        for h in self.history],
            "config": self.config,
        }

    def replay(self, executor: Any = None) -> float:
        """Simulate :attr:`best` again (every variant) and return its objective (equal to
        :attr:`objective`)."""
        if self.problem is None:
            res = simulate_batch(self.base_scenario, {k: [v] for k, v in self.best.items()},
                                 controller=self.controller, on_invalid="mark",
                                 executor=executor)
            return float(objective_values(res, self.config["objective"],
                                          self.config["penalty"])[0])
        from .evaluate import Problem

        X = np.array([[self.best[n] for n in self.names]])
        with get_executor(executor) as ex:
            old, self.problem.ex = self.problem.ex, ex
            try:
                results = self.problem.run(X)
            finally:
                self.problem.ex = old
        cols = Problem.columns(results)
        if Problem.runs_ok(results)[0] and self.problem.objective.uses_margins:
            self.problem.fill_margins(cols, X, [0])
        return float(self.problem.aggregate_values(self.problem.objective, cols)[0])

    def plot(self):
        """Convergence figure: best objective against generation (log scale)."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.0, 3.6), layout="constrained")
        g = [h["generation"] for h in self.history]
        b = [h["best"] if math.isfinite(h["best"]) else math.nan for h in self.history]
        ax.step(g, b, where="post", color="C0")
        finite = [v for v in b if math.isfinite(v)]
        if finite and min(finite) > 0:
            ax.set_yscale("log")
        ax.set_xlabel("generation")
        ax.set_ylabel("best " + self.config["objective_text"])
        ax.set_title(f"{self.config['scenario']} / {self.controller}: {self.method.upper()}, "
                     f"seed {self.seed}, {self.nfev} runs ({self.stop})", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        return fig

    def save(self, out_dir: str | Path) -> list[Path]:
        """Write ``tune.json``, ``tuned.toml`` (when a feasible point was found) and
        ``convergence.png`` to ``out_dir`` (atomically)."""
        import matplotlib.pyplot as plt

        from ..output.files import save_figure, write_json, write_text

        out = Path(out_dir)
        paths = [write_json(out / "tune.json", self.to_dict())]
        if self.best:
            try:
                text = self.toml(out)
            except (ValueError, TypeError) as e:
                # a scenario TOML cannot hold (a Python plant): the search's results stay
                import warnings

                warnings.warn(f"tuned.toml not written: {' '.join(str(e).split())}",
                              stacklevel=2)
            else:
                paths.append(write_text(out / "tuned.toml", text))
        fig = self.plot()
        try:
            paths.append(save_figure(fig, out / "convergence.png", dpi=120))
        finally:
            plt.close(fig)
        return paths


