"""``tdeadrc reproduce``: re-run every experiment of the paper and report on it.

Writes into the output folder:

* ``results.json``: one record per (experiment, controller, metric) — see the documentation, "Outputs of reproduce";
* ``table1.md`` … ``table6.md`` and ``.csv``: ours, the paper's, the relative difference,
  and the improvement indices P_i with the paper's miscopied entries flagged;
* ``fig01_hysteresis_loop.png``, ``fig07a.png`` … ``fig15.png`` and an overview chart;
* ``report.md``: what was run, the interpretation choices, what reproduces and what does
  not, and why.

Each file is written atomically as soon as it is ready, so an interrupted run keeps what it
finished.  Analysis modules add sections through :data:`REPORT_EXTENSIONS`, some of them in
worker processes (:mod:`tdeadrc.paper.workers`) that end with the run, whether it
finishes, fails or is interrupted.

The report's fixed text (the interpretation choices, the deviations and the paper's own
errors) lives here, next to the code that fills it in.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..output import figures
from ..output.files import atomic_write, write_json, write_text
from ..output.tables import ReportPart, fmt, markdown_table
from ..scenario.config import ConfigError
from ..scenario.load import load_scenario
from ..sim.metrics import improvement
from ..studies.runner import run_cases, run_loop_experiment
from . import tables as paper
from .workers import Parts, Progress, first_loop, start_parts, stop_workers

#: "module:function" of report parts added by analysis modules (see tdeadrc.output.tables)
REPORT_EXTENSIONS: tuple[str, ...] = ("tdeadrc.paper.studies:report_part",
                                      "tdeadrc.paper.section47:report_part")

#: the experiments with a results table, in order
TABLE_EXPERIMENTS = ("4.1", "4.2", "4.3", "4.4")

#: metrics of each table, in the paper's row order
TABLE_METRICS = {
    "4.1": ("itae", "rise_time", "settling_time", "overshoot"),
    "4.2": ("itae", "rise_time", "settling_time", "overshoot"),
    "4.3": ("itae", "rise_time", "settling_time", "overshoot_0_3", "overshoot_20_22"),
    "4.4": ("itae", "rise_time", "settling_time", "overshoot_0_3", "overshoot_20_22"),
}
DELAY_METRICS = ("rise_time", "settling_time", "overshoot", "itae")

#: response figures: experiment -> (file stem, controllers, zoom window)
RESPONSE_FIGURES = {
    "4.1": [("fig07a", ("ADRC-DI", "TDE-ADRC"), None),
            ("fig07b", ("PESO-ADRC", "TDE-PESO-ADRC"), None)],
    "4.2": [("fig08a", ("ADRC-DI", "TDE-ADRC"), None),
            ("fig08b", ("PESO-ADRC", "TDE-PESO-ADRC"), None)],
    "4.3": [("fig09", ("ADRC-DI", "TDE-ADRC"), (19.5, 26.0)),
            ("fig10", ("PESO-ADRC", "TDE-PESO-ADRC"), (19.5, 26.0))],
    "4.4": [("fig11", ("ADRC-DI", "TDE-ADRC"), (19.5, 26.0)),
            ("fig12", ("PESO-ADRC", "TDE-PESO-ADRC"), (19.5, 26.0))],
}
CONTROL_FIGURES = {"4.1": "fig13a", "4.2": "fig13b", "4.3": "fig13c", "4.4": "fig13d"}
CONTROLLERS = ("ADRC-DI", "TDE-ADRC", "PESO-ADRC", "TDE-PESO-ADRC")

METRIC_LABEL = {"itae": "ITAE", "rise_time": "rise time (s)",
                "settling_time": "settling time (s)", "overshoot": "overshoot (%)",
                "overshoot_0_3": "overshoot 0–3 s (%)", "overshoot_20_22": "overshoot 20–22 s (%)"}

#: relative-difference classes used throughout the report
CLOSE, ROUGH = 5.0, 20.0


@dataclass
class Entry:
    """One table entry: ours (``status``: our run's, :mod:`tdeadrc.sim.status`) against
    the paper's (:attr:`agreement`)."""

    experiment: str
    controller: str
    metric: str
    value: float | None
    paper: float | str | None
    status: str
    tau_s: float | None = None
    diverged_at: float | None = None

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def rel_diff(self) -> float | None:
        if self.value is None or not isinstance(self.paper, float) or self.paper == 0:
            return None
        return (self.value - self.paper) / abs(self.paper) * 100.0

    @property
    def agreement(self) -> str:
        if self.paper == paper.UNSTABLE:
            return ("both unstable" if self.status == "diverged"
                    else f"paper: unstable; ours: {self.status}")
        if self.status == "diverged":
            return "ours diverged"
        if self.paper is None:
            return "not in paper"
        if self.value is None:
            return "ours: never settles" if self.metric == "settling_time" else \
                "ours: level never reached"
        d = abs(self.rel_diff)
        return "within 5 %" if d <= CLOSE else "within 20 %" if d <= ROUGH else "differs"

    def ours_cell(self) -> str:
        """Our number for a table, with the run's status beside it unless converged."""
        if self.value is None and self.status == "diverged":
            return "diverged" + ("" if self.diverged_at is None else
                                 f" at {self.diverged_at:.2f} s")
        return fmt(self.value) + ("" if self.converged else f" ({self.status})")

    def record(self) -> dict[str, Any]:
        rec = {"experiment": self.experiment, "controller": self.controller,
               "metric": self.metric, "value": self.value,
               "paper": self.paper if isinstance(self.paper, float) else None,
               "status": self.status, "converged": self.converged,
               "rel_diff_pct": self.rel_diff, "agreement": self.agreement}
        if self.paper == paper.UNSTABLE:
            rec["paper_note"] = "unstable"
        if self.tau_s is not None:
            rec["tau_s"] = self.tau_s
        return rec


def _entries_for(exp: str, results: dict) -> list[Entry]:
    out = []
    for ctrl in CONTROLLERS:
        res = results[ctrl]
        for m in TABLE_METRICS[exp]:
            out.append(Entry(exp, ctrl, m, res.metrics.get(m),
                             paper.paper_value(exp, ctrl, m), res.status,
                             diverged_at=res.diverged_at))
    return out


def _table_rows(entries: list[Entry]) -> list[list[str]]:
    return [[e.controller, METRIC_LABEL.get(e.metric, e.metric), e.ours_cell(),
             fmt(e.paper) if not isinstance(e.paper, str) else e.paper,
             fmt(e.rel_diff, 1) if e.rel_diff is not None else "–", e.agreement]
            for e in entries]


def _improvement_rows(exp: str, entries: list[Entry]) -> tuple[list[list[str]], list[dict]]:
    by = {(e.controller, e.metric): e for e in entries}
    rows, recs = [], []
    for base, tde in paper.PAIRS.items():
        for m in TABLE_METRICS[exp]:
            ours = improvement(by[(base, m)].value, by[(tde, m)].value)
            printed = paper.PRINTED_IMPROVEMENT.get(exp, {}).get(base, {}).get(m)
            recomputed = paper.recomputed_improvement(exp, base, m)
            flag = ""
            if printed is not None and recomputed is not None and abs(printed - recomputed) > 0.5:
                flag = f"printed {printed:.2f} ≠ {recomputed:.2f} from the paper's own values"
            if printed is None and recomputed is None and ours is None:
                continue
            rows.append([base, METRIC_LABEL.get(m, m), fmt(ours, 2), fmt(printed, 2),
                         fmt(recomputed, 2), flag])
            recs.append({"experiment": exp, "base": base, "with_tde": tde, "metric": m,
                         "ours_pct": ours, "paper_printed_pct": printed,
                         "paper_recomputed_pct": recomputed, "miscopied": bool(flag)})
    return rows, recs


def _write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    import csv

    def write(f):
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)

    atomic_write(path, write)


