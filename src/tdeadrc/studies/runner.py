"""Running a scenario file end to end: every controller, every sweep value, outputs.

This is what ``tdeadrc run`` does; ``tdeadrc reproduce`` uses the same functions.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from ..blocks.hysteresis import duhem_response
from ..output.files import out_path, write_json
from ..output.tables import fmt, markdown_table
from ..scenario.config import HysteresisLoop, Scenario
from ..scenario.load import load_scenario, with_values
from ..sim.timeresp import Result, check_run_memory, simulate


@dataclass
class Case:
    """One simulated (controller, sweep value) pair of a scenario."""

    controller: str
    sweep: dict[str, float]
    result: Result

    def label(self) -> str:
        """Name of the run, also its CSV file's stem: ``controller[_field=value]``."""
        return case_label(self.controller, self.sweep)

    def summary(self) -> dict[str, Any]:
        out = self.result.summary()
        if self.sweep:
            out["sweep"] = dict(self.sweep)
        return out


def number_label(v: float) -> str:
    """``v`` as short as ``{:g}`` where that reads back exactly, else its exact ``repr``.

    Distinct values always get distinct labels (``1.0000001`` and ``1.0000002`` both have
    ``{:g}`` ``1``), and the usual ones stay short (``0.1``, ``100``, ``1e-05``).
    """
    v = float(v)
    short = f"{v:g}"
    return short if float(short) == v else repr(v)


def case_label(controller: str, sweep: dict[str, float]) -> str:
    """The label of :meth:`Case.label`, without running anything."""
    if not sweep:
        return controller
    return controller + "_" + "_".join(f"{k.split('.')[-1]}={number_label(v)}"
                                       for k, v in sweep.items())


def case_labels(scn: Scenario) -> list[str]:
    """Labels of every run of ``scn`` in :func:`run_cases` order.

    Raises
    ------
    ConfigError
        Two runs would share a label (and so a file name), also when they differ only in
        letter case (on a case-insensitive file system they would overwrite each other).
    """
    from ..scenario.config import ConfigError

    labels = []
    for ctrl in scn.controllers:
        if scn.sweep is None:
            labels.append(case_label(ctrl.name, {}))
            continue
        for v in scn.sweep.per_controller.get(ctrl.name, scn.sweep.values):
            labels.append(case_label(ctrl.name, {scn.sweep.path: v}))
    seen: dict[str, str] = {}
    for lab in labels:
        other = seen.get(lab.casefold())
        seen[lab.casefold()] = lab
        if other is not None:
            what = "twice" if other == lab else f"and {other!r} (equal but for letter case)"
            raise ConfigError(f"scenario {scn.name!r}: run {lab!r} appears {what}; each run "
                              "needs its own output file (repeated sweep value or "
                              "controller names?)")
    return labels


def _controller_path(path: str, controller: str) -> str:
    """A sweep path relative to a controller (``tde.eta``) as a scenario path."""
    from ..scenario.config import Controller

    head = path.split(".", 1)[0]
    if head in Controller.model_fields and head not in ("name", "structure"):
        return f"controllers.{controller}.{path}"
    return path


def run_cases(scn: Scenario, record: bool = True, progress=None) -> list[Case]:
    """Simulate every controller of ``scn``; with a ``[sweep]``, once per value."""
    cases = []
    for ctrl in scn.controllers:
        if scn.sweep is None:
            if progress:
                progress(f"{scn.name}: {ctrl.name}")
            cases.append(Case(ctrl.name, {}, simulate(scn, ctrl.name, record)))
            continue
        values = scn.sweep.per_controller.get(ctrl.name, scn.sweep.values)
        for v in values:
            if progress:
                progress(f"{scn.name}: {ctrl.name}, {scn.sweep.path} = {number_label(v)}")
            s2 = with_values(scn, {_controller_path(scn.sweep.path, ctrl.name): v})
            cases.append(Case(ctrl.name, {scn.sweep.path: v}, simulate(s2, ctrl.name, record)))
    return cases


@dataclass
class LoopResult:
    """Open-loop hysteresis response (Figure 1)."""

    spec: HysteresisLoop
    t: np.ndarray
    v: np.ndarray
    w: np.ndarray

    def summary(self) -> dict[str, Any]:
        """Range of ``w`` and the loop's width at ``v = 0`` on the last full period."""
        inp = self.spec.input
        period = 2 * math.pi / inp.omega
        last = self.t >= self.t[-1] - period
        v, w = self.v[last], self.w[last]
        ups = [w[i] for i in range(1, len(v)) if v[i - 1] < 0 <= v[i]]
        downs = [w[i] for i in range(1, len(v)) if v[i - 1] > 0 >= v[i]]
        width = (downs[-1] - ups[-1]) if ups and downs else None
        return {"scenario": self.spec.name, "kind": "hysteresis-loop",
                "w_min": float(self.w.min()), "w_max": float(self.w.max()),
                "loop_width_at_v0": None if width is None else float(width)}


def run_loop_experiment(spec: HysteresisLoop) -> LoopResult:
    """Drive the Duhem model with ``v = amplitude · sin(omega t)`` from ``v0 = w0 = 0``."""
    inp = spec.input
    n = int(round(inp.t_final / inp.dt)) + 1
    t = np.arange(n) * inp.dt
    v = inp.amplitude * np.sin(inp.omega * t)
    h = spec.hysteresis
    w = duhem_response(v, h.gamma, h.alpha, h.beta, 0.0, h.method)
    return LoopResult(spec, t, v, w)


