"""Side-by-side comparison of every controller of a scenario (``tdeadrc compare``).

For each controller: whether the run stayed bounded, the time-domain indices of
:mod:`tdeadrc.sim.metrics`, the control effort computed from the recorded command ``u``
(peak ``|u|`` and total variation ``Σ |u[k+1] − u[k]|``), and the gain, phase and delay
margins with the Nyquist verdict of the linearised loop
(:func:`tdeadrc.analysis.stability.analyse`, continuous time, exact delays).  A loop
without a linear model, or without a gain crossover, gets ``None`` and a note.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..scenario.config import Scenario
from ..sim.timeresp import Result, simulate

#: columns of the table, in order; lower is better for every one but the margins
TIME_METRICS = ("itae", "iae", "overshoot", "rise_time", "settling_time")
EFFORT = ("peak_u", "tv_u")
MARGINS = ("gain_margin_db", "phase_margin_deg", "delay_margin_s")


@dataclass
class Row:
    """One controller of the comparison."""

    controller: str
    structure: str
    status: str             # run status: converged / oscillating / diverged
    values: dict[str, float | None]
    verdict: str
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"controller": self.controller, "structure": self.structure,
                "status": self.status, **self.values, "verdict": self.verdict,
                "notes": list(self.notes)}


def control_effort(u: np.ndarray) -> tuple[float, float]:
    """``(max |u|, Σ |Δu|)`` of a recorded command."""
    u = np.asarray(u, float)
    if u.size == 0:
        return math.nan, math.nan
    return float(np.max(np.abs(u))), float(np.sum(np.abs(np.diff(u))))


def _margins(scn: Scenario, ctrl) -> tuple[dict[str, float | None], str, list[str]]:
    from ..analysis.stability import analyse

    try:
        st = analyse(scn, ctrl, discrete_check=False, small_signal=False)
    except ValueError as e:   # LinearizationError, MarginError, DelayError ...
        return {k: None for k in MARGINS}, "n/a", [str(e).splitlines()[0]]
    m = st.margins.to_dict()
    vals = {k: m.get(k) for k in MARGINS}
    stable = m.get("closed_loop_stable")
    verdict = "stable" if stable else ("unstable" if stable is False else "unknown")
    return vals, verdict, []


def compare(scn: Scenario) -> tuple[list[Row], dict[str, Result]]:
    """Simulate and analyse every controller of ``scn`` (no sweep)."""
    rows, results = [], {}
    for ctrl in scn.controllers:
        res = simulate(scn, ctrl, record=True)
        results[ctrl.name] = res
        vals: dict[str, float | None] = {k: res.metrics.get(k) for k in TIME_METRICS}
        peak, tv = control_effort(res.signals["u"])
        vals["peak_u"] = peak   # of the command up to the end (or the stop) of the run
        vals["tv_u"] = tv
        mv, verdict, notes = _margins(scn, ctrl)
        vals.update(mv)
        rows.append(Row(ctrl.name, ctrl.structure, res.status, vals, verdict, notes))
    return rows, results


def winners(rows: list[Row]) -> dict[str, str]:
    """Per column, the controller with the best value among the converged runs (lowest for
    the time indices and the effort, largest for the margins); ties list every name."""
    out = {}
    ok = [r for r in rows if r.status == "converged"]
    for col in TIME_METRICS + EFFORT + MARGINS:
        vals = [(r.values.get(col), r.controller) for r in ok if r.values.get(col) is not None
                and (col not in MARGINS or r.verdict == "stable")]
        vals = [(v, n) for v, n in vals if math.isfinite(v)]
        if not vals:
            continue
        best = max(v for v, _ in vals) if col in MARGINS else min(v for v, _ in vals)
        out[col] = ", ".join(n for v, n in vals if v == best)
    return out


def table(rows: list[Row]) -> str:
    """The comparison as a markdown table."""
    from ..output.tables import fmt, markdown_table

    header = ["controller", "structure", "run"] + list(TIME_METRICS) + \
        ["peak |u|", "TV(u)", "Gm [dB]", "Pm [deg]", "DM [s]", "verdict"]
    body = []
    for r in rows:
        v = r.values
        gm = v["gain_margin_db"]
        body.append([r.controller, r.structure, r.status]
                    + [fmt(v[k]) for k in TIME_METRICS + EFFORT]
                    + ["inf" if gm is not None and math.isinf(gm) else fmt(gm),
                       fmt(v["phase_margin_deg"]), fmt(v["delay_margin_s"]), r.verdict])
    return markdown_table(header, body)


__all__ = ["Row", "compare", "control_effort", "table", "winners"]
