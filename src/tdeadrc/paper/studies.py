"""The study part of the reproduction report: the TDE sensitivity (η, L) and plant-delay
robustness sweeps of the shipped ``study-*`` scenarios, as tidy CSV, figures and text."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from ..output.figcache import cached_figure
from ..output.files import save_figure
from ..sim.batch import BatchResult
from ..sim.status import DIVERGED, OSCILLATING
from ..studies.sweep import STUDIES, SweepResult, sweep


def _fmt(v: float | None) -> str:
    from ..output.tables import fmt

    return fmt(v)


@cached_figure
def _sweep_figure(res: SweepResult, metric: str, axes: Mapping[str, str], path: Path) -> Path:
    """:meth:`SweepResult.plot` of ``metric`` written to ``path`` (PNG)."""
    import matplotlib.pyplot as plt

    fig = res.plot(metric, **axes)
    try:
        return save_figure(fig, path, dpi=120)
    finally:
        plt.close(fig)


def report_part(out_dir: Path, progress: Callable[[str], None]):
    """Run the shipped studies and describe them for the reproduction report.

    Writes ``sweeps/<study>.csv`` and figures ``sweeps/<study>-*.png`` under ``out_dir``.

    Returns
    -------
    tdeadrc.output.tables.ReportPart
    """
    from ..output.tables import ReportPart, markdown_table
    from ..scenario.load import load_scenario

    out_dir = Path(out_dir)
    sub = out_dir / "sweeps"
    files: list[Path] = []
    records: list[dict[str, Any]] = []
    md: list[str] = []

    # TDE sensitivity over (eta, L)
    scn = load_scenario("study-tde-sensitivity")
    res = sweep(scn, progress=progress)
    files.append(res.to_csv(sub / f"{scn.name}.csv"))
    files.append(_sweep_figure(res, "itae", {"x": "eta", "y": "L"},
                               sub / f"{scn.name}-itae.png"))
    md.append(f"### TDE sensitivity: η and L ({scn.name})\n\n{scn.description.strip()}\n")
    md.append(f"![ITAE over (η, L)](sweeps/{scn.name}-itae.png)\n")
    rows = []
    for c in res.controllers:
        b = res.batches[c]
        itae = b.metric("itae")
        ok = b.converged & np.isfinite(itae)
        i = int(np.nanargmin(np.where(ok, itae, np.nan))) if ok.any() else None
        ctrl = scn.controller(c)
        own = _find(b, res, {"L": ctrl.tde.L, "eta": ctrl.tde.eta})
        eta_max = _converged_eta_max(res, c)
        counts = b.counts()
        rows.append([c, _counts_cell(counts, len(b)),
                     _fmt(float(itae[own[0]])) if own and ok[own[0]] else "–",
                     "–" if i is None else f"{b.values[i, _col(res, 'eta')]:.3g}",
                     "–" if i is None else f"{b.values[i, _col(res, 'L')]:.3g}",
                     "–" if i is None else _fmt(float(itae[i])),
                     f"{eta_max:.3g}" if eta_max is not None else "–"])
        records.append({"experiment": scn.name, "study": scn.name, "controller": c,
                        "runs": len(b), "converged": counts["converged"],
                        "oscillating": counts["oscillating"], "diverged": counts["diverged"],
                        "best_itae": None if i is None else float(itae[i]),
                        "best_eta": None if i is None else float(b.values[i, _col(res, 'eta')]),
                        "best_L": None if i is None else float(b.values[i, _col(res, 'L')])})
    md.append(markdown_table(["controller", "converged / oscillating / diverged runs",
                              "ITAE at the paper's (η, L)", "best η (converged)",
                              "best L [s]", "best ITAE", "largest η converged at every L"],
                             rows))
    md.append("")

    # plant-delay robustness on a fine tau_s grid
    scn = load_scenario("study-delay-robustness")
    res = sweep(scn, progress=progress)
    files.append(res.to_csv(sub / f"{scn.name}.csv"))
    for metric in ("itae", "overshoot"):
        if metric in res.metric_names:
            files.append(_sweep_figure(res, metric, {}, sub / f"{scn.name}-{metric}.png"))
    md.append(f"### Plant-delay robustness ({scn.name})\n\n{scn.description.strip()}\n")
    md.append(f"![ITAE against τs](sweeps/{scn.name}-itae.png)\n")
    rows = []
    ax = res.axes[0]
    for c in res.controllers:
        b = res.batches[c]
        taus = b.values[:, 0]
        order = np.argsort(taus)
        converged_up_to = None
        for k in order:
            if not b.converged[k]:
                break
            converged_up_to = float(taus[k])
        first = {name: next((float(taus[k]) for k in order if b.status[k] == code), None)
                 for code, name in ((OSCILLATING, "oscillating"), (DIVERGED, "diverged"))}
        nominal = _find(b, res, {ax.name: 0.1})
        counts = b.counts()
        rows.append([c, _counts_cell(counts, len(b)),
                     "–" if converged_up_to is None else f"{converged_up_to:.3f}",
                     "–" if first["oscillating"] is None else f"{first['oscillating']:.3f}",
                     "–" if first["diverged"] is None else f"{first['diverged']:.3f}",
                     _fmt(float(b.metric("itae")[nominal[0]])) if nominal else "–"])
        records.append({"experiment": scn.name, "study": scn.name, "controller": c,
                        "runs": len(b), "converged": counts["converged"],
                        "oscillating": counts["oscillating"], "diverged": counts["diverged"],
                        "converged_up_to_s": converged_up_to,
                        "first_oscillating_s": first["oscillating"],
                        "first_diverged_s": first["diverged"]})
    md.append(markdown_table(["controller", "converged / oscillating / diverged runs",
                              "converges for every τs up to [s]", "first oscillating τs [s]",
                              "first diverged τs [s]", "ITAE at τs = 0.1 s"], rows))
    md.append("\nτs is the plant's output delay before 20 s (1.2 τs after); the ESO's and "
              "the predictor's design delay stays 0.1 s.  The status of a run is judged over "
              f"the last {scn.status.tail_fraction * scn.simulation.t_final:g} s "
              "(`tdeadrc.sim.status`): *oscillating* runs stay bounded but do "
              "not settle (a limit cycle), *diverged* runs grow or leave the divergence "
              f"bound ({_bound_text(scn)}).  Beyond the first loss of convergence the status "
              "need not stay lost (large oscillations can decay again).  CSV tables: "
              + ", ".join(f"`sweeps/{s}.csv`" for s in STUDIES) + ".\n")
    return ReportPart("Parameter studies", "\n".join(md), records, files)


def _col(res: SweepResult, name: str) -> int:
    return [a.name for a in res.axes].index(res.axis_name(name))


def _find(b: BatchResult, res: SweepResult, point: Mapping[str, float]) -> list[int]:
    sel = np.ones(len(b), dtype=bool)
    for name, v in point.items():
        sel &= np.isclose(b.values[:, _col(res, name)], v, rtol=1e-9, atol=0)
    return np.flatnonzero(sel).tolist()


def _bound_text(scn) -> str:
    sim = scn.simulation
    if sim.divergence_bound is not None:
        return f"|y| > {sim.divergence_bound:g}"
    return f"|y| > {sim.divergence_factor:g} × the reference amplitude"


def _counts_cell(counts: dict[str, int], n: int) -> str:
    return f"{counts['converged']} / {counts['oscillating']} / {counts['diverged']} of {n}"


def _converged_eta_max(res: SweepResult, controller: str) -> float | None:
    b = res.batches[controller]
    je = _col(res, "eta")
    best = None
    for eta in sorted(set(b.values[:, je])):
        rows = b.values[:, je] == eta
        if b.converged[rows].all():
            best = float(eta)
        else:
            break
    return best
