"""The figures a design decision rests on: every crossing, the verdict, and the headline margins.

:func:`crossings` lists every gain crossover (phase and delay margin there) and every phase
crossover (gain margin there) of a :class:`~tdeadrc.analysis.margins.Margins`, marks the
ones that limit, and explains a negative phase margin on a loop the Nyquist count calls
stable (a conditionally stable crossing: the curve passes −1 on the far side there, so an
added phase *lead* of ``|PM|``, or an added lag of ``360° − |PM|``, would bring it onto
−1; it does not limit the delay margin unless that lag over its frequency is the smallest).

:func:`headline` picks, per margin, the number to show first: the simulated one
(:mod:`tdeadrc.analysis.confirm`) wherever the loop holds a nonlinearity and the
linearisation's figure does not agree with it within
:data:`~tdeadrc.analysis.confirm.SIM_DM_REL_TOL` / :data:`~tdeadrc.analysis.confirm.SIM_GM_DB_TOL`;
the linear one otherwise.  Its ``source`` says which.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .confirm import SIM_DM_REL_TOL, SIM_GM_DB_TOL, SimulatedMargins
from .margins import Margins


def _f(v) -> float | None:
    return None if v is None or not math.isfinite(float(v)) else float(v)


def upward_gain_margin_db(m: Margins) -> float:
    """Smallest *positive* gain margin [dB]: how far the loop gain may rise before the curve
    reaches −1 (``inf`` without one).  :attr:`Margins.gain_margin_db` is the one closest to
    0 dB, which may be a gain *reduction* margin (negative)."""
    g = m.gain_margins_db[np.isfinite(m.gain_margins_db) & (m.gain_margins_db > 0)]
    return float(g.min()) if g.size else math.inf


def crossings(m: Margins) -> dict[str, Any]:
    """Every crossing with its margin, which one limits, and notes on negative margins.

    Returns
    -------
    dict
        ``gain_crossovers``: ``[{omega_rad_s, phase_margin_deg, delay_margin_s,
        limits}]`` (``limits``: ``"delay"``, ``"phase"``, both, or none);
        ``phase_crossovers``: ``[{omega_rad_s, gain_margin_db, limits}]`` (``"gain up"``
        for the smallest positive margin, ``"gain down"`` for the negative one closest to
        0 dB); ``notes``: one sentence per conditionally stable crossing.
    """
    stable = m.closed_loop_stable
    gc = []
    i_dm = int(np.argmin(m.delay_margins_s)) if m.delay_margins_s.size else None
    i_pm = int(np.argmin(np.abs(m.phase_margins_deg))) if m.phase_margins_deg.size else None
    notes = []
    for i, (w, pm, dm) in enumerate(zip(m.gain_crossovers, m.phase_margins_deg,
                                        m.delay_margins_s)):
        lim = []
        if i == i_dm and stable is not False:
            lim.append("delay")
        if i == i_pm:
            lim.append("phase")
        gc.append({"omega_rad_s": _f(w), "phase_margin_deg": _f(pm),
                   "delay_margin_s": _f(dm) if stable is not False else None,
                   "limits": lim})
        if pm < 0 and stable:
            notes.append(
                f"the crossing at {w:.4g} rad/s has a phase margin of {pm:.4g} deg, yet the "
                "Nyquist count finds the closed loop stable: the curve passes -1 on its far "
                "side there (a conditionally stable crossing), so a phase lead of "
                f"{-pm:.4g} deg or an extra lag of {360 + pm:.4g} deg (a delay of "
                f"{dm:.4g} s) would bring it onto -1"
                + ("; it limits the delay margin" if i == i_dm else
                   "; it does not limit the delay margin"))
    pc = []
    g = m.gain_margins_db
    pos = np.flatnonzero(np.isfinite(g) & (g > 0))
    neg = np.flatnonzero(np.isfinite(g) & (g <= 0))
    i_up = int(pos[np.argmin(g[pos])]) if pos.size else None
    i_dn = int(neg[np.argmax(g[neg])]) if neg.size else None
    for i, (w, gm) in enumerate(zip(m.phase_crossovers, g)):
        lim = (["gain up"] if i == i_up else []) + (["gain down"] if i == i_dn else [])
        pc.append({"omega_rad_s": _f(w), "gain_margin_db": _f(gm), "limits": lim})
    if i_dn is not None and stable:
        notes.append(f"the loop gain may also fall by at most {-g[i_dn]:.4g} dB (phase "
                     f"crossing at {m.phase_crossovers[i_dn]:.4g} rad/s) before the closed "
                     "loop loses stability")
    return {"gain_crossovers": gc, "phase_crossovers": pc, "notes": notes}


def verdict(m: Margins, other: Margins | None, mode: str,
            sim: SimulatedMargins | None) -> tuple[str, str]:
    """``(verdict, source)``: ``"stable"``, ``"unstable"`` or ``"undetermined"``, and what
    decided it.  The chosen model decides where it can; else the other time base; the
    simulated nominal run is named beside either, and decides where neither model does."""
    alt = "continuous" if mode == "discrete" else "discrete"
    name = {True: "stable", False: "unstable"}
    if sim is not None and m.closed_loop_stable is not None and \
            (sim.nominal_status == "converged") != m.closed_loop_stable:
        return ("stable" if sim.nominal_status == "converged" else "unstable",
                f"simulation (nominal run {sim.nominal_status}); the {mode} linear model "
                f"says {name[m.closed_loop_stable]}, so it does not describe this loop")
    if m.closed_loop_stable is not None:
        return name[m.closed_loop_stable], f"Nyquist count, {mode} model"
    if other is not None and other.closed_loop_stable is not None:
        return (name[other.closed_loop_stable],
                f"Nyquist count, {alt} model (the {mode} one is undetermined: "
                f"{m.verdict_reason})")
    if sim is not None:
        v = "stable" if sim.nominal_status == "converged" else "unstable"
        return v, (f"simulation (nominal run {sim.nominal_status}); no linear model decides: "
                   f"{m.verdict_reason}")
    return "undetermined", (f"no model decides ({m.verdict_reason}); a wider frequency "
                            "range or a finer grid would, and the simulated check does: "
                            "run with confirm=True (CLI: --simulate)")


def headline(m: Margins, mode: str, sim: SimulatedMargins | None,
             nonlinear: list[str]) -> dict[str, Any]:
    """Delay and gain margin to show first, each with its source and the other figure.

    The linear figures are those of the model of mode ``mode``; with a simulation ``sim``
    the simulated ones replace them unless both agree within the tolerances.
    """
    lin_dm = m.delay_margin_s
    # an unstable closed loop has no margins (its crossings only say where -1 lies)
    lin_gm = upward_gain_margin_db(m) if m.closed_loop_stable is not False else None
    out: dict[str, Any] = {
        "linear_model": mode, "linear_delay_margin_s": _f(lin_dm),
        "linear_gain_margin_db": _f(lin_gm), "delay_margin_s": _f(lin_dm),
        "gain_margin_db": _f(lin_gm),
        "delay_source": f"linear ({mode} model)", "gain_source": f"linear ({mode} model)",
        "tolerance": {"delay_rel": SIM_DM_REL_TOL, "gain_db": SIM_GM_DB_TOL},
        "nonlinear_elements": list(nonlinear)}
    if sim is None:
        if nonlinear:
            out["delay_source"] += ", not confirmed by simulation"
            out["gain_source"] += ", not confirmed by simulation"
        return out
    d = sim.delay
    if d.last_converging is None:
        out["delay_margin_s"] = None
        out["delay_source"] = f"simulation: the nominal run is {sim.nominal_status}"
    else:
        agree = (lin_dm is not None and math.isfinite(lin_dm) and d.first_failing is not None
                 and abs(lin_dm - d.last_converging) <= SIM_DM_REL_TOL * d.last_converging
                 + d.resolution)
        if agree:
            out["delay_source"] = (f"linear ({mode} model), confirmed by simulation (within "
                                   f"{100 * SIM_DM_REL_TOL:g} %)")
        else:
            out["delay_margin_s"] = d.last_converging
            out["delay_source"] = ("simulation (last converging extra delay"
                                   + (f"; none failed up to {d.searched_to:.4g} s)"
                                      if d.first_failing is None else ")"))
    g = sim.gain
    if not g.available:
        out["gain_source"] += f", not confirmed by simulation ({g.reason})"
    elif g.last_converging is None:
        out["gain_margin_db"] = None
        out["gain_source"] = f"simulation: the nominal run is {sim.nominal_status}"
    else:
        agree = (lin_gm is not None and math.isfinite(lin_gm) and g.first_failing is not None
                 and abs(lin_gm - g.last_converging) <= SIM_GM_DB_TOL + g.resolution)
        if agree:
            out["gain_source"] = (f"linear ({mode} model), confirmed by simulation (within "
                                  f"{SIM_GM_DB_TOL:g} dB)")
        else:
            out["gain_margin_db"] = g.last_converging
            out["gain_source"] = ("simulation (last converging plant-gain factor"
                                  + (f"; none failed up to {g.searched_to:.4g} dB)"
                                     if g.first_failing is None else ")"))
    return out


__all__ = ["crossings", "headline", "upward_gain_margin_db", "verdict"]
