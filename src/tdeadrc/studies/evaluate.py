"""Candidate evaluation shared by :func:`tdeadrc.studies.tune.tune` and
:func:`tdeadrc.studies.pareto.pareto`: variants, objective, constraints and margins.

A population ``X`` (candidates × tuned fields) is simulated as one batch per plant
*variant* (:func:`tdeadrc.sim.batch.run_batch`): the nominal scenario first, then each
variant (the scenario with some fields set, :func:`parse_variants`).  The controller is the
nominal design on every variant: a value it derives from a varied plant field (the default
``eso.design_delay`` follows the plant's delays) keeps its nominal value
(:func:`tdeadrc.studies.nominal.held_values`; ``Problem.held`` lists them), as in the
tuner's band and the margin confirmation.  A candidate *counts*
when every one of its runs is valid and converged (:mod:`tdeadrc.sim.status`) and its
objective is defined on every variant; the objective is then aggregated over the variants
(``"worst"``: the largest, ``"mean"``).  Constraints must hold on every variant.

Margins (:data:`tdeadrc.studies.objective.MARGIN_METRICS`) come from the exact-delay
linearisation of each variant, ~0.06–0.1 s each; they are computed only for candidates
that count, and are cached by parameter values.
"""

from __future__ import annotations

import itertools
import math
import re
from typing import Any, Sequence

import numpy as np

from ..scenario.config import ConfigError, Scenario
from ..scenario.fields import resolve_field
from ..scenario.load import parse_value, with_values
from ..sim.batch import BatchResult, run_batch
from .nominal import held_values
from .objective import MARGIN_NAMES, Constraint, Expression, margin_values

AGGREGATES = ("worst", "mean")


def dotted_path(scn: Scenario, keys: Sequence) -> str:
    """Field keys ``("controllers", 2, "eso", "b0")`` → ``"controllers.NAME.eso.b0"``
    (what :func:`tdeadrc.scenario.load.with_values` takes)."""
    parts = []
    for i, k in enumerate(keys):
        if isinstance(k, int) and i == 1 and keys[0] == "controllers":
            parts.append(scn.controllers[k].name)
        else:
            parts.append(str(k))
    return ".".join(parts)


def absolute_path(scn: Scenario, controller: str, name: str) -> str:
    """An alias or a controller-relative path as an absolute dotted path; a path that is not
    a numeric field (``plant.num``) is passed on as given."""
    try:
        ref = resolve_field(scn, scn.controller(controller), name)
    except ConfigError:
        return name
    return dotted_path(scn, ref.keys)


_SPLIT = re.compile(r"[,;](?=\s*[A-Za-z_][\w.\-]*\s*=)")


def parse_variants(variants: Sequence[str | dict] | None = (),
                   grid: Sequence[str] | None = ()) -> list[dict[str, Any]]:
    """Plant variants as ``{path: value}`` mappings.

    ``variants``: each ``"PATH=VALUE"`` or several joined by ``,`` / ``;``
    (``"plant.input_delay=0.025,plant.num=[12.0]"``; values as in ``--set``), or a mapping.
    ``grid``: ``"PATH=a:b:n"`` or ``"PATH=v1,v2,..."`` axes (as ``sweep --grid``); their full
    factorial product is added.
    """
    from ..studies.sweep import parse_grid

    out: list[dict[str, Any]] = []
    for v in variants or ():
        if isinstance(v, dict):
            out.append(dict(v))
            continue
        d: dict[str, Any] = {}
        for part in _SPLIT.split(v):
            k, sep, val = part.partition("=")
            if not sep or not k.strip() or not val.strip():
                raise ConfigError(f"--variant {v!r}: expected PATH=VALUE[,PATH=VALUE...], "
                                  "e.g. plant.output_delay=0.12")
            d[k.strip()] = parse_value(val.strip())
        out.append(d)
    axes = [parse_grid(g) for g in grid or ()]
    if axes:
        from ..sim.limits import check_points

        check_points(math.prod(len(vals) for _, vals, _ in axes),
                     "--variant-grid " + " x ".join(f"{n}: {len(v)}" for n, v, _ in axes),
                     "use fewer variant points")
        for combo in itertools.product(*(vals for _, vals, _ in axes)):
            out.append({name: float(x) for (name, _, _), x in zip(axes, combo)})
    return out


def variant_label(v: dict[str, Any]) -> str:
    return ", ".join(f"{k}={val!r}" for k, val in v.items()) or "nominal"


