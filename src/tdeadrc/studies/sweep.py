"""Parameter sweeps: full factorial grids over any numeric fields, as tidy tables and plots.

A sweep runs every selected controller of a scenario on every point of a grid (the
Cartesian product of one list of values per field), each controller as one batch
(:func:`tdeadrc.sim.batch.simulate_batch`).  Grids come from ``--grid`` arguments or from the
scenario's ``[sweep]`` table (its ``path``/``values``, ``per_controller`` and ``grid``).

Grid syntax, per field: ``a:b:n`` (``n`` points from ``a`` to ``b``, linear),
``a:b:n:log`` (geometric, ``a, b > 0``) or a comma list ``v1,v2,...``.

Field names are those of :mod:`tdeadrc.scenario.fields`; a controller-relative path (``tde.eta``)
is applied to each controller swept.

This module also provides the report section of the two shipped studies
(:func:`report_part`): the TDE sensitivity study over ``(η, L)`` and the plant-delay
robustness study (Section 4.6 on a fine grid of ``τs``).
"""

from __future__ import annotations

import csv
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..output.files import atomic_write, out_path, save_figure, write_json
from ..scenario.config import ConfigError, Scenario
from ..scenario.fields import resolve_field
from ..sim.batch import BatchResult, simulate_batch
from ..sim.executor import get_executor
from ..sim.limits import check_points
from ..sim.status import CONVERGED, DIVERGED, OSCILLATING
from .nominal import swept_follows

#: the studies shipped as scenarios, run by :func:`report_part`
STUDIES = ("study-tde-sensitivity", "study-delay-robustness")


#: grid points per batch call of a sweep: what an interrupt can lose at most
CHUNK = 4096

# ---- grids -------------------------------------------------------------------------------

def grid_values(spec: str | Sequence[float], name: str = "grid") -> tuple[list[float], bool]:
    """Values of one grid axis and whether it is logarithmic.

    Parameters
    ----------
    spec : str or sequence of float
        ``"a:b:n"``, ``"a:b:n:log"``, ``"v1,v2,..."`` or a list.
    name : str
        The field, for error messages.

    Raises
    ------
    ConfigError
        Unreadable spec, a grid with no points, non-finite values, or a log grid that
        does not stay positive.
    """
    if not isinstance(spec, str):
        vals = [float(v) for v in spec]
        log = False
    else:
        text = spec.strip()
        if ":" in text:
            parts = text.split(":")
            log = len(parts) == 4 and parts[3].strip().lower() == "log"
            if len(parts) not in (3, 4) or (len(parts) == 4 and not log):
                raise ConfigError(f"grid {name}={spec!r}: expected a:b:n, a:b:n:log or a "
                                  "comma list")
            try:
                a, b = float(parts[0]), float(parts[1])
                n_f = float(parts[2])
            except ValueError:
                raise ConfigError(f"grid {name}={spec!r}: a, b and n must be numbers") from None
            if not n_f.is_integer() or n_f < 1:
                raise ConfigError(f"grid {name}={spec!r}: n = {parts[2].strip()} must be a "
                                  "whole number of points >= 1")
            n = int(n_f)
            check_points(n, f"grid {name}={spec!r}", "use fewer points")
            if n == 1 and a != b:
                raise ConfigError(f"grid {name}={spec!r}: one point needs a = b")
            if log:
                if not (a > 0 and b > 0):
                    raise ConfigError(f"grid {name}={spec!r}: a log grid needs a, b > 0")
                vals = np.geomspace(a, b, n).tolist()
            else:
                vals = np.linspace(a, b, n).tolist()
        else:
            items = [t.strip() for t in text.split(",") if t.strip()]
            try:
                vals = [float(t) for t in items]
            except ValueError:
                raise ConfigError(f"grid {name}={spec!r}: not a comma list of numbers") from None
            log = False
    if not vals:
        raise ConfigError(f"grid {name}={spec!r}: the grid has no points")
    bad = [v for v in vals if not math.isfinite(v)]
    if bad:
        raise ConfigError(f"grid {name}={spec!r}: value {bad[0]!r} is not finite")
    if len(set(vals)) != len(vals):
        raise ConfigError(f"grid {name}={spec!r}: repeated values")
    return vals, log


