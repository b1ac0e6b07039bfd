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

The objective is one index or a weighted sum ``Σ wᵢ·indexᵢ``.  A run that diverges, a set
that does not validate and an index that is undefined (a response that never settles)
score the penalty ``P·(2 − k/N)`` (``k`` completed steps of ``N``), so the search is never
interrupted by a bad candidate and still prefers runs that diverge later.

The best parameters are exact binary floats: re-running them
(:meth:`TuneResult.replay`) gives the same objective to the last bit.
"""

from __future__ import annotations

import math
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from ..scenario.config import ConfigError, Controller, Scenario
from ..scenario.fields import resolve_field
from ..scenario.load import with_values
from ..sim.batch import BatchResult, run_batch, simulate_batch
from ..sim.executor import get_executor
from ..sim.metrics import BASE_METRICS
from ..sim.timeresp import _controller, as_scenario
from .ga import GAOptions, genetic_algorithm

METHODS = ("de", "ga")


# ---- parameters and objective ----------------------------------------------------------

def parse_param(text: str) -> tuple[str, float, float]:
    """``"c=0.1:5"`` → ``("c", 0.1, 5.0)``; refuses empty or inverted bounds."""
    name, sep, rng = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ConfigError(f"--param {text!r}: expected NAME=LOW:HIGH, e.g. c=0.1:5")
    lo_s, sep, hi_s = rng.partition(":")
    if not sep:
        raise ConfigError(f"--param {text!r}: expected NAME=LOW:HIGH, e.g. {name}=0.1:5")
    try:
        lo, hi = float(lo_s), float(hi_s)
    except ValueError:
        raise ConfigError(f"--param {name}: bounds {rng!r} are not two numbers") from None
    check_bounds(name, lo, hi)
    return name, lo, hi


def check_bounds(name: str, lo: float, hi: float) -> None:
    """Bounds must be finite with ``low < high``."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ConfigError(f"parameter {name}: bounds [{lo!r}, {hi!r}] must be finite")
    if not lo < hi:
        what = "empty" if lo == hi else "inverted"
        raise ConfigError(f"parameter {name}: bounds [{lo!r}, {hi!r}] are {what}; "
                          "need LOW < HIGH")


def parse_objective(spec: str | Mapping[str, float], metric_names: Sequence[str]
                    ) -> dict[str, float]:
    """Objective terms ``{index: weight}``.

    ``spec`` is an index name (``"itae"``), a weighted sum (``"itae + 0.05*overshoot"``)
    or a mapping.  Every name must be one of ``metric_names``.
    """
    if isinstance(spec, Mapping):
        terms = {}
        for k, v in spec.items():
            if isinstance(v, (bool, str)) or not isinstance(v, (int, float, np.number)):
                raise ConfigError(f"objective: weight of {k} = {v!r} is not a number")
            terms[str(k)] = float(v)
    elif not isinstance(spec, str):
        raise ConfigError(f"objective {spec!r}: expected an index name, a weighted sum such "
                          "as 'itae + 0.05*overshoot' or a mapping {index: weight}")
    else:
        terms = {}
        text = spec.replace(" ", "")
        if not text:
            raise ConfigError("objective: empty")
        for part in re.split(r"(?<!\d[eE])\+", text):
            m = re.fullmatch(r"(?:([0-9.eE\-]+)\*)?([A-Za-z_][A-Za-z0-9_]*)", part)
            if not m:
                raise ConfigError(f"objective {spec!r}: cannot read term {part!r} "
                                  "(expected NAME or WEIGHT*NAME joined by +)")
            try:
                w = float(m.group(1)) if m.group(1) else 1.0
            except ValueError:
                raise ConfigError(f"objective {spec!r}: weight {m.group(1)!r} of "
                                  f"{m.group(2)} is not a number") from None
            terms[m.group(2)] = terms.get(m.group(2), 0.0) + w
    if not terms:
        raise ConfigError("objective: no terms")
    for name, w in terms.items():
        if name not in metric_names:
            raise ConfigError(f"objective: unknown index {name!r} (have "
                              f"{', '.join(metric_names)})")
        if not math.isfinite(w):
            raise ConfigError(f"objective: weight of {name} = {w!r} is not finite")
    return terms


