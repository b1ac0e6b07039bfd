"""Section 4.7 of the reproduction report: margins of the paper's four controllers with
exact delays, their check by simulation, the paper-style numbers and Figures 16 and 17."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

from ..analysis.freqresp import LinearLoop, hysteresis_small_signal_gain
from ..analysis.margins import Margins
from ..analysis.plots import stability_figure
from ..analysis.stability import SUMMARY_KEYS, ControllerStability, analyse, with_sweep
from .tables import PAPER_MARGINS

_FIGURES = {"TDE-ADRC": "fig16_tde_adrc_stability.png",
            "TDE-PESO-ADRC": "fig17_tde_peso_adrc_stability.png",
            "ADRC-DI": "fig16_adrc_di_stability.png",
            "PESO-ADRC": "fig17_peso_adrc_stability.png"}

def _f(v: float | None, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:.{digits}g}" if abs(v) < 1e4 else f"{v:.3e}"


def _margin_cells(m: Margins) -> list[str]:
    return [f"{_f(m.gain_margin_db)} @ {_f(m.phase_crossover_rad_s)}",
            f"{_f(m.phase_margin_deg)} @ {_f(m.gain_crossover_rad_s)}",
            _f(m.delay_margin_s)]


def report_part(out_dir: Path, progress: Callable[[str], None]):
    """The "Section 4.7" part of the reproduction report (figures 16 and 17 included).

    For the four controllers of scenarios ``paper-4.1`` and ``paper-4.2``: margins of the
    linearised loop (exact delays, continuous time; the discrete-time model as a check),
    the paper-style margins of the closed loop ``r → y``, the paper's numbers, and the
    extra plant delay at which the nonlinear simulation stops converging (bisection,
    1 ms resolution).  Writes the Bode/Nyquist figures of ``paper-4.1`` into ``out_dir``.

    Parameters
    ----------
    out_dir : Path
        Output folder.
    progress : callable
        Receives one-line progress messages.

    Returns
    -------
    tdeadrc.output.tables.ReportPart
    """
    from ..output.tables import ReportPart, markdown_table
    from ..scenario.load import load_scenario

    out_dir = Path(out_dir)
    records: list[dict[str, Any]] = []
    files: list[Path] = []
    md = ["Margins of the loop broken at the plant input, every block in its linear zone and "
          "every delay exact (e^{-jωτ}, no Padé); the Nyquist count includes the open-loop "
          "poles of the controller (the predictor's integrator of PESO-ADRC sits at s = 0 "
          "and is passed by indentation).  *Paper-style* feeds the closed-loop r→y response "
          "to the same margin routine, which is not a stability margin but comes close to "
          "the paper's phase and delay margins.  *Simulated* is the smallest extra plant "
          "output delay (whole 1 ms samples, found by a forward scan and bisection) at which "
          "the nonlinear simulation no longer converges (envelope of |dy/dt| not decaying "
          "over the last 20 s of a 40 s run).", ""]
    summary: dict[str, list[tuple[str, ControllerStability]]] = {}
    # every linear analysis and its figure first, the simulated sweeps after them: from an
    # empty cache this part starts while the closed loop is still being compiled, and the
    # linear work needs none (tdeadrc.paper.workers)
    linear: dict[tuple[str, str], ControllerStability] = {}
    for sname in ("paper-4.1", "paper-4.2"):
        scn = load_scenario(sname)
        for ctrl in scn.controllers:
            progress(f"4.7: {sname} {ctrl.name} margins")
            a = linear[sname, ctrl.name] = analyse(
                scn, ctrl, mode="continuous", confirm=False,
                paper=PAPER_MARGINS.get(ctrl.structure) if sname == "paper-4.1" else None)
            if sname == "paper-4.1" and ctrl.structure in _FIGURES:
                files.append(stability_figure(
                    LinearLoop(scn, ctrl), a.margins, out_dir / _FIGURES[ctrl.structure],
                    f"{ctrl.name} (Section 4.1): loop broken at the plant input, exact delays",
                    a.paper))
    for sname in ("paper-4.1", "paper-4.2"):
        scn = load_scenario(sname)
        rows = []
        summary[sname] = []
        hyst = scn.hysteresis.enabled
        g_ss = hysteresis_small_signal_gain(scn)
        for ctrl in scn.controllers:
            progress(f"4.7: {sname} {ctrl.name}")
            a = with_sweep(scn, ctrl, linear[sname, ctrl.name])
            summary[sname].append((ctrl.name, a))
            m, ps, d = a.margins, a.paper_style, a.discrete
            paper = a.paper if sname == "paper-4.1" else None
            sw = a.sweep
            sim = sw.simulated_s if sw else None
            stable_txt = {True: "stable", False: "unstable", None: "?"}[m.closed_loop_stable]
            cells = _margin_cells(m)
            if not m.closed_loop_stable:
                cells[2] = "– (closed loop unstable)"
            row = [ctrl.name, *cells, f"{m.nyquist_encirclements} / "
                   f"{m.open_loop_unstable_poles} → {stable_txt}",
                   _f(d.delay_margin_s) if d.closed_loop_stable else "–"]
            if hyst:
                ssm = a.small_signal
                row.append(_f(ssm.delay_margin_s) if ssm and ssm.closed_loop_stable else
                           ("unstable" if ssm else "–"))
            row += [_f(sim), *(_margin_cells(ps))]
            if not hyst:
                row.append(" / ".join([f"{_f(paper[k])}" for k in SUMMARY_KEYS])
                           if paper else "–")
            rows.append(row)
            exp = scn.experiment or sname
            base = {"experiment": f"4.7/{exp}", "controller": ctrl.name}
            for key in SUMMARY_KEYS:
                val = getattr(m, key)
                # the linear verdict (Nyquist) is not a run status: its own key
                records.append({**base, "metric": key,
                                "value": val if val is not None and math.isfinite(val)
                                else None,
                                "paper": paper.get(key) if paper else None,
                                "closed_loop_stable": m.closed_loop_stable})
                pv = getattr(ps, key)
                records.append({**base, "metric": f"paper_style_{key}",
                                "value": pv if pv is not None and math.isfinite(pv) else None,
                                "paper": paper.get(key) if paper else None,
                                "closed_loop_stable": None})
            records.append({**base, "metric": "nyquist_encirclements",
                            "value": m.nyquist_encirclements, "paper": 0 if paper else None,
                            "closed_loop_stable": m.closed_loop_stable})
            # the status of the nominal simulated run (zero extra delay)
            records.append({**base, "metric": "simulated_extra_delay_at_loss_s", "value": sim,
                            "paper": paper.get("delay_margin_s") if paper else None,
                            "status": sw.nominal.status if sw else None,
                            "converged": sw.nominal.converging if sw else None})
        head = ["controller", "Gm dB @ rad/s", "Pm deg @ rad/s", "DM s", "N / P → verdict",
                "DM s (discrete)"]
        if hyst:
            head.append(f"DM s (hysteresis gain β = {g_ss:g})")
        head += ["simulated extra delay at loss s", "paper-style Gm @", "paper-style Pm @",
                 "paper-style DM s"]
        if not hyst:
            head.append("paper: Gm / ω / Pm / ω / DM")
        md.append(f"**{sname}**" + (" (hysteresis in the simulation; the linear model "
                                    "ignores it, or replaces it by its small-signal slope β)"
                                    if hyst else ""))
        md.append("")
        md.append(markdown_table(head, rows))
        md.append("")
    md.append(_narrative(summary))
    md.append("")
    for st, fn in _FIGURES.items():
        md.append(f"![{st}]({fn})")
    return ReportPart(title="Section 4.7: stability analysis with exact delays",
                      markdown="\n".join(md), records=records, files=files)


def _narrative(summary: dict[str, list[tuple[str, ControllerStability]]]) -> str:
    """Sentences that state what the tables show, computed from them."""
    out = []
    agree, disagree = [], []
    for name, a in summary.get("paper-4.1", []):
        sw = a.sweep
        if sw is None or sw.simulated_s is None or not sw.predicted_s:
            disagree.append(f"{name} (no threshold found)")
            continue
        rel = 100.0 * sw.relative_difference
        (agree if sw.agrees(0.03) else disagree).append(
            f"{name} {sw.simulated_s:.3f} s vs {sw.predicted_s:.4f} s ({rel:+.1f} %)")
    if agree:
        out.append("Section 4.1 (no hysteresis): the simulated loss of stability agrees with "
                   "the linear delay margin within 3 % (plus one sample) for " +
                   "; ".join(agree) + ".")
    if disagree:
        out.append("It does not for " + "; ".join(disagree) + ".")
    tde = dict(summary.get("paper-4.1", [])).get("TDE-ADRC")
    if tde is not None and tde.sweep is not None and tde.sweep.simulated_s is not None:
        from ..scenario.load import load_scenario

        scn_delay = load_scenario("paper-4.1").plant.output_delay + tde.sweep.simulated_s
        out.append(f"TDE-ADRC loses stability at a plant delay of about {scn_delay:.3f} s, "
                   "consistent with the heavy oscillation of the paper's Table 5 at 0.19 s and "
                   "not with the 1.6 s delay margin the paper reports, which is close to the "
                   "paper-style (closed-loop) reading instead.")
    inside, outside = [], []
    for name, a in summary.get("paper-4.2", []):
        sw, ss = a.sweep, a.small_signal
        if sw is None or sw.simulated_s is None or ss is None:
            continue
        lo = a.margins.delay_margin_s if a.margins.closed_loop_stable else 0.0
        hi = ss.delay_margin_s if ss.closed_loop_stable else math.inf
        (inside if min(lo, hi) - sw.resolution_s <= sw.simulated_s <=
         max(lo, hi) + sw.resolution_s else outside).append(
            f"{name} {sw.simulated_s:.3f} s in [{lo:.3f}, {hi:.3f}]")
    if inside:
        out.append("Section 4.2 (series hysteresis, which the linear model leaves out): the "
                   "simulated threshold lies between the delay margins for actuator gain 1 and "
                   "for the hysteresis' small-signal slope β for " + "; ".join(inside) +
                   ".  Near the threshold the oscillation is large and the Duhem loop's "
                   "effective gain depends on its amplitude, so the linear numbers are bounds "
                   "there, not predictions.")
    if outside:
        out.append("Outside that bracket: " + "; ".join(outside) + ".")
    return "  ".join(out)
