"""Controller tuning: minimise a performance index over chosen fields (the paper's GA step).

The paper's ADRC gains ``(c, h1, r, g0, b0, b0DC)`` came from MATLAB's genetic algorithm
minimising ITAE.  :func:`tune` does the same search with every generation evaluated as
one batch (:func:`tdeadrc.sim.batch.simulate_batch`), on this machine's cores or a Dask
cluster:

* ``method="de"`` (default): :func:`scipy.optimize.differential_evolution` in vectorised
  mode (the whole population is one batch; vectorised mode implies
  ``updating="deferred"``: the best member is updated once per generation).
* ``method="ga"``: a real-coded genetic algorithm with MATLAB ``ga``'s defaults
  (:func:`genetic_algorithm`), for paper-faithful runs.

The objective is an expression over indices (:mod:`tdeadrc.studies.objective`): time
indices, overshoot windows, control effort (``peak_u``, ``tv_u``, ``int_u2``,
``sat_time`` of the signal the plant receives, ``u_sat``; ``peak_u_cmd``, ``tv_u_cmd``,
``int_u2_cmd`` of the command before the limits) and the margins of the exact-delay linearisation (``delay_margin``,
``phase_margin``, ``gain_margin_db``), e.g. ``"itae + 0.01*tv_u"``.  Constraints
(``require=["delay_margin >= 0.05", "peak_u <= 2"]``) must hold on every plant variant
(``variants=``, ``variant_grid=``; the objective is aggregated over them by
``aggregate="worst"`` or ``"mean"``, :mod:`tdeadrc.studies.evaluate`).  A candidate that
converges but violates a constraint scores ``P·(½ + ½·tanh(violation))``, below every
non-converged one; it is never the result.

Margins cost ~0.06–0.1 s per evaluation against ~1 ms per run, so when only constraints use
them they are computed lazily: in each generation the counting candidates are visited in
order of objective, only while they would beat the best feasible one found so far, and the
visit stops at the first that meets the constraints.  Candidates not visited keep their raw
objective inside the search (they lose to the best anyway) but cannot become the result.
When the objective itself uses a margin, every counting candidate's margins are computed.
The number of margin evaluations and their time are in ``TuneResult.config["margins"]``.

Only a converged run
counts (:mod:`tdeadrc.sim.status`): a run that oscillates or diverges, a set that does not
validate and an index that is undefined (a response that never settles) score the penalty
``P·(2 − k/N)`` (``k`` completed steps of ``N``) inside the search, so it is never
interrupted by a bad candidate and still prefers runs that diverge later.  The penalty is
never a result: the best point reported is the best *converged* candidate, and when no
candidate converged :func:`tune` raises :class:`TuneError` saying why.  A best point on a
bound of its range raises a :class:`BoundWarning`.

The best parameters are exact binary floats: re-running them
(:meth:`TuneResult.replay`) gives the same objective to the last bit.
"""

from __future__ import annotations

import math
import sys
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from ..scenario.config import ConfigError, Controller, Scenario
from ..scenario.fields import resolve_field
from ..scenario.load import with_values
from ..sim.executor import get_executor
from ..sim.timeresp import _controller, as_scenario
from .ga import GAOptions, genetic_algorithm
from .tally import BoundWarning, Tally, TuneError, bound_message, on_bound

from .objective import (check_bounds, objective_values, parse_objective,  # noqa: F401
                        parse_param, raw_objective)
from .tuneresult import TuneProgress, TuneResult  # noqa: F401  (part of this module's API)

METHODS = ("de", "ga")


# ---- evaluation --------------------------------------------------------------------------