def parse_grid(text: str) -> tuple[str, list[float], bool]:
    """A ``--grid`` argument ``NAME=SPEC`` → ``(name, values, log)``."""
    name, sep, spec = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ConfigError(f"--grid {text!r}: expected NAME=a:b:n[:log] or NAME=v1,v2,...")
    vals, log = grid_values(spec, name)
    return name, vals, log


@dataclass
class Axis:
    """One swept field: name as given, dotted path, values, log spacing."""

    name: str
    values: list[float]
    log: bool = False
    path: str = ""
    per_controller: dict[str, list[float]] = field(default_factory=dict)

    def values_for(self, controller: str) -> list[float]:
        return self.per_controller.get(controller, self.values)


def axes_from_scenario(scn: Scenario) -> list[Axis]:
    """The grid of a scenario's ``[sweep]`` table (empty if it has none)."""
    sw = scn.sweep
    if sw is None:
        return []
    first, _ = grid_values(sw.values, sw.path)
    axes = [Axis(sw.path, first, _looks_log(first), per_controller={
        k: grid_values(v, f"{sw.path} ({k})")[0] for k, v in sw.per_controller.items()})]
    for name, spec in sw.grid.items():
        vals, log = grid_values(spec, name)
        axes.append(Axis(name, vals, log or _looks_log(vals)))
    return axes


def _looks_log(vals: Sequence[float]) -> bool:
    v = np.asarray(vals, dtype=float)
    return bool(v.size > 2 and np.all(v > 0) and v.max() / v.min() >= 100)


def _as_axes(grid) -> list[Axis]:
    if grid is None:
        return []
    if isinstance(grid, Mapping):
        axes = []
        for name, spec in grid.items():
            vals, log = grid_values(spec, name)
            axes.append(Axis(str(name), vals, log or (not isinstance(spec, str)
                                                      and _looks_log(vals))))
        return axes
    out = []
    for g in grid:
        if isinstance(g, Axis):
            out.append(g)
        else:
            name, vals, log = parse_grid(g)
            out.append(Axis(name, vals, log))
    return out


# ---- running -----------------------------------------------------------------------------

