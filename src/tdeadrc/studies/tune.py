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
``sat_time``) and the margins of the exact-delay linearisation (``delay_margin``,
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
import re
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..scenario.config import ConfigError, Controller, Scenario
from ..scenario.fields import resolve_field
from ..scenario.load import with_values
from ..sim.batch import BatchResult, run_batch, simulate_batch
from ..sim.executor import get_executor
from ..sim.metrics import BASE_METRICS
from ..sim.timeresp import _controller
from .ga import GAOptions, genetic_algorithm
from .tally import BoundWarning, Tally, TuneError, bound_message, on_bound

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
        terms = {str(k): float(v) for k, v in spec.items()}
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
            w = float(m.group(1)) if m.group(1) else 1.0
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


def raw_objective(res: BatchResult, terms: Mapping[str, float]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``(value, good)``: the objective of each set and whether it counts (a valid,
    converged run with a defined value)."""
    val = np.zeros(len(res))
    for name, w in terms.items():
        val = val + w * res.metric(name)
    good = res.valid & res.converged & np.isfinite(val)
    return val, good


def objective_values(res: BatchResult, terms: Mapping[str, float], penalty: float
                     ) -> np.ndarray:
    """Objective of each set of a batch, penalised where it does not count (invalid, not
    converged, or undefined); what the search minimises."""
    val, good = raw_objective(res, terms)
    n = float(res.n_steps or max(1, int(res.steps.max(initial=1))))
    frac = np.clip(np.where(res.valid, res.steps, 0) / n, 0.0, 1.0)
    return np.where(good, val, penalty * (2.0 - frac))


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

    def scenario(self) -> Scenario:
        """The base scenario (horizon applied) with :attr:`best` in place: what
        ``tuned.toml`` holds; simulating it reproduces :attr:`objective` exactly."""
        from .evaluate import dotted_path

        if not self.best:
            raise TuneError("no tuned values: the search found no feasible candidate")
        scn = self.base_scenario
        c = scn.controller(self.controller)
        return with_values(scn, {dotted_path(scn, resolve_field(scn, c, n).keys): float(v)
                                 for n, v in self.best.items()})

    def simulate(self, record: bool = True):
        """:func:`tdeadrc.simulate` of the tuned controller on :meth:`scenario`."""
        from ..sim.timeresp import simulate

        return simulate(self.scenario(), self.controller, record=record)

    def margins(self):
        """:class:`~tdeadrc.analysis.margins.Margins` of the tuned loop (exact delays, loop
        broken at the plant input)."""
        from ..analysis.freqresp import LinearLoop

        scn = self.scenario()
        return LinearLoop(scn, scn.controller(self.controller)).margins()

    def toml(self) -> str:
        """:meth:`scenario` as TOML (``tuned.toml``), headed by what was tuned."""
        from ..scenario.toml import scenario_toml

        head = (f"# tuned by tdeadrc tune ({self.method}, seed {self.seed}): "
                f"{self.config['objective_text']} = {self.objective!r}\n# "
                + ", ".join(f"{self.paths[k]} = {v!r}" for k, v in self.best.items()) + "\n")
        return head + scenario_toml(self.scenario())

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
            paths.append(write_text(out / "tuned.toml", self.toml()))
        fig = self.plot()
        try:
            paths.append(save_figure(fig, out / "convergence.png", dpi=120))
        finally:
            plt.close(fig)
        return paths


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

def _param_table(params) -> list[tuple[str, float, float]]:
    if isinstance(params, Mapping):
        items = [(str(k), float(v[0]), float(v[1])) for k, v in params.items()]
        for name, lo, hi in items:
            check_bounds(name, lo, hi)
        return items
    return [parse_param(p) if isinstance(p, str) else (str(p[0]), float(p[1]), float(p[2]))
            for p in params]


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
        evaluated too.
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
    if not (math.isfinite(penalty) and penalty > 0):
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

    ctrl = _controller(scenario, controller)
    scn = scenario
    if horizon is not None:
        if not (math.isfinite(horizon) and horizon > 0):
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
    problem = Problem(scn, ctrl.name, names, parse_variants(variants, variant_grid),
                      aggregate, None)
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
    failure = None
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
        controller=ctrl.name, candidates=ev.counts(), on_bound=list(near), problem=problem)
    if len(problem.variants) > 1:
        config["variant_metrics"] = ev.best_variants
    if best and margins:
        try:
            result.tuned_margins = {k: v for k, v in margin_values(
                result.scenario(), ctrl.name).items() if k in ("gain_margin_db",
                                                               "phase_margin",
                                                               "delay_margin")}
        except Exception as e:      # reported, not fatal: the design itself is valid
            config["margins_error"] = f"{type(e).__name__}: {e}"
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