TABLE_HEADER = ["controller", "metric", "ours", "paper", "diff (%)", "agreement"]
PI_HEADER = ["method", "metric", "P_i ours (%)", "P_i printed (%)", "P_i from paper's values (%)",
             "note"]


def _write_table(out: Path, number: int, title: str, entries: list[Entry],
                 pi_rows: list[list[str]]) -> str:
    rows = _table_rows(entries)
    md = f"### Table {number}: {title}\n\n" + markdown_table(TABLE_HEADER, rows) + "\n"
    if pi_rows:
        md += "\nImprovement P_i = (P0 − P1)/P0 · 100 (Eq. 23):\n\n" + \
            markdown_table(PI_HEADER, pi_rows) + "\n"
    write_text(out / f"table{number}.md", md)
    csv_rows = [[e.controller, e.metric, e.value, e.paper, e.rel_diff, e.agreement, e.status]
                for e in entries]
    _write_csv(out / f"table{number}.csv", TABLE_HEADER + ["run status"], csv_rows)
    return md


def _qualitative(results_by_exp: dict) -> list[tuple[str, bool]]:
    claims = []
    for exp in ("4.1", "4.2", "4.3"):
        res = results_by_exp[exp]
        for base, tde in paper.PAIRS.items():
            for m, word in (("itae", "ITAE"), ("rise_time", "rise time")):
                a, b = res[base].metrics.get(m), res[tde].metrics.get(m)
                ok = a is not None and b is not None and b < a
                claims.append((f"{exp}: TDE lowers the {word} of {base} "
                               f"({fmt(a)} → {fmt(b)})", ok))
    return claims


