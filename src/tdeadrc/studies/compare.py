"""Side-by-side comparison of every controller of a scenario (``tdeadrc compare``).

For each controller: whether the run stayed bounded, the time-domain indices of
:mod:`tdeadrc.sim.metrics`, the control effort of the signal the plant receives (the
run's own ``peak_u``, ``tv_u``, ``int_u2`` of ``u_sat``, after the saturation and rate
limits: :data:`tdeadrc.sim.loop.EFFORT_METRICS`), the time the actuator limits acted, and
the command-side figures ``peak_u_cmd``, ``tv_u_cmd``, ``int_u2_cmd`` of the controller's
output before the limits; and the gain, phase and delay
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

from ..scenario.config import Scenario
from ..sim.timeresp import Result, simulate

#: columns of the table, in order; lower is better for every one but the margins
TIME_METRICS = ("itae", "iae", "overshoot", "rise_time", "settling_time", "sse")
EFFORT = ("peak_u", "tv_u", "sat_time")
#: effort of the command before the actuator limits: in the JSON rows, not ranked
COMMAND_EFFORT = ("peak_u_cmd", "tv_u_cmd", "int_u2_cmd")
#: what winning a column means, for the report
WHAT = {"itae": "lowest ITAE", "iae": "lowest IAE", "overshoot": "least overshoot",
        "rise_time": "fastest rise", "settling_time": "fastest settling",
        "sse": "smallest steady-state error",
        "peak_u": "least peak |u| at the actuator",
        "tv_u": "smoothest actuation (least total variation of u_sat)",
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
    #: the reference is one move (rise, settling and overshoot apply)
    single_move: bool = True
    #: the status as tables show it (``Result.status_text``: when diverged, and why)
    status_text: str = ""
    #: a non-finite value that stopped the run (``Cause.to_dict``), else None
    cause: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"controller": self.controller, "structure": self.structure,
                "status": self.status, "diverged_cause": self.cause, **self.values,
                "verdict": self.verdict, "notes": list(self.notes)}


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
        # the run's own effort indices (the loop's, over u_sat), one definition with run,
        # tune and batches; None for a run stopped at the divergence bound
        for k in EFFORT + COMMAND_EFFORT + ("int_u2",):
            vals[k] = res.metrics.get(k)
        mv, verdict, notes = _margins(scn, ctrl)
        if res.metrics_noise_free is not None:
            notes = ["time-domain indices of the noise-free output y_true"] + notes
        vals.update(mv)
        if res.cause is not None:
            notes = [f"diverged: {res.cause.text()}"] + notes
        rows.append(Row(ctrl.name, ctrl.structure, res.status, vals, verdict, notes,
                        scn.reference.single_move, res.status_text(),
                        None if res.cause is None else res.cause.to_dict()))
    return rows, results


#: relative tie band of the rankings: values within this fraction of the best tie
REL_TIE = 1e-3
#: absolute noise floor per column below which two values tie whatever their ratio (an
#: overshoot of 1e-13 % against 0 % is rounding, not a better response); the other columns
#: tie below 1e-12 of the largest value in the column
NOISE = {"overshoot": 1e-4}


def ranking(rows: list[Row], col: str, rel_tie: float = REL_TIE
            ) -> tuple[list[tuple[float, str]], list[str]]:
    """The converged runs' values of ``col``, best first, and the names tied for best.

    Lowest wins, largest for the margins (of loops whose verdict is stable only).  Two
    values tie when they differ by at most ``max(rel_tie·|best|, floor)``, the floor being
    the column's :data:`NOISE` (1e-12 of the column's largest magnitude by default): a
    difference below numerical noise is not a win.  ``None``/``nan`` values (not reached,
    not settled, no margin) are left out.  Used by :func:`winners` (the JSON ``best``) and
    :func:`report` (the console and report sentences) alike.
    """
    vals = [(float(r.values[col]), r.controller) for r in rows if r.status == "converged"
            and r.values.get(col) is not None and not math.isnan(r.values[col])
            and (col not in MARGINS or r.verdict == "stable")]
    if not vals:
        return [], []
    larger = col in MARGINS
    vals.sort(key=lambda p: -p[0] if larger else p[0])
    best = vals[0][0]
    finite = [abs(v) for v, _ in vals if math.isfinite(v)]
    floor = NOISE.get(col, 1e-12 * max(finite, default=0.0))
    tol = max(rel_tie * abs(best), floor) if math.isfinite(best) else 0.0
    tied = [n for v, n in vals if v == best or abs(v - best) <= tol]
    return vals, tied


def winners(rows: list[Row]) -> dict[str, str]:
    """Per column, the controller with the best value among the converged runs (lowest for
    the time indices and the effort, largest for the margins); ties (:func:`ranking`) list
    every name."""
    out = {}
    for col in TIME_METRICS + EFFORT + MARGINS:
        _, tied = ranking(rows, col)
        if tied:
            out[col] = ", ".join(tied)
    return out


def report(rows: list[Row], rel_tie: float = REL_TIE) -> list[str]:
    """Which controller wins on what, from this run's values: one sentence per column of
    the table (among the converged runs, margins of stable loops only), with the winner's
    value and the runner-up's.  Values tied by :func:`ranking` (within ``rel_tie``
    relative, or below the column's noise floor) are listed together; a column where every
    run ties says so.  Ends with the controller that wins the most columns.  Runs that did
    not converge are named once, as out of the ranking."""
    lines = []
    if any(r.status != "converged" for r in rows):
        lines.append("not converged (left out of the ranking): " + ", ".join(
            f"{r.controller} ({r.status})" for r in rows if r.status != "converged"))
    tally: dict[str, list[str]] = {}
    n_cols = 0
    for col in TIME_METRICS + EFFORT + MARGINS:
        vals, tied = ranking(rows, col, rel_tie)
        if not vals:
            continue
        n_cols += 1
        best = vals[0][0]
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


#: what an empty cell of a completed single-move run means, per column
MISSING = {"overshoot": "not reached", "rise_time": "not reached",
           "settling_time": "not settled"}


def cell(r: Row, col: str) -> str:
    """A table cell: the value, or why there is none ("not reached" for the overshoot or
    rise time of a completed single-move run that never got to its set point)."""
    from ..output.tables import fmt

    v = r.values.get(col)
    if v is None and col in MISSING and r.single_move and r.values.get("itae") is not None:
        return MISSING[col]
    return fmt(v)


def table(rows: list[Row]) -> str:
    """The comparison as a markdown table.  The effort columns are those of the signal the
    plant receives (``u_sat``); when the limits acted in some run, the peak of the command
    before them (``peak_u_cmd``) follows."""
    from ..output.tables import fmt, markdown_table

    limited = any((r.values.get("sat_time") or 0.0) > 0.0 for r in rows)
    header = ["controller", "structure", "run"] + list(TIME_METRICS) +         ["peak |u_sat|", "TV(u_sat)", "t_sat [s]"] + (["peak |u_cmd|"] if limited else []) + \
        ["Gm [dB]", "Pm [deg]", "DM [s]", "verdict"]
    body = []
    for r in rows:
        v = r.values
        gm = v["gain_margin_db"]
        body.append([r.controller, r.structure, r.status_text or r.status]
                    + [cell(r, k) for k in TIME_METRICS + EFFORT]
                    + ([fmt(v.get("peak_u_cmd"))] if limited else [])
                    + ["inf" if gm is not None and math.isinf(gm) else fmt(gm),
                       fmt(v["phase_margin_deg"]), fmt(v["delay_margin_s"]), r.verdict])
    return markdown_table(header, body)


__all__ = ["Row", "cell", "compare", "ranking", "report", "table", "winners"]