def _cell(res, name: str) -> str:
    # a completed single-move run without a rise time or overshoot never got to its set
    # point: say so rather than leave the cell empty
    v = res.metrics.get(name)
    if v is None and res.metrics.get("itae") is not None and \
            res.scenario.reference.single_move:
        if name == "rise_time" or name.startswith("overshoot"):
            return "not reached"
        if name == "settling_time":
            return "not settled"
    return fmt(v)


def _print_table(cases: list[Case], stream) -> None:
    names = sorted({k for c in cases for k in c.result.metrics})
    order = [n for n in ("itae", "rise_time", "settling_time") if n in names] + \
        [n for n in names if n.startswith("overshoot")]
    header = ["run", "status"] + order
    rows = [[c.label(), c.result.status_text()] + [_cell(c.result, m) for m in order]
            for c in cases]
    print(markdown_table(header, rows), file=stream)
    for c in cases:
        if c.result.cause is not None:
            print(f"{c.label()}: {c.result.cause.text()}", file=stream)
    bad = [c for c in cases if not c.result.converged]
    if bad:
        print(f"{len(bad)} of {len(cases)} runs did not converge: their numbers describe an "
              "oscillating or diverging response (see the status column)", file=stream)


def only_controllers(scn: Scenario, names: Iterable[str] | None) -> Scenario:
    """``scn`` with only the controllers called ``names`` (in the scenario's order).

    ``None`` (or no names) keeps them all.

    Raises
    ------
    KeyError
        A name that is not one of the scenario's controllers (the message lists those).
    """
    names = list(names or ())
    if not names:
        return scn
    for n in names:
        scn.controller(n)  # an unknown name: one line naming it and listing the ones there are
    keep = [c for c in scn.controllers if c.name in set(names)]
    # the scenario was validated as a whole; dropping controllers keeps it valid (per-controller
    # sweep values of the dropped ones are simply not used)
    return scn.model_copy(update={"controllers": keep})


def run_scenario(source: str | Path, overrides: Iterable[str] = (), out_dir: Path | None = None,
                 quiet: bool = False, controllers: Iterable[str] | None = None,
                 written: list[Path] | None = None) -> dict[str, Any]:
    """Load, validate and run a scenario; optionally write its outputs into ``out_dir``.

    Everything is validated (and compiled into kernel inputs) before the first run, so bad
    input fails with a message and leaves no partial output behind.

    Parameters
    ----------
    controllers
        Names of the controllers to run (default: all of the scenario's).
    written
        If given, the path of every file written into ``out_dir`` is appended to it, in the
        order they were written.

    Returns
    -------
    dict
        JSON-ready summary: scenario name and one entry per run with its status
        (``status``, ``converged``, ``diverged_at``) and metrics (``null`` where not
        defined).
    """
    from ..output import figures
    from ..sim.build import compile_run

    spec = load_scenario(source, overrides if isinstance(overrides, str) else list(overrides))
    if isinstance(spec, HysteresisLoop) and controllers:
        from ..scenario.config import ConfigError

        raise ConfigError(f"--controller: scenario {spec.name!r} is an open-loop hysteresis "
                          "experiment; it has no controllers")
    if isinstance(spec, HysteresisLoop):
        from ..sim.limits import check_memory

        n = int(round(spec.input.t_final / spec.input.dt)) + 1
        # t, v, w and the model's work arrays; the figure and CSV about as much again
        check_memory(8 * n * (6 if out_dir is None else 12), f"a hysteresis loop of {n} steps",
                     "shorten input.t_final or increase input.dt")
        res = run_loop_experiment(spec)
        summary = res.summary()
        if out_dir is not None:
            from ..output.files import atomic_write

            def write(f):
                f.write("t,v,w\n")
                for row in zip(res.t, res.v, res.w):
                    f.write(",".join(repr(float(x)) for x in row) + "\n")

            paths = [atomic_write(out_dir / "loop.csv", write),
                     figures.hysteresis_loop(res.v, res.w, out_dir / "hysteresis_loop.png",
                                             spec.description),
                     write_json(out_dir / "summary.json", summary)]
            if written is not None:
                written.extend(Path(p) for p in paths)
        if not quiet:
            print(f"{spec.name}: w in [{summary['w_min']:.4f}, {summary['w_max']:.4f}], "
                  f"loop width at v = 0: {fmt(summary['loop_width_at_v0'])}", file=sys.stderr)
        return summary

    spec = only_controllers(spec, controllers)
    # refuse what cannot be simulated before any run (and before any allocation)
    check_run_memory(spec, len(spec.controllers) if spec.sweep is None else sum(
        len(spec.sweep.per_controller.get(c.name, spec.sweep.values)) for c in spec.controllers),
        record=out_dir is not None, extra_per_sample=6 if out_dir is not None else 0)
    for ctrl in spec.controllers:
        compile_run(spec, ctrl)
    if out_dir is not None:
        files = [out_path(out_dir, lab, ".csv", "run label") for lab in case_labels(spec)]
    cases = run_cases(spec, record=out_dir is not None)
    summary = {"scenario": spec.name, "experiment": spec.experiment,
               "runs": [c.summary() for c in cases]}
    if out_dir is not None:
        for c, f in zip(cases, files):
            c.result.to_csv(f)
        results = {c.label(): c.result for c in cases}
        paths = list(files) + [
            figures.responses(results, list(results), out_dir / "response.png",
                              spec.description),
            figures.responses(results, list(results), out_dir / "control.png",
                              spec.description, channel="u", ylabel="controller output u"),
            write_json(out_dir / "summary.json", summary)]
        if written is not None:
            written.extend(Path(p) for p in paths)
    if not quiet:
        _print_table(cases, sys.stdout)
    return summary