def _not_converged(entries: list[Entry]) -> list[str]:
    """``"4.6 TDE-ADRC at τs = 0.19 s (oscillating)"``: runs that did not converge."""
    groups: dict[tuple[str, str, str], list[float]] = {}
    for e in (e for e in entries if not e.converged):
        taus = groups.setdefault((e.experiment, e.controller, e.status), [])
        if e.tau_s is not None and e.tau_s not in taus:
            taus.append(e.tau_s)
    return [f"{exp} {c}" + (" at τs = " + ", ".join(f"{t:.2f}" for t in taus) + " s"
                            if taus else "") + f" ({st})" for (exp, c, st), taus in groups.items()]


def _explanations(results_by_exp: dict, delay_entries: list[Entry]) -> str:
    """The deviations section, with this run's numbers in it."""
    t4 = results_by_exp["4.4"]
    adrc_itae = t4["ADRC-DI"].metrics.get("itae")
    peso = t4["PESO-ADRC"]
    peso_text = ("converges (ITAE " + fmt(peso.metrics.get("itae")) + ")" if peso.converged
                 else "diverges, as the paper says" if peso.status == "diverged"
                 else "oscillates without diverging")
    lost = _not_converged(delay_entries)
    unsettled = sorted({f"{e.controller} at τs = {e.tau_s:.2f} s" for e in delay_entries
                        if e.metric == "settling_time" and e.converged and e.value is None})
    delay_text = " ".join(([
        f"Our loops do not converge for {'; '.join(lost)}: they fall into a sustained "
        "oscillation, bounded only by the saturation of fhan (Figures 14–15, right panels), "
        "where the paper reports settled responses. Their numbers, computed over the whole "
        "run, describe that oscillation and are marked with the run's status in the tables; "
        "the response time is \"never settles\". Section 4.7 below gives the delay margins "
        "of these loops, from the linear model and from simulation, to compare with the "
        "paper's 1.6 s and 2.28 s. For TDE-PESO-ADRC the mismatch also reflects the "
        "predictor, the least certain component of this reproduction."] if lost else []) + (
        ["Converged but outside the settling band at the end of the run: "
         + "; ".join(unsettled) + "."] if unsettled else [])) or \
        "Every run of Tables 5–6 converges and settles by the end of the run."
    return f"""\
* **PESO rows (Tables 1–3).** The paper does not give the ESPO's equations, gains or
  discretisation; the model-based predictor used here is the reading that makes PESO-ADRC
  equal ADRC with delayed input in the nominal case, as Table 1 requires. Its rows are
  expected to match only roughly (within 2 % to a factor 2).
* **Rise time in Table 3.** Before 20 s nothing differs between Sections 4.2 and 4.3, yet
  the paper's Tables 2 and 3 give different rise times and overshoots for the same runs.
  Our 4.3 values equal our 4.2 values there, so one of the two paper tables must miss.
* **Table 4.** No reading of Eq. 26 tried reproduces it: ADRC with delayed input comes out
  with an ITAE of {fmt(adrc_itae)} (paper: 70.66), and PESO-ADRC without TDE {peso_text}
  where the paper calls it unstable. The paper's own Table 4 TDE-ADRC ITAE at τs = 0.1 s
  (26.84) is also larger than Table 5's at τs = 0.11 s (20.15), which a longer delay should
  not allow. Table 4 is reported, not tuned to.
* **Tables 5–6.** They are run in the conditions of Section 4.4, so they inherit its
  mismatch. {delay_text}
"""