class _Evaluator:
    """Evaluates populations (one batch per variant), remembering the best feasible set and
    the history (see the module docstring for the penalties and the lazy margins)."""

    def __init__(self, problem, objective, constraints, penalty: float, progress,
                 callback) -> None:
        self.problem, self.names = problem, problem.names
        self.objective, self.penalty = objective, penalty
        self.metric_c = [c for c in constraints if not c.uses_margins]
        self.margin_c = [c for c in constraints if c.uses_margins]
        self.progress, self.callback = progress, callback
        self.best_x: np.ndarray | None = None
        self.best_f = math.inf
        self.best_metrics: dict[str, float | None] = {}
        self.best_variants: list[dict[str, float | None]] = []
        self.tally = Tally()
        self.extra = {"infeasible": 0, "failed on a variant": 0}
        self.nfev = 0
        self.generation = -1
        self.history: list[dict[str, float]] = []
        self.t0 = time.perf_counter()

    def __call__(self, X: np.ndarray) -> np.ndarray:
        from .evaluate import Problem

        X = np.ascontiguousarray(X, dtype=float)
        pb = self.problem
        results = pb.run(X)
        cols = Problem.columns(results)
        ok = Problem.runs_ok(results)
        n = X.shape[0]
        obj_m = self.objective.uses_margins
        if obj_m:
            pb.fill_margins(cols, X, np.flatnonzero(ok))
        agg = pb.aggregate_values(self.objective, cols)
        good = ok & np.isfinite(agg)
        feasible = good.copy()
        size = np.zeros(n)
        if self.metric_c:
            h, sz = Problem.violation(self.metric_c, cols)
            feasible &= h
            size += sz
        eligible = feasible.copy()
        if self.margin_c:
            if obj_m:
                h, sz = Problem.violation(self.margin_c, cols)
                feasible &= h
                size += sz
                eligible = feasible.copy()
            else:
                eligible[:] = False
                for i in sorted(np.flatnonzero(feasible), key=lambda i: agg[i]):
                    if agg[i] >= self.best_f:
                        break       # cannot improve the result: not worth its margins
                    pb.fill_margins(cols, X, [i])
                    h, sz = Problem.violation(self.margin_c,
                                              {k: v[i:i + 1] for k, v in cols.items()})
                    if h[0]:
                        eligible[i] = True
                        break
                    feasible[i] = False
                    size[i] += sz[0]
        # nominal-only view for the tally of statuses
        nom = results[0]
        v0 = self.objective({k: v[:, 0] for k, v in cols.items()})
        self.tally.add(nom, nom.valid & nom.converged & np.isfinite(v0))
        self.extra["infeasible"] += int((good & ~feasible).sum())
        self.extra["failed on a variant"] += int((nom.valid & nom.converged & ~ok).sum())
        frac = Problem.completed(results)
        f = np.where(feasible, agg,
                     np.where(good, self.penalty * (0.5 + 0.5 * np.tanh(size)),
                              self.penalty * (2.0 - frac)))
        self.nfev += n
        self.generation += 1
        # the penalty steers the search but is never a result: the best is the best
        # feasible candidate whose every constraint was checked
        if eligible.any():
            fg = np.where(eligible, agg, math.inf)
            i = int(np.argmin(fg))
            if fg[i] < self.best_f:
                self.best_f = float(fg[i])
                self.best_x = X[i].copy()
                self.best_variants = [r.metrics_dict(i) for r in results]
                if self.margin_c or obj_m:
                    for j, m in enumerate(pb.margins_of(X[i])):
                        self.best_variants[j].update(
                            {k: (v if math.isfinite(v) else None) for k, v in m.items()})
                self.best_metrics = dict(self.best_variants[0])
        elapsed = time.perf_counter() - self.t0
        self.history.append({"generation": self.generation, "nfev": self.nfev,
                             "best": self.best_f, "elapsed_s": elapsed})
        info = TuneProgress(self.generation, self.nfev, self.best_f, self.best_params(),
                            elapsed)
        if self.progress is not None:
            self.progress(info)
        if self.callback is not None:
            self.callback(info)
        return f

    def best_params(self) -> dict[str, float]:
        if self.best_x is None:
            return {}
        return {n: float(v) for n, v in zip(self.names, self.best_x)}

    def counts(self) -> dict[str, int]:
        c = dict(self.tally.counts)
        c.update({k: v for k, v in self.extra.items() if v})
        return c

    def failure(self, objective_text: str, constraints) -> str:
        if self.tally.counts["converged"] and (self.margin_c or self.metric_c):
            n = self.tally.counts["converged"]
            return (f"no candidate meets the constraints ({'; '.join(c.text for c in constraints)}"
                    f") on every variant: {n} converged, {self.extra['infeasible']} of them "
                    "checked and violating; widen the bounds or relax the constraints")
        msg = self.tally.failure(objective_text)
        if self.extra["failed on a variant"]:
            msg += (f"; {self.extra['failed on a variant']} converged on the nominal plant "
                    "but not on every variant")
        return msg


