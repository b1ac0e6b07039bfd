"""Side-by-side comparison of every controller of a scenario (``tdeadrc compare``).

For each controller: whether the run stayed bounded, the time-domain indices of
:mod:`tdeadrc.sim.metrics`, the control effort computed from the recorded command ``u``
(peak ``|u|`` and total variation ``Σ |u[k+1] − u[k]|``, and the time the actuator limits
acted), and the gain, phase and delay
margins with the verdict of :func:`tdeadrc.analysis.stability.analyse` (exact delays, on
the model matching the simulated controller; the delay and gain margins are the headline
figures: those the nonlinear simulation confirms where the loop holds a nonlinearity, the
source of each in the row's notes).  A loop
without a linear model, or without a gain crossover, gets ``None`` and a note.  With
measurement noise on, the time-domain indices are those of the noise-free output
(:attr:`tdeadrc.sim.timeresp.Result.metrics_noise_free`).  :func:`report` says, from the
numbers of the run, which controller wins on what.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..scenario.config import Scenario
from ..sim.timeresp import Result, simulate

#: columns of the table, in order; lower is better for every one but the margins
TIME_METRICS = ("itae", "iae", "overshoot", "rise_time", "settling_time", "sse")
EFFORT = ("peak_u", "tv_u", "sat_time")
#: what winning a column means, for the report
WHAT = {"itae": "lowest ITAE", "iae": "lowest IAE", "overshoot": "least overshoot",
        "rise_time": "fastest rise", "settling_time": "fastest settling",
        "sse": "smallest steady-state error", "peak_u": "least peak |u|",
        "tv_u": "smoothest command (least total variation of u)",
        "sat_time": "least time in saturation", "gain_margin_db": "largest gain margin",
        "phase_margin_deg": "largest phase margin", "delay_margin_s": "largest delay margin"}
UNITS = {"itae": "", "iae": "", "overshoot": "%", "rise_time": "s", "settling_time": "s",
         "sse": "", "peak_u": "", "tv_u": "", "sat_time": "s", "gain_margin_db": "dB",
         "phase_margin_deg": "deg", "delay_margin_s": "s"}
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
        st = analyse(scn, ctrl, discrete_check=False, small_signal=False, paper_style=False)
    except ValueError as e:   # LinearizationError, MarginError, DelayError ...
        return {k: None for k in MARGINS}, "n/a", [str(e).splitlines()[0]]
    # the headline figures: on the model matching the simulated controller, and the
    # simulated loop's own where a nonlinearity makes the linearisation disagree
    h = st.headline
    vals = {"gain_margin_db": h["gain_margin_db"], "phase_margin_deg":
            st.margins.to_dict()["phase_margin_deg"], "delay_margin_s": h["delay_margin_s"]}
    if vals["gain_margin_db"] is None and h["linear_gain_margin_db"] is None and \
            st.margins.closed_loop_stable and math.isinf(st.margins.gain_margin_db):
        vals["gain_margin_db"] = math.inf          # no phase crossover: unbounded
    verdict, _ = st.verdict
    notes = [f"margins: {st.model_reason}; delay margin from {h['delay_source']}, gain "
             f"margin (gain increase) from {h['gain_source']}"]
    notes += st.warnings
    return vals, verdict, notes


def compare(scn: Scenario) -> tuple[list[Row], dict[str, Result]]:
    """Simulate and analyse every controller of ``scn`` (no sweep)."""
    rows, results = [], {}
    for ctrl in scn.controllers:
        res = simulate(scn, ctrl, record=True)
        results[ctrl.name] = res
        m = res.metrics_noise_free if res.metrics_noise_free is not None else res.metrics
        vals: dict[str, float | None] = {k: m.get(k) for k in TIME_METRICS}
        peak, tv = control_effort(res.signals["u"])
        vals["peak_u"] = peak   # of the command up to the end (or the stop) of the run
        vals["tv_u"] = tv
        vals["sat_time"] = res.metrics.get("sat_time")
        mv, verdict, notes = _margins(scn, ctrl)
        if res.metrics_noise_free is not None:
            notes = ["time-domain indices of the noise-free output y_true"] + notes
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


def report(rows: list[Row], rel_tie: float = 1e-3) -> list[str]:
    """Which controller wins on what, from this run's values: one sentence per column of
    the table (among the converged runs, margins of stable loops only), with the winner's
    value and the runner-up's.  Values within ``rel_tie`` (relative) of the best count as
    a tie and are listed together; a column where every run has the same value says so.
    Ends with the controller that wins the most columns.  Runs that did not converge are
    named once, as out of the ranking."""
    lines = []
    if any(r.status != "converged" for r in rows):
        lines.append("not converged (left out of the ranking): " + ", ".join(
            f"{r.controller} ({r.status})" for r in rows if r.status != "converged"))
    tally: dict[str, list[str]] = {}
    n_cols = 0
    for col in TIME_METRICS + EFFORT + MARGINS:
        vals = [(r.values[col], r.controller) for r in rows if r.status == "converged"
                and r.values.get(col) is not None and not math.isnan(r.values[col])
                and (col not in MARGINS or r.verdict == "stable")]
        if not vals:
            continue
        n_cols += 1
        larger = col in MARGINS
        vals.sort(key=lambda p: -p[0] if larger else p[0])
        best = vals[0][0]
        tol = rel_tie * abs(best) if math.isfinite(best) else 0.0
        tied = [n for v, n in vals if v == best or abs(v - best) <= tol]
        rest = [(v, n) for v, n in vals if n not in tied]
        unit = UNITS[col]
        u = f" {unit}" if unit else ""
        if not rest and len(vals) > 1:
            lines.append(f"{WHAT[col]}: all equal ({_num(best)}{u})")
            continue
        text = f"{WHAT[col]}: {', '.join(tied)} ({_num(best)}{u}"
        if rest:
            text += f"; next {rest[0][1]} {_num(rest[0][0])}{u}"
        lines.append(text + ")")
        for n in tied:
            tally.setdefault(n, []).append(WHAT[col].split(" (")[0])
    if tally:
        most = max(len(v) for v in tally.values())
        for lead in [n for n in tally if len(tally[n]) == most]:
            lines.append(f"most columns won: {lead}, {most} of {n_cols} "
                         f"({', '.join(tally[lead])})")
    return lines


def _num(v: float) -> str:
    if math.isinf(v):
        return "inf"
    return f"{v:.4g}"


def table(rows: list[Row]) -> str:
    """The comparison as a markdown table."""
    from ..output.tables import fmt, markdown_table

    header = ["controller", "structure", "run"] + list(TIME_METRICS) + \
        ["peak |u|", "TV(u)", "t_sat [s]", "Gm [dB]", "Pm [deg]", "DM [s]", "verdict"]
    body = []
    for r in rows:
        v = r.values
        gm = v["gain_margin_db"]
        body.append([r.controller, r.structure, r.status]
                    + [fmt(v[k]) for k in TIME_METRICS + EFFORT]
                    + ["inf" if gm is not None and math.isinf(gm) else fmt(gm),
                       fmt(v["phase_margin_deg"]), fmt(v["delay_margin_s"]), r.verdict])
    return markdown_table(header, body)


__all__ = ["Row", "compare", "control_effort", "report", "table", "winners"]
