"""Margin constraints of a tuned design, confirmed by simulation before it is returned.

During the search, margin constraints are evaluated on the linear model that matches the
simulated controller (:func:`tdeadrc.studies.objective.margin_values`).  The design the
search returns is then analysed once more, with the simulated loop's margins measured
(:func:`tdeadrc.analysis.stability.analyse` with ``confirm=True``: bisections on an extra
plant output delay and on a plant-gain factor, with the simulator's own run status), and
every margin constraint is checked against them:

* ``delay_margin`` and ``gain_margin_db``: the simulated margin lies between the last
  converging change and the first failing one; a lower bound (``>=``, ``>``) is
  contradicted when the loop already fails at or below it, an upper bound when it still
  converges above it (so the check is exact to the bracket: one sample, 0.05 dB);
* ``phase_margin`` has no simulated counterpart and is checked on the linear model only
  (said so in the check).

A design whose constraint the simulation contradicts is no solution: :func:`confirm_design`
says which constraint and by how much, and :func:`tdeadrc.studies.tune.tune` then returns
no design.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from .objective import MARGIN_ALIASES, Constraint


def _sim_value(c: Constraint, lo: float | None, hi: float | None, searched: float) -> float:
    """The simulated margin most favourable to ``c`` inside its bracket ``[lo, hi)``."""
    if c.op in (">", ">="):
        return (searched if hi is None else hi * (1.0 - 1e-12) if hi > 0 else -1e-300)
    return math.nan if lo is None else lo


def confirm_design(scn, controller: str, margin_c: Sequence[Constraint],
                   metrics: Mapping[str, float | None]) -> tuple[dict[str, float | None],
                                                                 dict[str, Any]]:
    """Margins of the tuned design and the check of its margin constraints by simulation.

    Parameters
    ----------
    scn : Scenario
        The tuned scenario (the tuning horizon).
    controller : str
    margin_c : sequence of Constraint
        The constraints that use margins.
    metrics : mapping
        The design's other indices (for constraints mixing margins and metrics).

    Returns
    -------
    margins : dict
        ``gain_margin_db``, ``phase_margin``, ``delay_margin``: the headline figures
        (:attr:`tdeadrc.analysis.stability.ControllerStability.headline`).
    check : dict
        ``model``, ``reason``, ``linear``, ``simulated``, per-constraint results
        (``constraints``: text, linear value held, simulated held, note), ``contradicted``
        (texts) and ``message`` (one line, or ``None``).
    """
    from ..analysis.headline import upward_gain_margin_db
    from ..analysis.stability import analyse

    a = analyse(scn, controller, discrete_check=False, small_signal=False, confirm=True,
                paper_style=False)
    m, h, sim = a.margins, a.headline, a.simulated
    stable = m.closed_loop_stable is True
    linear = {"gain_margin_db": upward_gain_margin_db(m) if stable else math.nan,
              "phase_margin": m.phase_margin_deg if stable else math.nan,
              "delay_margin": (m.delay_margin_s if stable and m.delay_margin_s is not None
                               else math.nan)}
    base = {k: (math.nan if v is None else float(v)) for k, v in metrics.items()}
    rows, bad = [], []
    for c in margin_c:
        lin_vals = {**base, **linear, **{a_: linear[n] for a_, n in MARGIN_ALIASES.items()}}
        sim_vals = dict(lin_vals)
        notes = []
        d, g = sim.delay, sim.gain
        if sim.nominal_status != "converged":
            sim_vals.update({"delay_margin": math.nan, "gain_margin_db": math.nan})
            notes.append(f"the nominal run is {sim.nominal_status}")
        else:
            sim_vals["delay_margin"] = _sim_value(c, d.last_converging, d.first_failing,
                                                  d.searched_to)
            if g.available:
                sim_vals["gain_margin_db"] = _sim_value(c, g.last_converging, g.first_failing,
                                                        g.searched_to)
            else:
                notes.append(f"gain margin not simulated: {g.reason}")
        if "phase_margin" in c.names or "phase_margin_deg" in c.names:
            notes.append("phase margin: linear model only (no simulated counterpart)")
        sim_vals.update({a_: sim_vals[n] for a_, n in MARGIN_ALIASES.items()})
        held_lin = bool(c.holds({k: np.array([v]) for k, v in lin_vals.items()})[0])
        held_sim = bool(c.holds({k: np.array([v]) for k, v in sim_vals.items()})[0])
        rows.append({"constraint": c.text, "linear": held_lin, "simulated": held_sim,
                     "notes": notes})
        if not held_sim:
            bad.append(c.text)
    msg = None
    if bad:
        d, g = sim.delay, sim.gain
        facts = []
        if sim.nominal_status != "converged":
            facts.append(f"the nominal run is {sim.nominal_status}")
        else:
            if d.first_failing is not None:
                facts.append(f"the simulated loop stops converging at an extra delay of "
                             f"{d.first_failing:.4g} s")
            if g.available and g.first_failing is not None:
                facts.append(f"at a plant gain x{10 ** (g.first_failing / 20):.3g} "
                             f"({g.first_failing:.3g} dB)")
        msg = (f"the best candidate meets {', '.join(repr(b) for b in bad)} on the {a.mode} "
               f"model but the simulation contradicts it ({'; '.join(facts)}): no design "
               "meets the constraints; relax them or widen the bounds")
    check = {"model": a.mode, "reason": a.model_reason, "linear": linear,
             "headline": h, "simulated": sim.to_dict(), "constraints": rows,
             "contradicted": bad, "message": msg, "warnings": list(a.warnings)}
    tuned = {"gain_margin_db": h["gain_margin_db"],
             "phase_margin": linear["phase_margin"] if stable else None,
             "delay_margin": h["delay_margin_s"]}
    return tuned, check


__all__ = ["confirm_design"]