def print_progress(stream=None, every: int = 10) -> Callable[[TuneProgress], None]:
    """A progress display: one line per improvement (and every ``every`` generations)."""
    stream = stream or sys.stderr
    last = [math.inf]

    def show(p: TuneProgress) -> None:
        if p.best < last[0] or p.generation % every == 0:
            params = ", ".join(f"{k}={v:.5g}" for k, v in p.best_params.items())
            best = f"{p.best:.6g}" if math.isfinite(p.best) else "- (no converged run yet)"
            print(f"gen {p.generation:4d}  runs {p.nfev:7d}  {p.elapsed_s:7.1f} s  "
                  f"best {best}  [{params}]", file=stream, flush=True)
            last[0] = p.best

    return show


# ---- entry point -------------------------------------------------------------------------

def _bound(name: str, v: Any) -> float:
    if isinstance(v, (bool, np.bool_, str, bytes)) or not isinstance(
            v, (int, float, np.integer, np.floating)):
        raise ConfigError(f"parameter {name}: bound {v!r} is not a number")
    return float(v)


def _bounds(name: str, v: Any) -> tuple[str, float, float]:
    """``(name, low, high)`` from a ``(low, high)`` pair."""
    if isinstance(v, (str, bytes)) or not isinstance(v, Sequence) and not (
            isinstance(v, np.ndarray) and v.ndim == 1):
        raise ConfigError(f"parameter {name}: bounds {v!r} must be a pair (low, high)")
    if len(v) != 2:
        raise ConfigError(f"parameter {name}: bounds {tuple(v)!r} must be a pair (low, high), "
                          f"not {len(v)} numbers")
    lo, hi = _bound(name, v[0]), _bound(name, v[1])
    check_bounds(name, lo, hi)
    return name, lo, hi


def _param_table(params) -> list[tuple[str, float, float]]:
    """``(name, low, high)`` per tuned parameter from ``{name: (low, high)}``, strings
    ``"name=low:high"`` or triples ``(name, low, high)``."""
    if isinstance(params, str):
        params = [params]
    if isinstance(params, Mapping):
        return [_bounds(str(k), v) for k, v in params.items()]
    if not isinstance(params, Iterable):
        raise ConfigError(f"params {params!r}: expected {{name: (low, high)}} or a list of "
                          "'name=low:high' strings")
    out = []
    for p in list(params):
        if isinstance(p, str):
            out.append(parse_param(p))
        elif isinstance(p, Sequence) and len(p) == 3 and isinstance(p[0], str):
            out.append(_bounds(p[0], tuple(p[1:])))
        else:
            raise ConfigError(f"parameter {p!r}: expected 'name=low:high' or "
                              "(name, low, high)")
    return out