@dataclass
class SweepResult:
    """All runs of a sweep.

    Attributes
    ----------
    scenario : str
        Scenario name.
    axes : list of Axis
        Swept fields in grid order.
    controllers : list of str
    batches : dict
        Controller → its :class:`~tdeadrc.sim.batch.BatchResult` (sets in grid order, the
        last axis varying fastest).
    """

    scenario: str
    axes: list[Axis]
    controllers: list[str]
    batches: dict[str, BatchResult]
    #: stopped by an interrupt (Ctrl-C, SIGTERM): ``batches`` holds the runs finished by
    #: then, whole chunks of :data:`CHUNK` grid points in grid order
    interrupted: bool = False
    follows: dict[str, dict[str, str]] = field(default_factory=dict)  # nominal.swept_follows

    @property
    def metric_names(self) -> tuple[str, ...]:
        return next(iter(self.batches.values())).metric_names

    def columns(self) -> list[str]:
        """Header of the tidy table."""
        return (["controller"] + [a.name for a in self.axes]
                + ["status", "converged", "diverged_at"] + list(self.metric_names))

    def rows(self) -> list[dict[str, Any]]:
        """One record per (controller, grid point); ``None`` for undefined numbers.

        ``status`` is converged / oscillating / diverged; the metrics of a run that did not
        converge are kept (they describe an oscillating or diverging response).
        """
        out = []
        for c in self.controllers:
            b = self.batches[c]
            div = b.diverged_at
            names = b.status_names()
            for i in range(len(b)):
                rec: dict[str, Any] = {"controller": c}
                for j, a in enumerate(self.axes):
                    rec[a.name] = float(b.values[i, j])
                rec["status"] = names[i]
                rec["converged"] = bool(b.converged[i])
                rec["diverged_at"] = None if math.isnan(div[i]) else float(div[i])
                rec.update(b.metrics_dict(i))
                out.append(rec)
        return out

    def to_csv(self, path: str | Path) -> Path:
        """Tidy CSV (atomically): one row per run, empty cells for undefined values."""
        cols = self.columns()
        rows = self.rows()

        def write(f):
            w = csv.writer(f)
            w.writerow(cols)
            for r in rows:
                w.writerow(["" if r[c] is None else
                            (repr(r[c]) if isinstance(r[c], float) else
                             str(r[c]).lower() if isinstance(r[c], bool) else r[c])
                            for c in cols])

        return atomic_write(path, write)

    def to_parquet(self, path: str | Path) -> Path | None:
        """The same table as Parquet when pyarrow is installed (else ``None``)."""
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            return None
        rows = self.rows()
        table = pa.table({c: [r[c] for r in rows] for c in self.columns()})
        return atomic_write(path, lambda f: pq.write_table(table, f), binary=True)

    def axis_name(self, name: str) -> str:
        """The swept field called ``name``, its dotted path or its alias (as swept)."""
        from ..scenario.fields import ALIASES

        for a in self.axes:
            if name in (a.name, a.path) or ALIASES.get(name, name) in (a.name, a.path):
                return a.name
        raise KeyError(f"{name!r} is not a swept field (have {[a.name for a in self.axes]})")

    def grid_of(self, controller: str, metric: str, x: str, y: str | None = None,
                fixed: Mapping[str, float] | None = None
                ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
        """``(xs, ys, values, status)`` of one controller on the ``x`` (, ``y``) axes.

        Other axes are held at ``fixed`` (default: their first value).  ``values`` and
        ``status`` (codes of :mod:`tdeadrc.sim.status`; ``-1`` where there is no run) have
        shape ``(len(xs),)`` or ``(len(ys), len(xs))``.
        """
        b = self.batches[controller]
        names = [a.name for a in self.axes]
        x = self.axis_name(x)
        y = None if y is None else self.axis_name(y)
        fixed = {self.axis_name(k): v for k, v in (fixed or {}).items()}
        sel = np.ones(len(b), dtype=bool)
        for j, a in enumerate(self.axes):
            if a.name in (x, y):
                continue
            v = fixed.get(a.name, a.values_for(controller)[0])
            sel &= b.values[:, j] == v
        jx = names.index(x)
        xs = np.array(sorted(set(b.values[sel, jx])))
        m = b.metric(metric)
        if y is None:
            vals = np.full(xs.size, np.nan)
            st = np.full(xs.size, -1, dtype=np.int64)
            for i in np.flatnonzero(sel):
                k = np.searchsorted(xs, b.values[i, jx])
                vals[k], st[k] = m[i], b.status[i]
            return xs, None, vals, st
        jy = names.index(y)
        ys = np.array(sorted(set(b.values[sel, jy])))
        vals = np.full((ys.size, xs.size), np.nan)
        st = np.full((ys.size, xs.size), -1, dtype=np.int64)
        for i in np.flatnonzero(sel):
            kx = np.searchsorted(xs, b.values[i, jx])
            ky = np.searchsorted(ys, b.values[i, jy])
            vals[ky, kx], st[ky, kx] = m[i], b.status[i]
        return xs, ys, vals, st

    def plot(self, metric: str = "itae", x: str | None = None, y: str | None = None,
             controllers: Sequence[str] | None = None,
             fixed: Mapping[str, float] | None = None):
        """Line plot (one field) or heatmaps (two fields) of ``metric``; runs that did not
        converge are marked.

        Default axes: the first swept field and the second, if any (a heatmap); give only
        ``x`` for a line plot.  The line joins converged runs only; an oscillating run's
        value is an open circle off the line, a diverged run a ``×`` along the top edge.
        Heatmaps colour converged cells only: oscillating cells are light grey with ``○``,
        diverged cells dark grey with ``×`` (the colour scale is that of converged runs).
        """
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
        from matplotlib.colors import ListedColormap, LogNorm, Normalize

        from ..output.plotting import fixed_layout, flat_minor_ticks

        if metric not in self.metric_names:
            raise KeyError(f"no metric {metric!r}; have {list(self.metric_names)}")
        auto = x is None and y is None
        x = self.axis_name(x) if x else self.axes[0].name
        y = self.axis_name(y) if y else None
        if auto and len(self.axes) > 1:
            y = self.axes[1].name
        fixed = {self.axis_name(k): v for k, v in (fixed or {}).items()}
        ctrls = list(controllers or self.controllers)
        ax_by = {a.name: a for a in self.axes}
        held = {a.name: (fixed or {}).get(a.name, a.values[0]) for a in self.axes
                if a.name not in (x, y)}
        note = (", " + ", ".join(f"{k} = {v:g}" for k, v in held.items())) if held else ""
        if y is None:
            fig, ax = plt.subplots(figsize=(6.4, 3.8))
            # fixed margins [in]: fitting them to the labels costs more than the drawing
            fixed_layout(fig, left=0.85, right=0.15, bottom=0.55, top=0.3)
            for k, c in enumerate(ctrls):
                xs, _, vals, st = self.grid_of(c, metric, x, None, fixed)
                color = f"C{k}"
                ok = st == CONVERGED
                osc = st == OSCILLATING
                div = st == DIVERGED
                ax.plot(xs, np.where(ok, vals, np.nan), "o-", ms=3, color=color, label=c)
                if osc.any():
                    ax.plot(xs[osc], vals[osc], "o", mfc="none", color=color, ms=5)
                if div.any():
                    ax.plot(xs[div], np.full(div.sum(), 1.0), "x", color=color, ms=6,
                            transform=ax.get_xaxis_transform(), clip_on=False)
            if ax_by[x].log:
                ax.set_xscale("log")
            finite = [v for c in ctrls for v, q in zip(*self.grid_of(c, metric, x, None,
                                                                     fixed)[2:])
                      if np.isfinite(v) and v > 0 and q in (CONVERGED, OSCILLATING)]
            if finite and max(finite) / min(finite) > 50:
                ax.set_yscale("log")
            ax.set_xlabel(x)
            ax.set_ylabel(metric)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=8, title="○ : oscillating (value), × : diverged",
                      title_fontsize=8)
            ax.set_title(f"{self.scenario}: {metric} against {x}{note}", fontsize=9)
            flat_minor_ticks(fig)       # a log axis' minor ticks: one line, cheaper to draw
            return fig
        n = len(ctrls)
        fig, axs = plt.subplots(1, n, figsize=(4.4 * n + 0.8, 3.8), squeeze=False)
        # fixed margins [in] (see above); the colour bar takes its room from the panels
        fixed_layout(fig, left=0.85, right=0.75, bottom=0.55, top=0.45, wspace=0.95, ncols=n)
        grids = [self.grid_of(c, metric, x, y, fixed) for c in ctrls]
        allv = np.concatenate([g[2][np.isfinite(g[2]) & (g[3] == CONVERGED)] for g in grids])
        if allv.size and allv.min() > 0 and allv.max() / allv.min() > 20:
            norm = LogNorm(allv.min(), allv.max())
        elif allv.size:
            norm = Normalize(allv.min(), allv.max())
        else:
            norm = Normalize(0, 1)
        mesh = None
        for ax, c, (xs, ys, vals, st) in zip(axs[0], ctrls, grids):
            ex, ey = _edges(xs, ax_by[x].log), _edges(ys, ax_by[y].log)
            # non-converged cells: their own greys under the colour map, and a marker
            shade = np.ma.masked_where(st == CONVERGED, np.where(st == DIVERGED, 1.0, 0.0))
            ax.pcolormesh(ex, ey, shade, cmap=ListedColormap(["0.88", "0.55"]), vmin=0.0,
                          vmax=1.0, shading="flat")
            show = np.ma.masked_where(~((st == CONVERGED) & np.isfinite(vals)), vals)
            mesh = ax.pcolormesh(ex, ey, show, norm=norm, cmap="viridis", shading="flat")
            ky, kx = np.nonzero(st == OSCILLATING)
            ax.plot(xs[kx], ys[ky], "o", mfc="none", color="0.3", ms=4, ls="none")
            ky, kx = np.nonzero(st == DIVERGED)
            ax.plot(xs[kx], ys[ky], "x", color="0.1", ms=4, ls="none")
            if ax_by[x].log:
                ax.set_xscale("log")
            if ax_by[y].log:
                ax.set_yscale("log")
            ax.set_xlabel(x)
            ax.set_ylabel(y)
            ax.set_title(f"{c}", fontsize=9)
        if mesh is not None:
            fig.colorbar(mesh, ax=axs[0].tolist(), label=metric, fraction=0.05, pad=0.03)
        flat_minor_ticks(fig)           # the panels' and a log colour bar's (see above)
        fig.suptitle(f"{self.scenario}: {metric} over ({x}, {y}){note}; colour: converged "
                     "runs only; light grey ○: oscillating, dark grey ×: diverged", fontsize=9)
        return fig