PAPER_ERRORS = """\
* The rise-time P_i of Tables 1–3 repeat the overshoot P_i (flagged in the P_i tables:
  for example Table 1, PESO-ADRC: (0.6492 − 0.4946)/0.6492 = 23.8 %, printed 55.93 %).
* Tables 2 and 3 disagree before t = 20 s, although the two experiments are identical up
  to the perturbation at 20 s.
* Table 4's TDE-ADRC ITAE at τs = 0.1 s (26.84) exceeds Table 5's at τs = 0.11 s (20.15).
"""


def _choices_table() -> str:
    rows = [
        ["plant", "exact ZOH at dt = 1 ms; output delay as an integer-sample ring buffer"],
        ["hysteresis", "Duhem model in series at the actuator (u_p = w(v)), exact update in v; "
                       "alternatives: additive, on a state equation; Euler"],
        ["perturbation (4.3–4.6)", "switch to (Ã, B̃) at 20 s with the state kept; plant delay "
                                   "×1.2 from 20 s"],
        ["tracking differentiator", "fhan with r0 = 100, h0 = 0.1 (not given in the paper)"],
        ["NLSEF", "−fhan(e1, c e2, r, h1); stays in its linear zone, so r has no effect"],
        ["ESO", "Eq. 9, explicit Euler, δ = h_ESO = 0.01, fed b0·u_A(t − τd), τd = 0.1 s"],
        ["control law", "u_A = u0 − g0·b0DC·z3 (g0·b0DC ≈ 1/b0); alternative: (u0 − z3)/b0"],
        ["ESPO", "model-based on the nominal (A, B, C, τd), poles at −ωe, fed u_P, ZOH; "
                 "alternative: model-free"],
        ["TDE", "ζ̂ = u_A(t − L) − η ÿ(t − L), ÿ by second backward difference of y; "
                "alternatives: ÿ from the ESO, classical recursive TDC"],
        ["disturbance (4.4)", "Eq. 26 at the plant input after the hysteresis, u = controller "
                              "output, x2 = second plant state"],
        ["metrics", "ITAE by trapezoid over the run; rise 10–90 %; settling: last entry into "
                    "±2 %; overshoot in the table's window"],
        ["run length", "20 s (4.1–4.2), 40 s (4.3–4.6)"],
    ]
    return markdown_table(["block", "reading used"], rows)


def reproduce(out: Path, quiet: bool = False, jobs: int | None = None) -> dict[str, Any]:
    """Run every experiment of the paper into ``out``; returns a short summary.

    See the module docstring for the files written.

    Parameters
    ----------
    out : Path
        Output folder (created).
    quiet : bool
        No progress display.
    jobs : int, optional
        Processes to use: the last ``jobs − 1`` report parts of :data:`REPORT_EXTENSIONS`
        run in worker processes beside the experiments, and a worker done before this
        process gets to the others takes them (:class:`~tdeadrc.paper.workers.Parts`).
        Default: the number of CPUs (at most 3); ``1`` runs everything in this process.
        The output is the same either way.
    """
    out = Path(out)
    if jobs is None:
        jobs = min(3, os.cpu_count() or 1)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"jobs = {jobs!r}: must be a whole number >= 1")
    out.mkdir(parents=True, exist_ok=True)
    progress = Progress(quiet)
    pool, parts = start_parts(REPORT_EXTENSIONS, TABLE_EXPERIMENTS, out, quiet, jobs)
    try:
        summary = _reproduce(out, quiet, progress, parts)
    except BaseException:
        # an error or an interrupt: do not wait for the workers' parts (minutes)
        if pool:
            stop_workers(pool, out)
        raise
    if pool:
        pool.shutdown()
    return summary