def tune(scenario: Scenario, params: Mapping[str, tuple[float, float]] | Sequence[str], *,
         controller: str | Controller | None = None, objective: str | Mapping[str, float] = "itae",
         horizon: float | None = None, method: str = "de", seed: int | None = 0,
         penalty: float = 1e6, executor: Any = None, popsize: int | None = None,
         maxiter: int | None = None, tol: float = 1e-6, polish: bool = False,
         ga_options: GAOptions | None = None,
         progress: bool | Callable[[TuneProgress], None] | None = None,
         callback: Callable[[TuneProgress], None] | None = None,
         out: str | Path | None = None, require: Sequence[str] | str | None = None,
         variants: Sequence[str | Mapping[str, Any]] | None = None,
         variant_grid: Sequence[str] | None = None, aggregate: str = "worst",
         margins: bool = True) -> TuneResult:
    """Tune fields of one controller to minimise a performance index.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario (the plant, conditions and the controller to tune).
    params : mapping or sequence
        ``{name: (low, high)}`` or strings ``"name=low:high"``; names are field paths of
        the controller (``nlsef.c``, ``law.g0``, ``tde.eta`` …), scenario paths, or the
        aliases of :data:`tdeadrc.scenario.fields.ALIASES` (``c, h1, r, g0, b0, b0dc`` …).
    controller : str or Controller, optional
        Controller to tune (may be omitted when the scenario has one).
    objective : str or mapping
        Expression over indices (``"itae"``, ``"itae + 0.01*tv_u"``,
        ``"max(itae, 0.01) - 0.1*delay_margin"``) or ``{name: weight}``; the names are
        :data:`tdeadrc.sim.metrics.BASE_METRICS`, the scenario's overshoot windows,
        :data:`tdeadrc.sim.loop.EFFORT_METRICS` and
        :data:`tdeadrc.studies.objective.MARGIN_NAMES`.
    require : str or sequence of str, optional
        Constraints ``"EXPR OP VALUE"`` (``"delay_margin >= 0.05"``, ``"peak_u <= 2"``,
        ``"phase_margin >= 45"``, ``"gain_margin_db >= 6"``) that the result meets on every
        variant.
    variants : sequence, optional
        Plant variants: ``"PATH=VALUE[,PATH=VALUE]"`` strings or mappings
        (:func:`tdeadrc.studies.evaluate.parse_variants`); the nominal scenario is always
        evaluated too.  The controller is the nominal design on every variant: a value it
        derives from a varied plant field (the default ``eso.design_delay``, the plant's
        total delay) keeps its nominal value (``config["held_nominal"]``), so a variant
        tests the design against a plant it was not designed for
        (:mod:`tdeadrc.studies.nominal`).
    variant_grid : sequence of str, optional
        Grid axes ``"PATH=a:b:n"`` / ``"PATH=v1,v2"`` whose product is added to the variants.
    aggregate : {"worst", "mean"}
        How the objective of one candidate is combined over the variants.
    margins : bool
        Compute the tuned design's margins for the report (~0.1 s).
    horizon : float, optional
        Simulate and integrate over ``[0, horizon]`` s (sets ``simulation.t_final`` and
        ``metrics.horizon``); default: the scenario's own.
    method : {"de", "ga"}
        Differential evolution (default) or the MATLAB-like genetic algorithm.
    seed : int or None
        Seed of the search; the same seed gives the same result.
    penalty : float
        Objective, inside the search, of a candidate that is invalid, does not converge or
        has no defined objective (scaled by ``2 − completed fraction``); never reported.
    executor : optional
        Where batches run (see :func:`tdeadrc.sim.executor.get_executor`).
    popsize, maxiter, tol, polish :
        DE: population multiplier (default 15, so 15 × variables), generations (default
        1000), relative tolerance of the population spread, and a final L-BFGS-B polish.
        GA: ``popsize`` is the population and ``maxiter`` the generation limit
        (defaults from :class:`GAOptions`).
    ga_options : GAOptions, optional
        Further GA settings.
    progress : bool or callable, optional
        ``True`` prints one line per improvement to stderr; a callable receives
        :class:`TuneProgress` after every generation.
    callback : callable, optional
        Called with :class:`TuneProgress` after every generation; raising
        ``StopIteration`` ends the search early (the result so far is kept).
    out : path, optional
        Write ``tune.json`` and ``convergence.png`` here, also when the search is
        interrupted (``KeyboardInterrupt``) or fails midway.

    Returns
    -------
    TuneResult
        With ``stop == "interrupted"`` after a ``KeyboardInterrupt`` (best so far kept).
        The best point is a converged run; a :class:`BoundWarning` names the parameters
        whose best value sits on a bound.

    Raises
    ------
    ConfigError
        Unknown field, bad bounds (empty, inverted, or a bound the field refuses), bad
        objective — before any run.
    TuneError
        No candidate converged (the message gives the counts and the most common error,
        e.g. ``all 120 candidates invalid: tde.L = 0.0015: ...``); ``tune.json`` is still
        written to ``out``, with no best point.
    """
    if method not in METHODS:
        raise ConfigError(f"method = {method!r}: must be one of {', '.join(METHODS)}")
    if isinstance(penalty, (bool, str)) or not (math.isfinite(penalty) and penalty > 0):
        raise ConfigError(f"penalty = {penalty!r}: must be a positive number")
    check_count("popsize", popsize)
    check_count("maxiter", maxiter)
    if seed is not None and not (_is_int(seed) and seed >= 0):
        raise ConfigError(f"seed = {seed!r}: must be a whole number >= 0 (or None)")
    if out is not None:
        # before the search: a folder that cannot be written would lose it at the end
        from ..output.files import OutDirError, check_out_dir

        try:
            check_out_dir(out)
        except OutDirError as e:
            raise ConfigError(f"out = {str(out)!r}: {e}") from None
    from .evaluate import Problem, parse_variants
    from .objective import Expression, margin_values, parse_constraints

    scenario = as_scenario(scenario)
    ctrl = _controller(scenario, controller)
    scn = scenario
    if horizon is not None:
        if isinstance(horizon, (bool, str)) or not (math.isfinite(horizon) and horizon > 0):
            raise ConfigError(f"horizon = {horizon!r}: must be a positive number of seconds")
        scn = with_values(scenario, {"simulation.t_final": float(horizon),
                                     "metrics.horizon": float(horizon)})
        ctrl = scn.controller(ctrl.name)
    table = _param_table(params)
    if not table:
        raise ConfigError("tune: no parameters to tune (give at least one NAME=LOW:HIGH)")
    names = [t[0] for t in table]
    refs = [resolve_field(scn, ctrl, n) for n in names]
    dup = {r.path for r in refs if sum(q.path == r.path for q in refs) > 1}
    if dup:
        raise ConfigError(f"tune: parameter given twice: {', '.join(sorted(dup))}")
    lo = np.array([t[1] for t in table])
    hi = np.array([t[2] for t in table])
    _check_bound_values(scn, ctrl.name, names, refs, lo, hi)
    plants = parse_variants(variants, variant_grid)
    if popsize is not None:
        from ..sim.limits import check_points

        # the candidates of one generation, each run on every variant, are held at once
        # (SciPy's DE population is popsize times the number of parameters)
        pop = popsize * len(names) if method == "de" else popsize
        check_points(pop * max(1, len(plants)),
                     f"popsize = {popsize} ({method}: {pop} candidates x "
                     f"{max(1, len(plants))} plant variants)", "use a smaller --popsize")
    problem = Problem(scn, ctrl.name, names, plants, aggregate, None)
    metric_names = problem.metric_names()
    if isinstance(objective, Mapping):
        terms = parse_objective(objective, metric_names)
        objective = " + ".join(f"{w!r}*{k}" for k, w in terms.items())
    expr = Expression.parse(objective, metric_names, "objective")
    constraints = parse_constraints(require, metric_names)
    problem.objective = expr
    if expr.uses_margins or any(c.uses_margins for c in constraints):
        try:                        # a loop with no linearisation: say so before any run
            margin_values(scn, ctrl.name)
        except Exception as e:
            raise ConfigError(f"margins of controller {ctrl.name!r} are not available for "
                              f"objectives or constraints: {e}") from None

    if progress is True:
        progress = print_progress()
    elif progress is False:
        progress = None
    config = {
        "scenario": scn.name, "controller": ctrl.name, "method": method, "seed": seed,
        "objective": objective, "objective_text": objective,
        "require": [c.text for c in constraints], "aggregate": aggregate,
        "variants": [dict(v) for v in problem.variants[1:]],
        # what the controller derives from a varied plant field, held at its nominal value
        "held_nominal": {k: v for h in problem.held[1:] for k, v in h.items()},
        "horizon": scn.horizon(), "t_final": scn.simulation.t_final, "penalty": penalty,
        "params": {n: {"path": r.path, "low": float(a), "high": float(b)}
                   for n, r, a, b in zip(names, refs, lo, hi)},
    }
    stop = "converged"
    err: BaseException | None = None
    with get_executor(executor) as ex:
        config["executor"] = ex.describe()
        problem.ex = ex
        ev = _Evaluator(problem, expr, constraints, penalty, progress, callback)
        try:
            if method == "de":
                from scipy.optimize import differential_evolution

                def f(x: np.ndarray) -> np.ndarray:
                    X = x.T if x.ndim == 2 else x.reshape(1, -1)
                    v = ev(X)
                    return v if x.ndim == 2 else v[0]

                de_kw = dict(popsize=popsize or 15, maxiter=maxiter or 1000, tol=tol,
                             polish=polish, vectorized=True, updating="deferred",
                             init="latinhypercube")
                config["de"] = dict(de_kw)
                r = differential_evolution(f, list(zip(lo, hi)), rng=seed, **de_kw)
                stop = "converged" if r.success else str(r.message)
            else:
                o = ga_options or GAOptions()
                if popsize is not None:
                    o.population = popsize
                if maxiter is not None:
                    o.max_generations = maxiter
                o = o.resolved(len(names))
                config["ga"] = dict(o.__dict__)
                _, _, stop, _ = genetic_algorithm(ev, lo, hi, np.random.default_rng(seed), o)
        except StopIteration:
            stop = "stopped by callback"
        except KeyboardInterrupt:
            stop = "interrupted"
        except Exception as e:  # keep what was found, then report the failure
            stop = f"failed: {type(e).__name__}: {e}"
            err = e
        problem.ex = None
    config["margins"] = {"evaluations": problem.margin_evals,
                         "seconds": round(problem.margin_seconds, 3)}
    failure: str | None = None
    if err is None and ev.best_x is None and ev.nfev and stop != "interrupted":
        failure = ev.failure(config["objective_text"], constraints)
        stop = f"failed: {failure}"
    best = ev.best_params()
    bounds = {n: (float(a), float(b)) for n, a, b in zip(names, lo, hi)}
    near = on_bound(best, bounds)
    result = TuneResult(
        method=method, seed=seed, names=names, paths={n: r.path for n, r in zip(names, refs)},
        bounds=bounds, best=best, objective=ev.best_f, metrics=ev.best_metrics,
        history=ev.history, nfev=ev.nfev, generations=max(0, ev.generation),
        elapsed_s=time.perf_counter() - ev.t0, stop=stop, config=config, base_scenario=scn,
        controller=ctrl.name, candidates=ev.counts(), on_bound=list(near), problem=problem,
        source=scenario)
    if len(problem.variants) > 1:
        config["variant_metrics"] = ev.best_variants
    margin_c = [c for c in constraints if c.uses_margins]
    if best and (margins or margin_c):
        from .confirmation import confirm_design

        try:
            result.tuned_margins, check = confirm_design(result.scenario(), ctrl.name,
                                                         margin_c, ev.best_metrics)
            config["margins_check"] = check
        except Exception as e:      # reported, not fatal: the design itself is valid
            config["margins_error"] = f"{type(e).__name__}: {e}"
            check = None
            if margin_c:            # a margin constraint unchecked: no solution to return
                failure = (f"the margins of the best candidate could not be computed "
                           f"({type(e).__name__}: {e}), so {margin_c[0].text!r} is not "
                           "confirmed")
        if check and check["contradicted"]:
            failure = check["message"]
        if failure is not None and err is None:
            config["rejected_design"] = {"best": dict(best), "objective": ev.best_f}
            result.best, result.objective, result.stop = {}, math.inf, f"failed: {failure}"
    if out is not None:
        result.save(out)
    if err is not None:
        raise err
    if failure is not None:
        raise TuneError(failure)
    if near:
        warnings.warn(BoundWarning(bound_message(best, bounds, near)), stacklevel=2)
    return result


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def check_count(name: str, value: Any) -> None:
    """``value`` must be ``None`` (the default) or a whole number ``>= 1``."""
    if value is not None and not (_is_int(value) and value >= 1):
        raise ConfigError(f"{name} = {value!r}: must be a whole number >= 1")


def _check_bound_values(scn: Scenario, ctrl: str, names: list[str], refs, lo: np.ndarray,
                        hi: np.ndarray) -> None:
    """Each bound and the midpoint must be a value the field accepts (checked alone)."""
    from ..sim.batch import prepare

    c = scn.controller(ctrl)
    for j, name in enumerate(names):
        for label, v in (("low bound", lo[j]), ("high bound", hi[j]),
                         ("midpoint", 0.5 * (lo[j] + hi[j]))):
            v = float(v)
            try:
                prepare(scn, c, [refs[j]], np.array([[v]]), "raise")
            except ConfigError as e:
                msg = str(e).split("): ", 1)[-1]
                raise ConfigError(f"parameter {name} ({refs[j].path}): {label} {v!r} is not "
                                  f"accepted: {msg}") from None


__all__ = ["BoundWarning", "GAOptions", "TuneError", "TuneProgress", "TuneResult",
           "genetic_algorithm", "objective_values", "parse_objective", "parse_param",
           "print_progress", "raw_objective", "tune"]