def _edges(v: np.ndarray, log: bool) -> np.ndarray:
    """Cell edges around grid points (midpoints; geometric midpoints on a log axis)."""
    if v.size == 1:
        return np.array([v[0] * 0.9, v[0] * 1.1]) if log else np.array([v[0] - 0.5,
                                                                        v[0] + 0.5])
    w = np.log(v) if log else v.astype(float)
    mid = 0.5 * (w[1:] + w[:-1])
    e = np.concatenate([[w[0] - (mid[0] - w[0])], mid, [w[-1] + (w[-1] - mid[-1])]])
    return np.exp(e) if log else e


def sweep(scenario: Scenario, grid: Mapping[str, Any] | Sequence[str] | None = None, *,
          controllers: Sequence[str] | None = None, executor: Any = None,
          progress: Callable[[str], None] | None = None) -> SweepResult:
    """Run a full factorial sweep.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario.
    grid : mapping or sequence of str, optional
        ``{field: values or spec}`` or ``["field=spec", ...]``; default: the scenario's
        ``[sweep]`` table.  The last field varies fastest.
    controllers : sequence of str, optional
        Controllers to sweep (default: all of the scenario's).
    executor : optional
        Where the batches run (:func:`tdeadrc.sim.executor.get_executor`).
    progress : callable, optional
        Receives one message per controller.

    Raises
    ------
    ConfigError
        No grid, an unknown field, a grid with no points, or a value a field refuses
        (checked for every controller before any run starts).
    """
    axes = _as_axes(grid) if grid else axes_from_scenario(scenario)
    if not axes:
        raise ConfigError(f"sweep: scenario {scenario.name!r} has no [sweep] table; give "
                          "at least one --grid NAME=SPEC")
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        raise ConfigError(f"sweep: a field is swept twice ({names})")
    ctrls = list(controllers) if controllers else [c.name for c in scenario.controllers]
    for c in ctrls:
        scenario.controller(c)
    for c in ctrls:
        sizes = [len(a.values_for(c)) for a in axes]
        check_points(math.prod(sizes), f"sweep grid of {c} ("
                     + " x ".join(f"{a.name}: {s}" for a, s in zip(axes, sizes)) + ")",
                     "use fewer points per grid axis")
    from ..sim.batch import prepare

    # every field and every value, controller by controller, before the first run
    for c in ctrls:
        ctrl = scenario.controller(c)
        refs = [resolve_field(scenario, ctrl, n) for n in names]
        paths = [r.path for r in refs]
        if len(set(paths)) != len(paths):
            raise ConfigError(f"sweep: two grid names stand for one field ({paths})")
        for a, r in zip(axes, refs):
            a.path = r.path
            try:
                prepare(scenario, ctrl, [r], np.array(a.values_for(c), dtype=float)[:, None],
                        "raise")
            except ConfigError as e:
                raise ConfigError(f"sweep {c}: grid {a.name}: {str(e).split('): ', 1)[-1]}"
                                  ) from None
    follows = {c: swept_follows(scenario.controller(c), [a.path for a in axes]) for c in ctrls}
    batches = {}
    interrupted = False
    with get_executor(executor) as ex:
        for c in ctrls:
            table = np.array(list(itertools.product(*[a.values_for(c) for a in axes])),
                             dtype=float).reshape(-1, len(axes))
            if progress:
                progress(f"sweep {scenario.name}: {c}, {table.shape[0]} runs")
            # in chunks, so that an interrupt loses at most the chunk in progress
            parts = []
            try:
                for s in range(0, table.shape[0], CHUNK):
                    parts.append(simulate_batch(scenario, fields=names,
                                                values=table[s:s + CHUNK], controller=c,
                                                executor=ex))
                    if progress and table.shape[0] > CHUNK:
                        progress(f"sweep {scenario.name}: {c}, "
                                 f"{min(s + CHUNK, table.shape[0])} of {table.shape[0]} "
                                 "runs done")
            except KeyboardInterrupt:
                interrupted = True
            if parts:
                batches[c] = parts[0] if len(parts) == 1 else BatchResult.concat(parts)
            if interrupted:
                break
    return SweepResult(scenario.name, axes, [c for c in ctrls if c in batches], batches,
                       interrupted, {c: f for c, f in follows.items() if f})


