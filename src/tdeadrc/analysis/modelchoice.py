"""Which linear model describes the loop that is simulated: continuous design or sampled-data.

The simulator runs every controller as difference equations at its sample time ``Ts``
(explicit Euler or ZOH observers, the backward second difference of ``ÿ``, the TDE's
``u_A(t − L)`` with ``L`` a whole number of samples).  The continuous model of
:class:`~tdeadrc.analysis.freqresp.LinearLoop` (``mode = "continuous"``) is the design those
equations approximate; the discrete one (``mode = "discrete"``) is their exact
linearisation.  :func:`choose_model` picks the discrete model

* whenever the controller has a *sampled element* the continuous model cannot show
  (:func:`sampled_elements`): a sample time ``Ts > dt``, the exact ZOH observer, time-delay
  estimation (its ``L`` of one or a few samples and its measured ``ÿ`` by finite
  differences: in continuous time ``η s²`` never rolls off, so the Nyquist count there is
  not even decidable), a PID derivative without filter (a backward difference);
* or when both models are computed and disagree materially: a different closed-loop
  verdict, delay margins further apart than :data:`DM_REL_TOL` (relative) plus one
  sample, or gain margins further apart than :data:`GM_DB_TOL`;

and keeps the continuous design model otherwise (then both agree within those
tolerances, so either may be quoted).  The reason is returned with the choice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..scenario.config import Controller, Scenario
from ..sim.build import sample_time
from .margins import Margins

#: delay margins of the two models agree within this relative difference (plus one sample)
DM_REL_TOL = 0.10
#: gain margins of the two models agree within this many dB
GM_DB_TOL = 1.0


def sampled_elements(scn: Scenario, ctrl: Controller) -> list[str]:
    """The parts of ``ctrl`` that only a sampled-data model describes (empty: none).

    Parameters
    ----------
    scn : Scenario
    ctrl : Controller

    Returns
    -------
    list of str
        One phrase per element, e.g. ``"time-delay estimation (L = 1 sample, ÿ by a
        second difference)"``.
    """
    dt = scn.simulation.dt
    ts, ns = sample_time(scn, ctrl)
    out = []
    if ns > 1:
        out.append(f"sample time Ts = {ts:g} s > dt = {dt:g} s")
    if ctrl.is_pid:
        if ctrl.pid.kd != 0.0 and ctrl.pid.tf == 0.0:
            out.append("unfiltered PID derivative (a backward difference)")
        return out
    if ctrl.eso.discretization == "zoh":
        out.append("exact ZOH observer")
    if ctrl.uses_tde:
        L = ctrl.tde.L if ctrl.tde.L is not None else ts
        n_l = max(1, int(round(L / ts))) if L > 0 else 0
        ydd = ("ÿ by a second difference" if ctrl.tde.ydd == "measured"
               else "ÿ from the observer")
        out.append(f"time-delay estimation (L = {n_l} sample{'s' if n_l != 1 else ''}, "
                   f"{ydd})")
    return out


@dataclass
class ModelChoice:
    """The linear model chosen for a loop and why.

    Attributes
    ----------
    mode : {"continuous", "discrete"}
    reason : str
        One sentence naming what decided the choice.
    sampled : list of str
        :func:`sampled_elements` of the controller.
    disagreement : str or None
        How the two models differ, when both were computed and differ materially.
    """

    mode: str
    reason: str
    sampled: list[str]
    disagreement: str | None = None


def disagreement(cont: Margins, disc: Margins, dt: float) -> str | None:
    """How the continuous and discrete margins differ beyond the tolerances, or ``None``.

    Verdicts (:attr:`Margins.closed_loop_stable`) must be equal; delay margins within
    ``DM_REL_TOL`` of the discrete one plus ``dt``; gain margins within ``GM_DB_TOL``.
    """
    vc, vd = cont.closed_loop_stable, disc.closed_loop_stable
    name = {True: "stable", False: "unstable", None: "undetermined"}
    if vc != vd:
        return f"verdicts differ (continuous {name[vc]}, discrete {name[vd]})"
    parts = []
    dc, dd = cont.delay_margin_s, disc.delay_margin_s
    if dc is not None and dd is not None and (math.isfinite(dc) or math.isfinite(dd)):
        if not (math.isfinite(dc) and math.isfinite(dd)) or \
                abs(dc - dd) > DM_REL_TOL * abs(dd) + dt:
            parts.append(f"delay margins {dc:.4g} s (continuous) vs {dd:.4g} s (discrete)")
    gc, gd = cont.gain_margin_db, disc.gain_margin_db
    if math.isfinite(gc) or math.isfinite(gd):
        if not (math.isfinite(gc) and math.isfinite(gd)) or abs(gc - gd) > GM_DB_TOL:
            parts.append(f"gain margins {gc:.4g} dB (continuous) vs {gd:.4g} dB (discrete)")
    return "; ".join(parts) or None


def choose_model(scn: Scenario, ctrl: Controller, cont: Margins | None = None,
                 disc: Margins | None = None) -> ModelChoice:
    """The model matching the simulated loop (see the module docstring).

    Parameters
    ----------
    scn : Scenario
    ctrl : Controller
    cont, disc : Margins, optional
        Margins of the continuous and discrete models; with both given, a material
        disagreement selects the discrete model.  Without them the choice rests on
        :func:`sampled_elements` alone.
    """
    sampled = sampled_elements(scn, ctrl)
    if sampled:
        return ModelChoice("discrete", "sampled-data model: the controller has "
                           + ", ".join(sampled) + ", which the continuous model does not "
                           "show", sampled)
    if cont is not None and disc is not None:
        why = disagreement(cont, disc, scn.simulation.dt)
        if why:
            return ModelChoice("discrete", "sampled-data model: the continuous design model "
                               f"and the sampled one disagree ({why})", sampled, why)
        return ModelChoice("continuous", "continuous design model: no sampled element, and "
                           f"the sampled model agrees within {100 * DM_REL_TOL:g} % (delay "
                           f"margin) and {GM_DB_TOL:g} dB (gain margin)", sampled)
    return ModelChoice("continuous", "continuous design model: no sampled element (the "
                       "sampled model was not compared)", sampled)


__all__ = ["DM_REL_TOL", "GM_DB_TOL", "ModelChoice", "choose_model", "disagreement",
           "sampled_elements"]