def objective_values(res: BatchResult, terms: Mapping[str, float], penalty: float
                     ) -> np.ndarray:
    """Objective of each set of a batch (penalised where it is not defined)."""
    val = np.zeros(len(res))
    for name, w in terms.items():
        val = val + w * res.metric(name)
    n = float(res.n_steps or max(1, int(res.steps.max(initial=1))))
    frac = np.clip(np.where(res.valid, res.steps, 0) / n, 0.0, 1.0)
    bad = ~(res.valid & res.stable & np.isfinite(val))
    return np.where(bad, penalty * (2.0 - frac), val)


# ---- result ------------------------------------------------------------------------------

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
        Objective value of ``best`` (``inf`` if nothing was evaluated).
    metrics : dict
        Every index of the best run.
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
    scenario: Scenario = field(repr=False, default=None)
    controller: str = ""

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
            "elapsed_s": self.elapsed_s,
            "history": [{k: num(v) if isinstance(v, float) else v for k, v in h.items()}
                        for h in self.history],
            "config": self.config,
        }

    def replay(self, executor: Any = None) -> float:
        """Simulate :attr:`best` again and return its objective (equal to :attr:`objective`)."""
        res = simulate_batch(self.scenario, {k: [v] for k, v in self.best.items()},
                             controller=self.controller, on_invalid="mark",
                             executor=executor)
        terms = self.config["objective"]
        return float(objective_values(res, terms, self.config["penalty"])[0])

    def plot(self):
        """Convergence figure: best objective against generation (log scale)."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.0, 3.6), layout="constrained")
        g = [h["generation"] for h in self.history]
        b = [h["best"] for h in self.history]
        ax.step(g, b, where="post", color="C0")
        if b and min(b) > 0:
            ax.set_yscale("log")
        ax.set_xlabel("generation")
        ax.set_ylabel("best " + self.config["objective_text"])
        ax.set_title(f"{self.config['scenario']} / {self.controller}: {self.method.upper()}, "
                     f"seed {self.seed}, {self.nfev} runs ({self.stop})", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        return fig

    def save(self, out_dir: str | Path) -> list[Path]:
        """Write ``tune.json`` and ``convergence.png`` to ``out_dir`` (atomically)."""
        import matplotlib.pyplot as plt

        from ..output.files import save_figure, write_json

        out = Path(out_dir)
        paths = [write_json(out / "tune.json", self.to_dict())]
        fig = self.plot()
        try:
            paths.append(save_figure(fig, out / "convergence.png", dpi=120))
        finally:
            plt.close(fig)
        return paths


# ---- evaluation --------------------------------------------------------------------------

class _Evaluator:
    """Evaluates populations as batches, remembering the best set and the history."""

    def __init__(self, scn: Scenario, ctrl: str, names: list[str], terms: dict[str, float],
                 penalty: float, executor, progress, callback) -> None:
        self.scn, self.ctrl, self.names = scn, ctrl, names
        self.terms, self.penalty = terms, penalty
        self.executor, self.progress, self.callback = executor, progress, callback
        self.best_x: np.ndarray | None = None
        self.best_f = math.inf
        self.best_metrics: dict[str, float | None] = {}
        self.nfev = 0
        self.generation = -1
        self.history: list[dict[str, float]] = []
        self.t0 = time.perf_counter()

    def __call__(self, X: np.ndarray) -> np.ndarray:
        X = np.ascontiguousarray(X, dtype=float)
        res = run_batch(self.executor, self.scn, self.ctrl, self.names, X, on_invalid="mark")
        f = objective_values(res, self.terms, self.penalty)
        self.nfev += X.shape[0]
        self.generation += 1
        if f.size:
            i = int(np.argmin(f))
            if f[i] < self.best_f:
                self.best_f = float(f[i])
                self.best_x = X[i].copy()
                self.best_metrics = res.metrics_dict(i)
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


def print_progress(stream=None, every: int = 10) -> Callable[[TuneProgress], None]:
    """A progress display: one line per improvement (and every ``every`` generations)."""
    stream = stream or sys.stderr
    last = [math.inf]

    def show(p: TuneProgress) -> None:
        if p.best < last[0] or p.generation % every == 0:
            params = ", ".join(f"{k}={v:.5g}" for k, v in p.best_params.items())
            print(f"gen {p.generation:4d}  runs {p.nfev:7d}  {p.elapsed_s:7.1f} s  "
                  f"best {p.best:.6g}  [{params}]", file=stream, flush=True)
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
         out: str | Path | None = None) -> TuneResult:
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
        Index name (``"itae"``), weighted sum (``"itae + 0.01*overshoot"``) or
        ``{name: weight}``; names from :data:`tdeadrc.sim.metrics.BASE_METRICS` and the
        scenario's overshoot windows.
    horizon : float, optional
        Simulate and integrate over ``[0, horizon]`` s (sets ``simulation.t_final`` and
        ``metrics.horizon``); default: the scenario's own.
    method : {"de", "ga"}
        Differential evolution (default) or the MATLAB-like genetic algorithm.
    seed : int or None
        Seed of the search; the same seed gives the same result.
    penalty : float
        Objective of a failed candidate (scaled by ``2 − completed fraction``).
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

    Raises
    ------
    ConfigError
        Unknown field, bad bounds (empty, inverted, or a bound the field refuses), bad
        objective — before any run.
    """
    if method not in METHODS:
        raise ConfigError(f"method = {method!r}: must be one of {', '.join(METHODS)}")
    if isinstance(penalty, (bool, str)) or not (math.isfinite(penalty) and penalty > 0):
        raise ConfigError(f"penalty = {penalty!r}: must be a positive number")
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
    metric_names = BASE_METRICS + tuple(scn.overshoot_windows())
    terms = parse_objective(objective, metric_names)
    _check_bound_values(scn, ctrl.name, names, refs, lo, hi)

    if progress is True:
        progress = print_progress()
    elif progress is False:
        progress = None
    config = {
        "scenario": scn.name, "controller": ctrl.name, "method": method, "seed": seed,
        "objective": terms, "objective_text": (objective if isinstance(objective, str)
                                               else " + ".join(f"{w}*{k}" for k, w in
                                                               terms.items())),
        "horizon": scn.horizon(), "t_final": scn.simulation.t_final, "penalty": penalty,
        "params": {n: {"path": r.path, "low": float(a), "high": float(b)}
                   for n, r, a, b in zip(names, refs, lo, hi)},
    }
    stop = "converged"
    err: BaseException | None = None
    with get_executor(executor) as ex:
        config["executor"] = ex.describe()
        ev = _Evaluator(scn, ctrl.name, names, terms, penalty, ex, progress, callback)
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
    result = TuneResult(
        method=method, seed=seed, names=names, paths={n: r.path for n, r in zip(names, refs)},
        bounds={n: (float(a), float(b)) for n, a, b in zip(names, lo, hi)},
        best=ev.best_params(), objective=ev.best_f, metrics=ev.best_metrics,
        history=ev.history, nfev=ev.nfev, generations=max(0, ev.generation),
        elapsed_s=time.perf_counter() - ev.t0, stop=stop, config=config, scenario=scn,
        controller=ctrl.name)
    if out is not None:
        result.save(out)
    if err is not None:
        raise err
    return result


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


__all__ = ["GAOptions", "TuneProgress", "TuneResult", "genetic_algorithm", "objective_values",
           "parse_objective", "parse_param", "print_progress", "tune"]