def write_outputs(res: SweepResult, out_dir: str | Path, metrics: Sequence[str] = ("itae",),
                  x: str | None = None, y: str | None = None,
                  stop: dict[str, Any] | None = None) -> list[Path]:
    """``sweep.csv`` (+ ``sweep.parquet``), ``sweep.json`` and one figure per metric.

    An interrupted sweep writes the runs it finished, each file atomically, and says so in
    ``sweep.json`` (``"interrupted": true`` and the runs finished); no figures, whose grid
    would be partial.  ``stop`` (:func:`tdeadrc.studies.stopped.first_stop`) goes into
    ``sweep.json`` as ``first_stopped``.
    """
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    files = []
    if res.batches:
        files.append(res.to_csv(out / "sweep.csv"))
        pq = res.to_parquet(out / "sweep.parquet")
        if pq is not None:
            files.append(pq)
    files.append(write_json(out / "sweep.json", {
        "scenario": res.scenario, "controllers": res.controllers,
        "axes": [{"name": a.name, "path": a.path, "values": a.values, "log": a.log,
                  "per_controller": a.per_controller} for a in res.axes],
        "columns": res.columns() if res.batches else [],
        "interrupted": res.interrupted,
        "runs_finished": {c: len(b) for c, b in res.batches.items()},
        "first_stopped": stop, "derived_follow": res.follows}))
    if res.interrupted:
        return files
    # metric names include the scenario's own overshoot windows: user text
    pngs = [out_path(out, m, ".png", "metric") for m in metrics]
    for m, png in zip(metrics, pngs):
        fig = res.plot(m, x, y)
        try:
            files.append(save_figure(fig, png, dpi=120))
        finally:
            plt.close(fig)
    return files


__all__ = ["Axis", "STUDIES", "SweepResult", "axes_from_scenario", "grid_values",
           "parse_grid", "sweep", "write_outputs"]
