"""Multi-objective tuning: the Pareto front of two or more indices by NSGA-II (pymoo).

``pareto(scn, params, "itae,-delay_margin")`` minimises each listed expression (a leading
``-`` maximises it) with pymoo's NSGA-II (the optional extra ``tdeadrc[pareto]``).  Each
generation is one batch per plant variant (:mod:`tdeadrc.studies.evaluate`); margins, when
an objective or constraint uses them, are computed for every candidate whose runs all
converged (~0.06–0.1 s each: a population of 40 over 25 generations costs about a minute
of margin sweeps).  A candidate that does not converge, whose objectives are undefined or
that violates a constraint is infeasible for NSGA-II (constraint value > 0), so it never
appears on the front.  The front returned is the non-dominated set of every feasible
candidate evaluated.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..scenario.config import ConfigError, Scenario
from ..scenario.fields import resolve_field
from ..scenario.load import with_values
from ..sim.executor import get_executor
from ..sim.timeresp import _controller


def non_dominated(F: np.ndarray) -> np.ndarray:
    """Mask of the rows of ``F`` (minimised columns) that no other row dominates."""
    n = F.shape[0]
    keep = np.ones(n, dtype=bool)
    for i in range(n):
        dom = np.all(F <= F[i], axis=1) & np.any(F < F[i], axis=1)
        keep[i] = not dom.any()
    return keep


@dataclass
class ParetoResult:
    """The front: one row per non-dominated design.

    Attributes
    ----------
    names : list of str
        Tuned parameters.
    X : ndarray, shape (K, P)
        Their values on the front.
    objectives : list of str
        The objective expressions as given (``-`` marks a maximised one).
    F : ndarray, shape (K, O)
        Objective values (in their own sign: a maximised margin is positive).
    metrics : list of dict
        Nominal indices (and margins) of each design.
    """

    names: list[str]
    paths: dict[str, str]
    bounds: dict[str, tuple[float, float]]
    objectives: list[str]
    X: np.ndarray
    F: np.ndarray
    metrics: list[dict[str, float | None]]
    nfev: int
    generations: int
    elapsed_s: float
    config: dict[str, Any]
    base_scenario: Scenario = field(repr=False, default=None)
    controller: str = ""

    def __len__(self) -> int:
        return self.X.shape[0]

    def scenario(self, i: int) -> Scenario:
        """The scenario with design ``i`` of the front in place."""
        from .evaluate import dotted_path

        scn = self.base_scenario
        c = scn.controller(self.controller)
        return with_values(scn, {dotted_path(scn, resolve_field(scn, c, n).keys): float(v)
                                 for n, v in zip(self.names, self.X[i])})

    def rows(self) -> list[dict[str, Any]]:
        out = []
        for i in range(len(self)):
            r = {n: float(v) for n, v in zip(self.names, self.X[i])}
            r.update({o.lstrip("+-").strip(): float(v)
                      for o, v in zip(self.objectives, self.F[i])})
            for k, v in self.metrics[i].items():
                r.setdefault(k, v)
            out.append(r)
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"objectives": self.objectives, "params": self.paths,
                "bounds": {k: list(v) for k, v in self.bounds.items()},
                "front": self.rows(), "nfev": self.nfev, "generations": self.generations,
                "elapsed_s": self.elapsed_s, "config": self.config}

    def plot(self):
        """Scatter of the first two objectives along the front."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5.5, 4.0), layout="constrained")
        order = np.argsort(self.F[:, 0])
        ax.plot(self.F[order, 0], self.F[order, 1], "o-", color="C0", ms=4)
        ax.set_xlabel(self.objectives[0].lstrip("+-"))
        ax.set_ylabel(self.objectives[1].lstrip("+-"))
        ax.set_title(f"{self.config['scenario']} / {self.controller}: Pareto front, "
                     f"{len(self)} designs, {self.nfev} runs", fontsize=9)
        ax.grid(True, alpha=0.3)
        return fig

    def save(self, out_dir: str | Path) -> list[Path]:
        """``pareto.csv``, ``pareto.json`` and ``pareto.png`` (atomically)."""
        import csv

        import matplotlib.pyplot as plt

        from ..output.files import atomic_write, save_figure, write_json

        out = Path(out_dir)
        rows = self.rows()
        cols = list(rows[0]) if rows else self.names

        def write(f):
            w = csv.writer(f)
            w.writerow(cols)
            for r in rows:
                w.writerow(["" if r.get(c) is None else repr(r.get(c)) for c in cols])

        atomic_write(out / "pareto.csv", write)
        paths = [out / "pareto.csv", write_json(out / "pareto.json", self.to_dict())]
        fig = self.plot()
        try:
            paths.append(save_figure(fig, out / "pareto.png", dpi=120))
        finally:
            plt.close(fig)
        return paths


