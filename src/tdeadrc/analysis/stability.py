"""Section 4.7 done right: margins, their check by simulation, paper-style numbers, figures.

* :func:`analyse` — margins of the linearised loop (:class:`tdeadrc.analysis.freqresp.LinearLoop`)
  next to the "paper-style" numbers and the paper's own; :func:`analysis_stages` gives the
  same analysis in two steps (the chosen model's margins first) for interactive use.
* :func:`convergence` (:mod:`tdeadrc.analysis.delaysweep`, as the next) — does a simulated run settle?  The run status of
  :mod:`tdeadrc.sim.status` with its thresholds exposed: the rate of change of the output,
  ``|dy/dt|``, is measured over the last part of a long run, in two equal windows; its
  envelope growth rate ``σ = ln(max|ẏ|₂ / max|ẏ|₁) / T_w`` [1/s] must be below
  ``−sigma_tol`` (or the output already at rest to round-off, or settled inside a narrow
  band), and the output must no longer swing by more than half the reference step.  A
  bounded but sustained or growing oscillation (a limit cycle that the fhan/fal
  saturation creates) is *not* converging, and neither is a run the simulator stops at
  its divergence bound.
* :func:`simulated_delay_margin` — bisection, in whole samples, on the extra plant output
  delay at which the nonlinear simulation (:func:`tdeadrc.simulate`) stops converging.
  It asks :func:`convergence` for the trend alone (``swing = inf``, ``band = 0``): near
  the threshold the oscillation is small, and whether it decays is what decides.
* :func:`linear_zone_report` (:mod:`tdeadrc.analysis.zones`) — whether a recorded run stayed inside the linear zones of fal
  (``|z1 − y_m| ≤ δ``) and fhan (NLSEF and TD: ``|x1 + h x2| ≤ r h²`` and
  ``|x1 + 2h x2| ≤ r h²``), so the linear analysis applies.
* the "Section 4.7" part of ``tdeadrc reproduce`` is in :mod:`tdeadrc.paper.section47`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Iterator

import numpy as np

from ..scenario.config import Controller, Scenario
from ..sim.timeresp import simulate
from .delaysweep import (Convergence, DelaySweep, convergence,  # noqa: F401  (API)
                         simulated_delay_margin, with_extra_delay)
from .freqresp import LinearLoop, hysteresis_small_signal_gain
from .margins import Margins
from .zones import LinearZones, Zone, linear_zone_report  # noqa: F401  (API)

SUMMARY_KEYS = ("gain_margin_db", "phase_crossover_rad_s", "phase_margin_deg",
                "gain_crossover_rad_s", "delay_margin_s")


# ---- analysis of a scenario ---------------------------------------------------------------
@dataclass
class ControllerStability:
    """Margins of one loop on the model that describes it, their simulated confirmation,
    the paper-style numbers and (optionally) the trend-based delay sweep.

    Attributes
    ----------
    controller, structure : str
    margins : Margins
        Margins of the chosen model (:attr:`mode`).
    paper_style : Margins or None
    discrete : Margins or None
        Margins in the *other* time base (continuous when :attr:`mode` is discrete).
    actuator_gain : float
    small_signal : Margins or None
        With the hysteresis' small-signal gain.
    sweep : DelaySweep or None
        :func:`simulated_delay_margin` (``simulate_sweep=True``).
    paper : dict or None
    mode : str
        Time base of :attr:`margins`.
    model_reason : str
        Why that model (:func:`tdeadrc.analysis.modelchoice.choose_model`).
    simulated : SimulatedMargins or None
        Delay and gain margins of the simulated loop (:mod:`tdeadrc.analysis.confirm`).
    operating_point : OperatingPointCheck or None
    warnings : list of str
        What may make a figure here not describe the simulated loop.
    seconds : float
        Wall time of the analysis [s].
    pending : list of str
        What a first step of :func:`analysis_stages` leaves to the next (empty in the
        complete analysis, which :func:`analyse` returns).
    """

    controller: str
    structure: str
    margins: Margins
    paper_style: Margins | None
    discrete: Margins | None
    actuator_gain: float
    small_signal: Margins | None = None   # with the hysteresis' small-signal gain
    sweep: DelaySweep | None = None
    paper: dict[str, float] | None = None
    mode: str = "continuous"
    model_reason: str = ""
    simulated: Any = None
    operating_point: Any = None
    nonlinear: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0
    _loop: LinearLoop | None = field(default=None, repr=False)
    pending: list[str] = field(default_factory=list)

    @property
    def crossings(self) -> dict[str, Any]:
        """Every crossing and its margin (:func:`tdeadrc.analysis.headline.crossings`)."""
        from .headline import crossings

        return crossings(self.margins)

    @property
    def verdict(self) -> tuple[str, str]:
        """``(verdict, source)`` (:func:`tdeadrc.analysis.headline.verdict`)."""
        from .headline import verdict

        return verdict(self.margins, self.discrete, self.mode, self.simulated)

    @property
    def headline(self) -> dict[str, Any]:
        """Delay and gain margin to quote, with their source
        (:func:`tdeadrc.analysis.headline.headline`)."""
        from .headline import headline

        return headline(self.margins, self.mode, self.simulated, self.nonlinear)

    @property
    def loop(self) -> LinearLoop:
        """The :class:`~tdeadrc.analysis.freqresp.LinearLoop` of :attr:`margins`."""
        if self._loop is None:
            raise ValueError("no linear loop kept with this result")
        return self._loop

    def frequency_response(self, omega: np.ndarray | None = None, n: int = 800
                           ) -> dict[str, np.ndarray]:
        """Arrays for Bode and Nyquist plots of the analysed loop (chosen model).

        Parameters
        ----------
        omega : ndarray, optional
            Frequencies [rad/s] (default: ``n`` log-spaced points up to the model's top
            frequency, ``π/dt`` for the sampled model).

        Returns
        -------
        dict
            ``omega`` [rad/s], ``L`` (complex loop transfer, broken at the plant input),
            ``magnitude_db``, ``phase_deg`` (unwrapped), ``T`` (closed loop ``r → y``).
        """
        ll = self.loop
        w = ll.default_grid(n) if omega is None else np.asarray(omega, float)
        L = ll.loop(w)
        return {"omega": w, "L": L, "magnitude_db": 20.0 * np.log10(np.abs(L)),
                "phase_deg": np.degrees(np.unwrap(np.angle(L))), "T": ll.closed_loop(w)}

    def to_dict(self) -> dict[str, Any]:
        out = {"controller": self.controller, "structure": self.structure,
               "actuator_gain": self.actuator_gain, **self.margins.to_dict(),
               "paper_style": None if self.paper_style is None else
               {k: self.paper_style.to_dict()[k] for k in SUMMARY_KEYS},
               "paper": self.paper}
        if self.discrete is not None:
            out["discrete"] = {k: self.discrete.to_dict()[k] for k in
                               SUMMARY_KEYS + ("nyquist_encirclements", "closed_loop_stable")}
            out["other_model"] = {"mode": "continuous" if self.mode == "discrete"
                                  else "discrete", **out["discrete"]}
        if self.small_signal is not None:
            out["hysteresis_small_signal"] = {k: self.small_signal.to_dict()[k] for k in
                                              SUMMARY_KEYS + ("nyquist_encirclements",
                                                              "closed_loop_stable")}
        if self.sweep is not None:
            s = self.sweep
            out["simulated"] = {"extra_delay_at_loss_s": s.simulated_s,
                                "last_converging_s": s.last_converging_s,
                                "resolution_s": s.resolution_s,
                                "predicted_s": s.predicted_s,
                                "relative_difference": s.relative_difference,
                                "nominal_converging": s.nominal.converging}
        v, vsrc = self.verdict
        out.update({"mode": self.mode, "model_reason": self.model_reason,
                    "verdict": v, "verdict_source": vsrc, "crossings": self.crossings,
                    "headline": self.headline, "nonlinear_elements": list(self.nonlinear),
                    "confirmation": None if self.simulated is None
                    else self.simulated.to_dict(),
                    "operating_point": None if self.operating_point is None
                    else self.operating_point.to_dict(),
                    "warnings": list(self.warnings), "seconds": round(self.seconds, 3)})
        if self.pending:  # a first step of analysis_stages (never in analyse's result)
            out["pending"] = list(self.pending)
        return out


CONFIRM = ("auto", True, False)   # values of analyse's ``confirm``


def analyse(scn: Scenario, controller: str | Controller, *, mode: str = "auto",
            actuator_gain: float = 1.0, at: str = "input", discrete_check: bool = True,
            small_signal: bool = True, simulate_sweep: bool = False,
            sweep_kwargs: dict | None = None,
            paper: dict[str, float] | None = None, confirm: bool | str = "auto",
            confirm_kwargs: dict | None = None, paper_style: bool = True
            ) -> ControllerStability:
    """Margins of one configured loop on the model that describes it, checked by simulation.

    The single entry point of ``tdeadrc margins``, ``compare``, ``tune`` and the API.

    Parameters
    ----------
    scn : Scenario
    controller : str or Controller
    mode : {"auto", "continuous", "discrete"}
        Time base of the main analysis (:class:`~tdeadrc.analysis.freqresp.LinearLoop`).
        ``"auto"`` (default): the model matching the simulated controller
        (:func:`~tdeadrc.analysis.modelchoice.choose_model`: sampled-data where the
        controller has a sampled element or the two models disagree), its reason in
        :attr:`ControllerStability.model_reason`.
    actuator_gain : float
        Actuator gain of the linear model (1 ignores hysteresis).
    at : {"input", "output"}
        Loop break point.
    discrete_check : bool
        Also analyse in the other time base (reported as ``discrete``); ``mode = "auto"``
        computes both where the choice needs them.
    small_signal : bool
        With hysteresis enabled, also analyse with its small-signal gain
        (:func:`~tdeadrc.analysis.freqresp.hysteresis_small_signal_gain`).
    simulate_sweep : bool
        Run :func:`simulated_delay_margin` (the trend-based sweep of Section 4.7); the
        prediction it is compared with is the main delay margin (or, when that loop is
        unstable, the small-signal one).
    paper : dict, optional
        Published margins to show beside ours (keys of ``SUMMARY_KEYS``); only for the
        paper's own scenarios, never attached to a user's loop.
    confirm : {"auto", True, False}
        Measure the delay and gain margins of the simulated loop
        (:func:`tdeadrc.analysis.confirm.simulated_margins`) and check the operating point
        (:func:`tdeadrc.analysis.confirm.operating_point_check`).  ``"auto"`` (default):
        where the loop holds a nonlinearity the linear model replaces
        (:func:`tdeadrc.analysis.confirm.nonlinear_elements`); ``False`` skips it (for
        interactive use: the headline then says the figure is not confirmed).
        Where neither linear model decides the verdict, ``"auto"`` runs it too.
    confirm_kwargs : dict, optional
        Passed to :func:`tdeadrc.analysis.confirm.simulated_margins`.
    paper_style : bool
        Compute the paper-style numbers (``False``: :attr:`ControllerStability.paper_style`
        is ``None``; tuning skips them).
    """
    for result in analysis_stages(
            scn, controller, mode=mode, actuator_gain=actuator_gain, at=at,
            discrete_check=discrete_check, small_signal=small_signal,
            simulate_sweep=simulate_sweep, sweep_kwargs=sweep_kwargs, paper=paper,
            confirm=confirm, confirm_kwargs=confirm_kwargs, paper_style=paper_style):
        pass
    return result


#: placeholder of the other time base's margins before :func:`analysis_stages` computes them
_LATER = object()


def analysis_stages(scn: Scenario, controller: str | Controller, *, mode: str = "auto",
            actuator_gain: float = 1.0, at: str = "input", discrete_check: bool = True,
            small_signal: bool = True, simulate_sweep: bool = False,
            sweep_kwargs: dict | None = None,
            paper: dict[str, float] | None = None, confirm: bool | str = "auto",
            confirm_kwargs: dict | None = None, paper_style: bool = True
            ) -> Iterator[ControllerStability]:
    """:func:`analyse` in two steps: the margins of the chosen model first, then the rest.

    Yields a first :class:`ControllerStability` as soon as the model is chosen and its
    margins are known (the ones the complete analysis reports, bit for bit), with
    :attr:`ControllerStability.pending` naming what is still to come (the other time base
    where the choice did not need it, the paper-style and small-signal numbers, the
    simulated confirmation) and none of it filled in; then the complete analysis, which
    is what :func:`analyse` returns (its ``pending`` empty).  Same parameters as
    :func:`analyse`.  An interactive caller shows the first and replaces it by the second;
    a caller that stops after the first skips the rest.

    Parameters
    ----------
    scn, controller
        As for :func:`analyse`, and so are the keyword arguments.
    """
    import time

    from .confirm import nonlinear_elements, operating_point_check, simulated_margins
    from .modelchoice import choose_model, sampled_elements

    t0 = time.perf_counter()
    if confirm not in CONFIRM:
        raise ValueError(f"confirm = {confirm!r}: must be 'auto', True or False")
    ctrl = controller if isinstance(controller, Controller) else scn.controller(controller)
    if mode == "auto":
        if sampled_elements(scn, ctrl):
            choice = choose_model(scn, ctrl)
            ll = LinearLoop(scn, ctrl, choice.mode, actuator_gain)
            m = ll.margins(at)
            # the choice did not need the other time base: computed after the first yield
            other, other_mode = (_LATER if discrete_check else None), "continuous"
        else:
            ll_c = LinearLoop(scn, ctrl, "continuous", actuator_gain)
            m_c = ll_c.margins(at)
            m_d = _other(scn, ctrl, "discrete", actuator_gain, at)
            choice = choose_model(scn, ctrl, m_c, m_d)
            if choice.mode == "continuous" or m_d is None:
                ll, m, other = ll_c, m_c, m_d
            else:
                ll = LinearLoop(scn, ctrl, "discrete", actuator_gain)
                m, other = m_d, m_c
        used, reason = choice.mode, choice.reason
    else:
        ll = LinearLoop(scn, ctrl, mode, actuator_gain)
        m = ll.margins(at)
        used = ll.mode
        reason = f"{used} model, as asked (mode = {mode!r})"
        other = _LATER if discrete_check else None
        other_mode = "discrete" if used == "continuous" else "continuous"
    nonlinear = nonlinear_elements(scn, ctrl)
    g_ss = hysteresis_small_signal_gain(scn)
    with_ss = small_signal and scn.hysteresis.enabled and g_ss != actuator_gain
    # whether the confirmation runs may hang on the other model, not computed yet
    maybe_undecided = m.closed_loop_stable is None and (
        other is None or other is _LATER or other.closed_loop_stable is None)
    will_confirm = confirm is True or (confirm == "auto" and (bool(nonlinear)
                                                              or maybe_undecided))
    pending = [what for what, due in (
        ("other-model margins", other is _LATER), ("paper-style margins", paper_style),
        ("small-signal margins", with_ss), ("simulated delay sweep", simulate_sweep),
        ("simulated confirmation", will_confirm)) if due]
    yield ControllerStability(ctrl.name, ctrl.structure, m, None,
                              None if other is _LATER else other, actuator_gain, None, None,
                              paper, used, reason, None, None, nonlinear, [],
                              time.perf_counter() - t0, ll, pending)
    if other is _LATER:
        other = _other(scn, ctrl, other_mode, actuator_gain, at)
    ps = ll.paper_style_margins() if paper_style else None
    ss = None
    if with_ss:
        ss = LinearLoop(scn, ctrl, used, g_ss).margins(at)
    sweep = None
    if simulate_sweep:
        sweep = simulated_delay_margin(scn, ctrl, predicted_s=sweep_prediction(m, ss),
                                       **(sweep_kwargs or {}))
    warns: list[str] = []
    sim = op = None
    undecided = m.closed_loop_stable is None and (other is None
                                                  or other.closed_loop_stable is None)
    if confirm is True or (confirm == "auto" and (nonlinear or undecided)):
        from .headline import upward_gain_margin_db

        dm = m.delay_margin_s if m.closed_loop_stable else None
        sim = simulated_margins(scn, ctrl, predicted_dm_s=dm,
                                predicted_gm_db=upward_gain_margin_db(m)
                                if m.closed_loop_stable else None, **(confirm_kwargs or {}))
        if scn.plant.kind == "nonlinear" and sim.nominal_status == "converged":
            from .confirm import in_scenario

            s_c = in_scenario(scn, ctrl)
            op = operating_point_check(simulate(s_c, ctrl.name, record=True))
            if op is not None and op.warning:
                warns.append(op.warning)
        if sim.nominal_status != "converged" and m.closed_loop_stable:
            warns.append(f"the linear model calls the closed loop stable, but the simulated "
                         f"nominal run is {sim.nominal_status}")
    elif nonlinear and confirm is False:
        warns.append("the loop holds " + ", ".join(nonlinear) + "; its linear margins were "
                     "not confirmed by simulation (confirm=False)")
    yield ControllerStability(ctrl.name, ctrl.structure, m, ps, other, actuator_gain, ss,
                              sweep, paper, used, reason, sim, op, nonlinear, warns,
                              time.perf_counter() - t0, ll)


def sweep_prediction(margins: Margins, small_signal: Margins | None = None) -> float | None:
    """The delay margin [s] the simulated sweep of :func:`analyse` is compared with: that of
    ``margins`` (the chosen model), or where that loop is unstable the small-signal one;
    ``None`` when neither is a finite margin of a stable loop."""
    for ref in (margins, small_signal):
        if ref is not None and ref.closed_loop_stable and math.isfinite(ref.delay_margin_s):
            return ref.delay_margin_s
    return None


def with_sweep(scn: Scenario, ctrl: Controller, a: ControllerStability,
               **sweep_kwargs) -> ControllerStability:
    """``a``, an :func:`analyse` of ``ctrl`` on ``scn`` without ``simulate_sweep``, with
    the simulated sweep added (``sweep_kwargs`` as there): what ``analyse(...,
    simulate_sweep=True)`` returns, for a caller that runs every linear analysis first and
    the simulations after them."""
    sweep = simulated_delay_margin(scn, ctrl, predicted_s=sweep_prediction(a.margins,
                                                                          a.small_signal),
                                   **sweep_kwargs)
    return dataclasses.replace(a, sweep=sweep)


def _other(scn: Scenario, ctrl: Controller, mode: str, gain: float, at: str
           ) -> Margins | None:
    """Margins in time base ``mode``, ``None`` where that model has none (a loop that does
    not cross 0 dB there, a model not defined for it)."""
    from .linmodel import LinearizationError
    from .nyquist import MarginError

    try:
        return LinearLoop(scn, ctrl, mode, gain).margins(at)
    except (LinearizationError, MarginError, ValueError):
        return None