class Problem:
    """Evaluates candidates on every variant.

    Parameters
    ----------
    scn : Scenario
        The nominal scenario (horizon already applied).
    controller : str
    names : list of str
        Tuned fields (as :func:`tdeadrc.sim.batch.run_batch` takes them).
    variants : list of dict
        ``{path: value}`` per extra variant (the nominal one is always first).
    """

    def __init__(self, scn: Scenario, controller: str, names: list[str],
                 variants: Sequence[dict[str, Any]], aggregate: str, executor) -> None:
        if aggregate not in AGGREGATES:
            raise ConfigError(f"aggregate = {aggregate!r}: must be one of "
                              f"{', '.join(AGGREGATES)}")
        self.scn, self.ctrl, self.names = scn, controller, names
        self.aggregate, self.ex = aggregate, executor
        self.variants: list[dict[str, Any]] = [{}] + [dict(v) for v in variants]
        self.scenarios: list[Scenario] = [scn]
        tuned = {dotted_path(scn, resolve_field(scn, scn.controller(controller), n).keys)
                 for n in names}
        nominal = scn.controller(controller)
        #: per variant, the values the controller derives from the varied plant fields,
        #: held at their nominal values (the controller as designed, :mod:`.nominal`)
        self.held: list[dict[str, float]] = [{}]
        for v in self.variants[1:]:
            a = {absolute_path(scn, controller, k): val for k, val in v.items()}
            clash = sorted(set(a) & tuned)
            if clash:
                raise ConfigError(f"--variant {variant_label(v)}: sets the tuned field "
                                  f"{', '.join(clash)}")
            held = {}
            for path, value in held_values(nominal, a).items():
                full = dotted_path(scn, resolve_field(scn, nominal, path).keys)
                if full not in a and full not in tuned:   # set by the user or the tuner
                    a[full] = value
                    held[path] = value
            self.held.append(held)
            try:
                self.scenarios.append(with_values(scn, a))
            except ConfigError as e:
                raise ConfigError(f"--variant {variant_label(v)}: {e}") from None
        self.objective: Expression | None = None
        self._margins: dict[tuple, dict[str, float]] = {}
        self.margin_evals = 0
        self.margin_seconds = 0.0

    @property
    def n_variants(self) -> int:
        return len(self.scenarios)

    def run(self, X: np.ndarray) -> list[BatchResult]:
        """One batch per variant, in order."""
        return [run_batch(self.ex, s, self.ctrl, self.names, X, on_invalid="mark")
                for s in self.scenarios]

    def metric_names(self) -> tuple[str, ...]:
        """Index names objectives and constraints may use."""
        from ..sim.loop import EFFORT_METRICS
        from ..sim.metrics import BASE_METRICS

        return (BASE_METRICS + tuple(self.scn.window_metrics()) + EFFORT_METRICS
                + MARGIN_NAMES)

    @staticmethod
    def columns(results: list[BatchResult]) -> dict[str, np.ndarray]:
        """``{index: (candidates, variants)}`` of the batch indices."""
        first = results[0]
        return {n: np.column_stack([r.metric(n) for r in results])
                for n in first.metric_names}

    @staticmethod
    def runs_ok(results: list[BatchResult]) -> np.ndarray:
        """Every run of the candidate valid and converged, shape ``(candidates,)``."""
        ok = np.ones(len(results[0]), dtype=bool)
        for r in results:
            ok &= r.valid & r.converged
        return ok

    @staticmethod
    def completed(results: list[BatchResult]) -> np.ndarray:
        """Smallest completed fraction of the candidate's runs (for the penalty)."""
        fr = []
        for r in results:
            n = float(r.n_steps or max(1, int(r.steps.max(initial=1))))
            fr.append(np.clip(np.where(r.valid, r.steps, 0) / n, 0.0, 1.0))
        return np.min(np.column_stack(fr), axis=1)

    def margins_of(self, x: np.ndarray) -> list[dict[str, float]]:
        """Margins of candidate ``x`` on every variant (cached)."""
        import time

        out = []
        for j, s in enumerate(self.scenarios):
            key = (j,) + tuple(float(v) for v in x)
            if key not in self._margins:
                t0 = time.perf_counter()
                c = s.controller(self.ctrl)
                a = {dotted_path(s, resolve_field(s, c, n).keys): float(v)
                     for n, v in zip(self.names, x)}
                try:
                    self._margins[key] = margin_values(with_values(s, a), self.ctrl)
                except Exception:       # no linearisation at this point: no margins
                    self._margins[key] = {n: math.nan for n in MARGIN_NAMES}
                self.margin_evals += 1
                self.margin_seconds += time.perf_counter() - t0
            out.append(self._margins[key])
        return out

    def fill_margins(self, cols: dict[str, np.ndarray], X: np.ndarray, rows) -> None:
        """Put the margins of candidates ``rows`` into ``cols`` (``NaN`` elsewhere)."""
        n, V = X.shape[0], self.n_variants
        for name in MARGIN_NAMES:
            cols.setdefault(name, np.full((n, V), np.nan))
        for i in rows:
            for j, m in enumerate(self.margins_of(X[i])):
                for name in MARGIN_NAMES:
                    cols[name][i, j] = m[name]

    def aggregate_values(self, expr: Expression, cols: dict[str, np.ndarray]) -> np.ndarray:
        """The expression per candidate, aggregated over the variants (``NaN`` if undefined
        on any)."""
        v = expr(cols)
        if v.ndim == 1:
            return v
        if np.isnan(v).any(axis=1).all():
            return np.full(v.shape[0], np.nan)
        with np.errstate(invalid="ignore"):
            agg = v.max(axis=1) if self.aggregate == "worst" else v.mean(axis=1)
        return np.where(np.isnan(v).any(axis=1), np.nan, agg)

    @staticmethod
    def violation(constraints: Sequence[Constraint], cols: dict[str, np.ndarray]
                  ) -> tuple[np.ndarray, np.ndarray]:
        """``(holds, size)`` per candidate: every constraint on every variant, and the sum
        of relative violations (``inf`` where a constraint is undefined)."""
        n = next(iter(cols.values())).shape[0]
        ok = np.ones(n, dtype=bool)
        size = np.zeros(n)
        for c in constraints:
            s = c.slack(cols)
            h = c.holds(cols)
            ok &= h.all(axis=1) if h.ndim == 2 else h
            with np.errstate(invalid="ignore"):
                v = np.where(np.isnan(s), np.inf, np.maximum(0.0, -s) / c.scale())
            size += v.sum(axis=1) if v.ndim == 2 else v
        return ok, size


def needs_margins(*exprs) -> bool:
    return any(getattr(e, "uses_margins", False) for e in exprs)


__all__ = ["AGGREGATES", "Problem", "absolute_path", "dotted_path", "needs_margins",
           "parse_variants", "variant_label"]