def pareto(scenario: Scenario, params: Mapping[str, tuple[float, float]] | Sequence[str],
           objectives: str | Sequence[str], *, controller: str | None = None,
           require: Sequence[str] | str | None = None,
           variants: Sequence[str | Mapping[str, Any]] | None = None,
           variant_grid: Sequence[str] | None = None, aggregate: str = "worst",
           horizon: float | None = None, pop_size: int = 40, generations: int = 25,
           seed: int | None = 0, executor: Any = None, out: str | Path | None = None,
           progress=None) -> ParetoResult:
    """Pareto front of ``objectives`` over ``params`` by NSGA-II.

    Parameters
    ----------
    objectives : str or sequence of str
        ``"itae,-delay_margin"``: expressions to minimise; a leading ``-`` maximises.
    pop_size, generations : int
        NSGA-II population and generation count (``pop_size × generations`` candidates).
    Other parameters as :func:`tdeadrc.studies.tune.tune`.

    Raises
    ------
    ConfigError
        pymoo missing (install ``tdeadrc[pareto]``), bad objectives, fields or bounds.
    TuneError
        No feasible candidate.
    """
    try:
        from pymoo.algorithms.moo.nsga2 import NSGA2
        from pymoo.core.problem import Problem as MooProblem
        from pymoo.optimize import minimize
    except ImportError:
        raise ConfigError("--pareto needs pymoo: pip install 'tdeadrc[pareto]' "
                          "(or pip install pymoo)") from None
    from .evaluate import Problem, parse_variants
    from .objective import margin_values, parse_constraints, parse_pareto
    from .tally import TuneError
    from .tune import _check_bound_values, _param_table

    ctrl = _controller(scenario, controller)
    scn = scenario
    if horizon is not None:
        scn = with_values(scenario, {"simulation.t_final": float(horizon),
                                     "metrics.horizon": float(horizon)})
        ctrl = scn.controller(ctrl.name)
    table = _param_table(params)
    if not table:
        raise ConfigError("pareto: no parameters to tune (give at least one NAME=LOW:HIGH)")
    names = [t[0] for t in table]
    refs = [resolve_field(scn, ctrl, n) for n in names]
    lo = np.array([t[1] for t in table])
    hi = np.array([t[2] for t in table])
    _check_bound_values(scn, ctrl.name, names, refs, lo, hi)
    if pop_size < 4 or generations < 1:
        raise ConfigError(f"pareto: pop_size = {pop_size} (>= 4) and generations = "
                          f"{generations} (>= 1) needed")
    plants = parse_variants(variants, variant_grid)
    from ..sim.limits import check_points

    check_points(pop_size * max(1, len(plants)),
                 f"pop_size = {pop_size} ({max(1, len(plants))} plant variants)",
                 "use a smaller --popsize")
    pb = Problem(scn, ctrl.name, names, plants, aggregate, None)
    allowed = pb.metric_names()
    objs = parse_pareto(objectives, allowed)
    constraints = parse_constraints(require, allowed)
    uses_m = any(e.uses_margins for e, _ in objs) or any(c.uses_margins for c in constraints)
    if uses_m:
        try:
            margin_values(scn, ctrl.name)
        except Exception as e:
            raise ConfigError(f"margins of controller {ctrl.name!r} are not available: "
                              f"{e}") from None
    seen_X: list[np.ndarray] = []
    seen_F: list[np.ndarray] = []
    seen_M: list[dict] = []
    state = {"nfev": 0, "gen": 0}
    t0 = time.perf_counter()

    def evaluate(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        results = pb.run(X)
        cols = Problem.columns(results)
        ok = Problem.runs_ok(results)
        if uses_m:
            pb.fill_margins(cols, X, np.flatnonzero(ok))
        F = np.column_stack([s * pb.aggregate_values(e, cols) for e, s in objs])
        good = ok & np.all(np.isfinite(F), axis=1)
        viol = np.where(good, 0.0, 1.0)
        if constraints:
            h, size = Problem.violation(constraints, cols)
            viol = viol + np.where(h, 0.0, np.minimum(size, 1e6) + 1e-9)
        F = np.where(np.isfinite(F), F, 1e12)
        feas = viol <= 0
        for i in np.flatnonzero(feas):
            seen_X.append(X[i].copy())
            seen_F.append(F[i].copy())
            m = results[0].metrics_dict(i)
            if uses_m:
                m.update({k: (None if not math.isfinite(cols[k][i, 0]) else float(cols[k][i, 0]))
                          for k in ("gain_margin_db", "phase_margin", "delay_margin")})
            seen_M.append(m)
        state["nfev"] += X.shape[0]
        state["gen"] += 1
        if progress is not None:
            progress(f"gen {state['gen']:3d}  runs {state['nfev']:6d}  feasible "
                     f"{len(seen_X):6d}  {time.perf_counter() - t0:6.1f} s")
        return F, viol

    class _Moo(MooProblem):
        def __init__(self):
            super().__init__(n_var=len(names), n_obj=len(objs), n_ieq_constr=1, xl=lo, xu=hi)

        def _evaluate(self, x, out, *args, **kwargs):
            F, g = evaluate(np.ascontiguousarray(np.atleast_2d(x), dtype=float))
            out["F"] = F
            out["G"] = g.reshape(-1, 1)

    with get_executor(executor) as ex:
        pb.ex = ex
        try:
            minimize(_Moo(), NSGA2(pop_size=pop_size), ("n_gen", generations), seed=seed,
                     verbose=False)
        except KeyboardInterrupt:
            pass                        # keep what was evaluated
        finally:
            pb.ex = None
    if not seen_X:
        raise TuneError(f"pareto: no feasible candidate in {state['nfev']} runs "
                        "(none converged on every variant with the objectives defined"
                        + (" and the constraints met)" if constraints else ")"))
    X = np.array(seen_X)
    F = np.array(seen_F)
    # unique designs, then the non-dominated ones, sorted by the first objective
    _, first = np.unique(X, axis=0, return_index=True)
    first = np.sort(first)
    X, F = X[first], F[first]
    M = [seen_M[i] for i in first]
    keep = non_dominated(F)
    order = np.flatnonzero(keep)[np.argsort(F[keep, 0], kind="stable")]
    signs = np.array([s for _, s in objs])
    spec = objectives if isinstance(objectives, str) else ",".join(objectives)
    res = ParetoResult(
        names=names, paths={n: r.path for n, r in zip(names, refs)},
        bounds={n: (float(a), float(b)) for n, a, b in zip(names, lo, hi)},
        objectives=[p.strip() for p in spec.split(",")], X=X[order], F=F[order] * signs,
        metrics=[M[i] for i in order], nfev=state["nfev"], generations=state["gen"],
        elapsed_s=time.perf_counter() - t0,
        config={"scenario": scn.name, "controller": ctrl.name, "seed": seed,
                "pop_size": pop_size, "generations": generations, "aggregate": aggregate,
                "require": [c.text for c in constraints],
                "variants": [dict(v) for v in pb.variants[1:]],
                "margins": {"evaluations": pb.margin_evals,
                            "seconds": round(pb.margin_seconds, 3)}},
        base_scenario=scn, controller=ctrl.name)
    if out is not None:
        res.save(out)
    return res


__all__ = ["ParetoResult", "non_dominated", "pareto"]