def _reproduce(out: Path, quiet: bool, progress: Progress, report_parts: Parts
               ) -> dict[str, Any]:
    """The body of :func:`reproduce`, with the workers' parts already started."""
    records: list[dict] = []
    pi_records: list[dict] = []
    tables_md: list[str] = []
    figures_written: list[Path] = []
    all_entries: list[Entry] = []
    results_by_exp: dict[str, dict] = {}

    if report_parts:
        # the loop first: with an empty cache it is the long wait, and a worker compiles
        # Figure 1's hysteresis meanwhile (tdeadrc.paper.workers)
        first_loop(TABLE_EXPERIMENTS[0])

    # Figure 1
    spec = load_scenario("paper-fig1")
    progress("Figure 1: hysteresis loop")
    loop_res = run_loop_experiment(spec)
    figures_written.append(figures.hysteresis_loop(
        loop_res.v, loop_res.w, out / "fig01_hysteresis_loop.png",
        "Fig. 1: Duhem hysteresis\nγ = 1, α = 1.16, β = 0.35, v = 3 sin(2.5 t)"))
    loop_summary = loop_res.summary()

    # Sections 4.1-4.4
    for exp in TABLE_EXPERIMENTS:
        scn = load_scenario(f"paper-{exp}")
        cases = run_cases(scn, record=True, progress=progress)
        results = {c.controller: c.result for c in cases}
        results_by_exp[exp] = results
        entries = _entries_for(exp, results)
        all_entries += entries
        records += [e.record() for e in entries]
        pi_rows, pi_recs = _improvement_rows(exp, entries)
        pi_records += pi_recs
        number = paper.TABLE_OF_EXPERIMENT[exp]
        tables_md.append(_write_table(out, number, scn.description, entries, pi_rows))
        for stem, names, zoom in RESPONSE_FIGURES[exp]:
            figures_written.append(figures.responses(
                results, names, out / f"{stem}.png",
                f"Fig. {stem[3:].lstrip('0')} (Section {exp}): {names[0]} vs {names[1]}", zoom))
        figures_written.append(figures.responses(
            results, CONTROLLERS, out / f"{CONTROL_FIGURES[exp]}.png",
            f"Fig. {CONTROL_FIGURES[exp][3:]} (Section {exp}): controller output",
            (19.5, 23.0) if exp in ("4.3", "4.4") else None, channel="u",
            ylabel="controller output u"))
        write_json(out / "results.json", records)

    # Section 4.6
    scn = load_scenario("paper-4.6")
    cases = run_cases(scn, record=True, progress=progress)
    delay_entries: list[Entry] = []
    for number, ctrl, stem in ((5, "TDE-ADRC", "fig14"), (6, "TDE-PESO-ADRC", "fig15")):
        by_tau = {c.sweep[scn.sweep.path]: c.result for c in cases if c.controller == ctrl}
        entries = []
        for tau, res in by_tau.items():
            for m in DELAY_METRICS:
                entries.append(Entry("4.6", ctrl, m, res.metrics.get(m),
                                     paper.DELAY_TABLES[ctrl].get(round(tau, 6), {}).get(m),
                                     res.status, tau_s=tau, diverged_at=res.diverged_at))
        delay_entries += entries
        records += [e.record() for e in entries]
        rows = [[f"{e.tau_s:.2f}"] + r[1:] for e, r in zip(entries, _table_rows(entries))]
        md = (f"### Table {number}: {ctrl} against the plant delay τs (Section 4.6)\n\n"
              + markdown_table(["τs (s)"] + TABLE_HEADER[1:], rows) + "\n")
        write_text(out / f"table{number}.md", md)
        _write_csv(out / f"table{number}.csv", ["tau_s"] + TABLE_HEADER[1:] + ["run status"],
                   [[e.tau_s, e.metric, e.value, e.paper, e.rel_diff, e.agreement, e.status]
                    for e in entries])
        tables_md.append(md)
        figures_written.append(figures.delay_sweep(
            by_tau, out / f"{stem}.png",
            f"Fig. {stem[3:]}: {ctrl} for several plant delays (Section 4.6 conditions)"))
    write_json(out / "results.json", records)
    write_json(out / "improvements.json", pi_records)

    overview = [(f"T{paper.TABLE_OF_EXPERIMENT[e.experiment]} {e.controller} {e.metric}",
                 e.value, e.paper if isinstance(e.paper, float) else None)
                for e in all_entries if e.experiment in ("4.1", "4.2", "4.3")
                and isinstance(e.paper, float)]
    figures_written.append(figures.comparison_bars(
        overview, out / "overview_tables1-3.png",
        "Tables 1–3: ours vs the paper (green ≤ 5 %, orange ≤ 20 %, red beyond)"))

    # analysis sections contributed by other modules
    parts: list[ReportPart] = []
    for i, ext in enumerate(REPORT_EXTENSIONS):
        part = report_parts.result(i, ext, out, quiet, progress.t0)
        parts.append(part)
        records += part.records
        write_json(out / "results.json", records)

    report = _report(all_entries, delay_entries, results_by_exp, tables_md, loop_summary,
                     parts, progress.elapsed)
    write_text(out / "report.md", report)
    counts = _counts(all_entries)
    summary = {"out": str(out), "records": len(records), "elapsed_s": progress.elapsed,
               "counts": counts}
    if not quiet:
        print(f"\nreproduced {len(records)} entries in {progress.elapsed:.1f} s "
              f"(Tables 1–4: " + ", ".join(f"{v} {k}" for k, v in counts.items()) + ")")
        print(f"report: {out / 'report.md'}")
    return summary


def _counts(entries: list[Entry]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for e in entries:
        if e.paper is None:
            continue
        counts[e.agreement] = counts.get(e.agreement, 0) + 1
    return counts


def _report(entries: list[Entry], delay_entries: list[Entry], results_by_exp: dict,
            tables_md: list[str], loop_summary: dict, parts: list[ReportPart],
            elapsed: float) -> str:
    from .. import __version__

    core = [e for e in entries if e.controller in ("ADRC-DI", "TDE-ADRC")
            and e.experiment in ("4.1", "4.2", "4.3") and isinstance(e.paper, float)]
    core_close = sum(1 for e in core if e.agreement == "within 5 %")
    core_rough = sum(1 for e in core if e.agreement in ("within 5 %", "within 20 %"))
    not_conv = _not_converged(entries + delay_entries)
    claims = _qualitative(results_by_exp)
    lines = [
        "# Reproduction report: TDE-ADRC and TDE-PESO-ADRC (Nahri et al., Machines 2024)",
        "",
        f"Generated by tdeadrc {__version__} (`tdeadrc reproduce`) in {elapsed:.1f} s. "
        "Every number below was computed by this run; the paper's values are transcribed "
        "from its tables.",
        "",
        "## At a glance",
        "",
        f"* ADRC with delayed input and TDE-ADRC, Tables 1–3: **{core_close} of {len(core)}** "
        f"published entries within 5 %, **{core_rough} of {len(core)}** within 20 %.",
        f"* Qualitative claim \"TDE lowers ITAE and rise time in every case of 4.1–4.3\": "
        f"**{'holds' if all(ok for _, ok in claims) else 'does not hold'}** "
        f"({sum(ok for _, ok in claims)} of {len(claims)} comparisons).",
        "* Table 4 (external disturbance) does **not** reproduce, as expected; see "
        "[Deviations](#deviations-and-why).",
        ("* Runs that do not converge: " + "; ".join(not_conv) + ". Their numbers are "
         "reported with the status beside them."
         if not_conv else "* Every run of Tables 1–6 converges."),
        "",
        "![overview](overview_tables1-3.png)",
        "",
        "## What was run",
        "",
        "Scenarios `paper-fig1`, `paper-4.1` … `paper-4.4` and `paper-4.6` (shipped with the "
        "package; `tdeadrc list`), each with ADRC with delayed input (ADRC-DI), PESO-ADRC "
        "and both with time-delay estimation, at a fixed step of 1 ms. "
        "Nothing was tuned to the tables: the parameters are the paper's, and where the paper "
        "is silent the readings below were used.",
        "",
        _choices_table(),
        "",
        "## Figure 1: hysteresis",
        "",
        f"Output range w ∈ [{loop_summary['w_min']:.3f}, {loop_summary['w_max']:.3f}], loop "
        f"width at v = 0: {fmt(loop_summary['loop_width_at_v0'], 3)}.",
        "",
        "![Figure 1](fig01_hysteresis_loop.png)",
        "",
        "## Tables",
        "",
        "Agreement: *within 5 %* / *within 20 %* / *differs* is |ours − paper| / |paper|. "
        "A number followed by *(oscillating)* or *(diverged)* comes from a run that did not "
        "converge: its output still oscillates at the end of the run, or its oscillation "
        "grows or left the divergence bound (`tdeadrc.sim.status`).",
        "",
    ]
    lines += tables_md
    lines += ["", "## Qualitative claims", ""]
    lines += [f"* {'✔' if ok else '✘'} {text}" for text, ok in claims]
    lines += ["", "## Figures", ""]
    for exp, figs in RESPONSE_FIGURES.items():
        for stem, names, _ in figs:
            lines.append(f"![{stem}]({stem}.png)")
        lines.append(f"![{CONTROL_FIGURES[exp]}]({CONTROL_FIGURES[exp]}.png)")
    lines += ["![fig14](fig14.png)", "![fig15](fig15.png)", ""]
    lines += ["## Deviations and why", "", _explanations(results_by_exp, delay_entries),
              "## Errors in the paper's own tables",
              "", PAPER_ERRORS]
    for part in parts:
        lines += [f"## {part.title}", "", part.markdown, ""]
    return "\n".join(lines) + "\n"
