"""Section 4.7 done right: margins, their check by simulation, paper-style numbers, figures.

* :func:`analyse` — margins of the linearised loop (:class:`tdeadrc.analysis.freqresp.LinearLoop`)
  next to the "paper-style" numbers and the paper's own.
* :func:`convergence` — does a simulated run settle?  The run status of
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
* :func:`linear_zone_report` — whether a recorded run stayed inside the linear zones of fal
  (``|z1 − y_m| ≤ δ``) and fhan (NLSEF and TD: ``|x1 + h x2| ≤ r h²`` and
  ``|x1 + 2h x2| ≤ r h²``), so the linear analysis applies.
* the "Section 4.7" part of ``tdeadrc reproduce`` is in :mod:`tdeadrc.paper.section47`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..scenario.config import Controller, Scenario
from ..sim import status as st
from ..sim.build import time_grid, tracks_error
from ..sim.timeresp import Result, simulate
from .freqresp import LinearLoop, hysteresis_small_signal_gain
from .margins import Margins

SUMMARY_KEYS = ("gain_margin_db", "phase_crossover_rad_s", "phase_margin_deg",
                "gain_crossover_rad_s", "delay_margin_s")


# ---- convergence of a simulated run -------------------------------------------------------
@dataclass
class Convergence:
    """Verdict on the late behaviour of one simulated run.

    Attributes
    ----------
    converging : bool
        The status is converged: the envelope decays (or is at round-off level), the
        output no longer swings by much, and the run did not diverge.
    growth_rate : float or None
        Envelope growth rate ``σ`` of ``|dy/dt|`` over the last windows [1/s].
    late_amplitude : float or None
        ``max |dy/dt|`` in the last window [1/s].
    diverged : bool
        The status is diverged: the simulator stopped the run at its divergence bound, or
        the envelope grows faster than ``growth_rate``.
    reason : str
    status : str
        ``"converged"``, ``"oscillating"`` or ``"diverged"``.
    diverged_at : float or None
        Time of divergence [s] (see :attr:`tdeadrc.sim.timeresp.Result.diverged_at`).
    """

    converging: bool
    growth_rate: float | None
    late_amplitude: float | None
    diverged: bool
    reason: str
    status: str
    diverged_at: float | None = None


def convergence(result: Result, tail_fraction: float | None = None,
                sigma_tol: float | None = None, floor: float | None = None, *,
                growth_rate: float | None = None, swing: float | None = None,
                band: float | None = None) -> Convergence:
    """Classify a run from its last ``tail_fraction`` of time (:mod:`tdeadrc.sim.status`).

    With every threshold left at ``None`` (the scenario's ``[status]`` table), the verdict
    is the run's own :attr:`~tdeadrc.sim.timeresp.Result.status`.

    Parameters
    ----------
    result : Result
        A run of :func:`tdeadrc.simulate`.
    tail_fraction : float, optional
        Part of the run (at its end) split into two equal windows, ``0 < f < 1``.
    sigma_tol : float, optional
        Smallest decay rate [1/s] that counts as converging; slower decay is treated as a
        sustained oscillation (``status.decay_rate``).
    floor : float, optional
        ``max |dy/dt|`` [1/s, relative to the reference amplitude] below which the output
        is at rest whatever the rate (``status.rest_level``).
    growth_rate : float, optional
        Envelope growth rate [1/s] above which the run is diverged.
    swing : float, optional
        Largest ``max y − min y`` over the last window, relative to the reference
        amplitude, of a decaying run that counts as converging (``math.inf``: the trend
        alone decides).
    band : float, optional
        A run swinging by at most this (relative to the reference amplitude) over the last
        window has settled whatever its trend (``0``: the trend alone decides).

    Notes
    -----
    The envelope is that of ``|dy/dt|`` (first difference of the output): it measures the
    oscillation about whatever equilibrium the loop reaches.
    """
    d = result.scenario.status
    f = d.tail_fraction if tail_fraction is None else tail_fraction
    if not 0.0 < f < 1.0:
        raise ValueError(f"tail_fraction = {tail_fraction!r}: must be in (0, 1)")
    decay = d.decay_rate if sigma_tol is None else sigma_tol
    rest = d.rest_level if floor is None else floor
    grow = d.growth_rate if growth_rate is None else growth_rate
    sw = d.swing if swing is None else swing
    bd = d.band if band is None else band
    scn = result.scenario
    scale = scn.reference_scale()
    dt = scn.simulation.dt
    n_total = time_grid(scn).shape[0]
    y = np.ascontiguousarray(result.y, dtype=float)
    if tracks_error(scn):   # the reference moves in the judged tail: judge y - r
        y = y - scn.reference.samples(result.t)[0]
    code, k_div, sigma, a2, swing_v = st.classify(y, y.shape[0], n_total, dt, scale, f, decay,
                                                  grow, sw, bd, rest)
    div_at = k_div * dt if code == st.DIVERGED else None
    reason = st.describe(code, sigma, a2, swing_v, scale, div_at, grow, decay, sw, rest)
    return Convergence(code == st.CONVERGED, None if math.isnan(sigma) else float(sigma),
                       None if math.isnan(a2) else float(a2), code == st.DIVERGED, reason,
                       st.STATUS_NAMES[code], div_at)


def with_extra_delay(scn: Scenario, extra_s: float, t_final: float | None = None
                     ) -> Scenario:
    """Copy of ``scn`` with the plant output delay lengthened by ``extra_s`` [s].

    Every later output delay of ``plant.delay_schedule`` is lengthened by the same amount
    (a change given as a multiple of the base delay becomes the absolute value it had plus
    ``extra_s``), so the extra delay holds over the whole run.  Delays are rounded to whole
    samples (``simulation.delay_rounding = "round"``).
    """
    sim = scn.simulation.model_copy(update={"delay_rounding": "round",
                                            **({"t_final": t_final} if t_final else {})})
    base = scn.plant.output_delay
    sched = []
    for ch in scn.plant.delay_schedule:
        if ch.output_delay is not None:
            ch = ch.model_copy(update={"output_delay": ch.output_delay + extra_s})
        elif ch.output_delay_scale is not None:
            ch = ch.model_copy(update={"output_delay": ch.output_delay_scale * base + extra_s,
                                       "output_delay_scale": None})
        sched.append(ch)
    plant = scn.plant.model_copy(update={"output_delay": base + extra_s,
                                         "delay_schedule": sched})
    return scn.model_copy(update={"plant": plant, "simulation": sim})


@dataclass
class DelaySweep:
    """Smallest extra plant delay at which the simulated loop stops converging.

    Attributes
    ----------
    controller : str
    simulated_s : float or None
        First extra delay (whole samples) at which the run does not converge [s]; ``None``
        if every delay up to ``searched_to_s`` converged.
    last_converging_s : float or None
        Largest extra delay found converging (``simulated_s − resolution``) [s].
    resolution_s : float
        Bisection resolution [s] (a multiple of ``dt``).
    searched_to_s : float
    predicted_s : float or None
        Delay margin of the linear model it is compared with [s].
    nominal : Convergence
        Verdict at zero extra delay.
    at_threshold : Convergence or None
        Verdict of the first non-converging run.
    runs : int
        Simulations of the search (the recorded run behind :attr:`zones` not counted).
    zones : LinearZones or None
        Linear-zone report of the last converging run (:attr:`zones`).
    """

    controller: str
    simulated_s: float | None
    last_converging_s: float | None
    resolution_s: float
    searched_to_s: float
    predicted_s: float | None
    nominal: Convergence
    at_threshold: Convergence | None
    runs: int
    # the report, or the function that records the run and makes it (on first use)
    _zones: "LinearZones | Callable[[], LinearZones] | None" = field(default=None,
                                                                     repr=False)

    @property
    def zones(self) -> "LinearZones | None":
        """Linear-zone report of the last converging run, ``None`` without one.

        The run is simulated again, recording every channel, when this is first read:
        the report costs a run and the TD's trajectory, which a search alone does not need.
        """
        if callable(self._zones):
            self._zones = self._zones()
        return self._zones

    @property
    def relative_difference(self) -> float | None:
        """``(simulated − predicted) / predicted``."""
        if self.simulated_s is None or not self.predicted_s:
            return None
        return (self.simulated_s - self.predicted_s) / self.predicted_s

    def agrees(self, rel_tol: float = 0.05) -> bool | None:
        """Simulated and predicted margins within ``rel_tol`` (plus the resolution)."""
        if self.simulated_s is None or self.predicted_s is None:
            return None
        return abs(self.simulated_s - self.predicted_s) <= (rel_tol * self.predicted_s
                                                           + self.resolution_s)


def simulated_delay_margin(scn: Scenario, controller: str | Controller, *,
                           predicted_s: float | None = None, t_final: float = 40.0,
                           resolution_s: float | None = None, max_extra_s: float = 3.0,
                           sigma_tol: float = 1e-3, zones: bool = True,
                           scan_steps: int = 8) -> DelaySweep:
    """Smallest extra plant output delay at which the simulated loop stops converging.

    The extra delay is raised from 0 in coarse steps (``predicted_s / scan_steps``, or
    10 ms without a prediction), and from 80 % of the prediction on in steps of 1 % of it,
    until a run does not converge (:func:`convergence` on the trend of its envelope, with
    the swing and band tests off); that interval is then bisected
    down to ``resolution_s``.  Every delay is a whole number of
    samples.

    Parameters
    ----------
    scn : Scenario
        Scenario as configured (its nonlinearities, hysteresis included, are simulated).
    controller : str or Controller
    predicted_s : float, optional
        Linear delay margin [s]: it seeds the bracket and is stored for comparison.
    t_final : float
        Length of each run [s]; the verdict uses its second half (:func:`convergence`).
    resolution_s : float, optional
        Bisection resolution [s], rounded to a multiple of ``dt`` (default one sample).
    max_extra_s : float
        Largest extra delay tried [s].
    sigma_tol : float
        See :func:`convergence`.
    zones : bool
        Attach the :func:`linear_zone_report` of the last converging run (that run is
        recorded when :attr:`DelaySweep.zones` is first read).
    scan_steps : int
        Coarse steps up to the predicted margin.

    Returns
    -------
    DelaySweep
    """
    ctrl = controller if isinstance(controller, Controller) else scn.controller(controller)
    dt = scn.simulation.dt
    step = max(1, int(round((resolution_s or dt) / dt)))
    runs = 0

    def verdict(n: int, record: bool = False) -> tuple[Convergence, Result]:
        nonlocal runs
        runs += 1
        res = simulate(with_extra_delay(scn, n * dt, t_final), ctrl, record=record)
        # the trend alone: a small but growing (or undamped) oscillation just beyond the
        # margin must count as lost, however small it still is at the end of the run
        return convergence(res, sigma_tol=sigma_tol, swing=math.inf, band=0.0), res

    nominal, _ = verdict(0)
    n_max = int(round(max_extra_s / dt))
    if not nominal.converging:
        return DelaySweep(ctrl.name, 0.0, None, step * dt, 0.0, predicted_s, nominal,
                          nominal, runs)
    # forward scan, then bisection inside the first failing interval: stability need not be
    # monotone in the delay (it can come back at larger delays), and the *smallest* delay
    # that breaks convergence is wanted
    if predicted_s and predicted_s > 0:
        coarse = max(step, int(round(predicted_s / scan_steps / dt)))
    else:
        coarse = max(step, int(round(0.01 / dt)))
    coarse = step * max(1, int(round(coarse / step)))
    # near the prediction the scan steps finely (1 % of it): beyond the first loss of
    # stability, large nonlinear oscillations can decay again, and a coarse step could
    # land there and miss the first loss
    fine = step * max(1, int(round(predicted_s / 100.0 / dt / step))) if predicted_s else coarse
    fine_from = int(0.8 * predicted_s / dt) if predicted_s else n_max + 1
    lo, hi, hit = 0, None, None
    n = coarse
    while n <= n_max:
        v, _ = verdict(n)
        if not v.converging:
            hi, hit = n, v
            break
        lo = n
        n += fine if n >= fine_from else coarse
    if hi is None:
        return DelaySweep(ctrl.name, None, lo * dt, step * dt, lo * dt, predicted_s,
                          nominal, None, runs)
    while hi - lo > step:
        mid = lo + step * max(1, ((hi - lo) // step) // 2)
        v, _ = verdict(mid)
        if v.converging:
            lo = mid
        else:
            hi, hit = mid, v
    zr = None
    if zones:
        def zr() -> LinearZones:
            return linear_zone_report(verdict(lo, record=True)[1])
    return DelaySweep(ctrl.name, hi * dt, lo * dt, step * dt, hi * dt, predicted_s, nominal,
                      hit, runs, zr)


# ---- linear zones -------------------------------------------------------------------------
@dataclass
class Zone:
    """Time spent inside one linear zone during a run."""

    name: str
    fraction_inside: float
    max_excursion: float      # largest |argument| / zone width (1 = on the edge)
    last_exit_s: float | None  # after this instant the run stays inside (None: never left)
    inside_at_end: bool


@dataclass
class LinearZones:
    """Linear-zone occupancy of a recorded run (see :func:`linear_zone_report`)."""

    zones: list[Zone]
    nonlinear_blocks: list[str] = field(default_factory=list)
    window_s: tuple[float, float] = (0.0, 0.0)

    @property
    def inside_at_end(self) -> bool:
        """Every zone respected over the final window and no other nonlinearity active."""
        return all(z.inside_at_end for z in self.zones) and not self.nonlinear_blocks

    def describe(self) -> str:
        parts = []
        for z in self.zones:
            if z.last_exit_s is None:
                parts.append(f"{z.name}: always inside")
            else:
                parts.append(f"{z.name}: inside {100 * z.fraction_inside:.1f} % of the time, "
                             f"peak {z.max_excursion:.3g}x the zone, last left at "
                             f"{z.last_exit_s:.3g} s")
        parts += [f"{b}: active (not in the linear model)" for b in self.nonlinear_blocks]
        return "; ".join(parts)


def _zone(name: str, ratio: np.ndarray, t: np.ndarray, t_end0: float) -> Zone:
    out = ratio > 1.0 + 1e-12
    last = float(t[np.flatnonzero(out)[-1]]) if out.any() else None
    return Zone(name, float(1.0 - out.mean()), float(ratio.max()) if ratio.size else 0.0,
                last, not out[t >= t_end0].any())


def _td_trajectory(scn: Scenario, ctrl: Controller, t: np.ndarray) -> tuple[np.ndarray,
                                                                              np.ndarray]:
    """``(v1, v2)`` of the tracking differentiator, recomputed with the loop's own step.

    The TD is driven by the reference alone (no feedback), so its trajectory follows from
    the reference samples; :func:`tdeadrc.blocks.td.td_accel` is the function the loop calls.
    """
    from ..blocks.td import HAN, td_accel

    ref, dref, _ = scn.reference.samples(t)
    if scn.reference.derivatives == "profile":
        return ref, dref
    if ctrl.td.kind != "han":
        return ref, np.zeros_like(ref)
    dt = scn.simulation.dt
    v1 = np.zeros_like(t)
    v2 = np.zeros_like(t)
    a, b = 0.0, 0.0
    r0, h0 = ctrl.td.r0, ctrl.td.h0
    for k in range(t.size):
        v1[k], v2[k] = a, b
        f = td_accel(HAN, a, b, ref[k], r0, h0)
        a, b = a + dt * b, b + dt * f
    return v1, v2


def _fhan_ratio(x1: np.ndarray, x2: np.ndarray, r: float, h: float) -> np.ndarray:
    d = r * h * h
    return np.maximum(np.abs(x1 + h * x2), np.abs(x1 + 2.0 * h * x2)) / d


def linear_zone_report(result: Result, final_window_s: float | None = None) -> LinearZones:
    """Whether a recorded run stayed inside the zones where the linear model is exact.

    Parameters
    ----------
    result : Result
        Run of :func:`tdeadrc.simulate` with ``record=True``.
    final_window_s : float, optional
        Length of the final window that decides :attr:`LinearZones.inside_at_end` [s]
        (default: the last quarter of the run).

    Notes
    -----
    fal (ESO, nonlinear kind): ``|z1 − y_m| ≤ δ`` with ``y_m = ŷ`` for PESO controllers.
    fhan: NLSEF ``(x1, x2, r, h) = (v1 − z1, c (v2 − z2), r, h1)``, TD
    ``(v1 − v, v2, r0, h0)``; linear while ``|x1 + h x2| ≤ r h²`` and ``|x1 + 2h x2| ≤ r h²``
    (SPEC §3), where ``fhan = −(x1 + 2h x2)/h²``.  Saturation: ``u`` inside its limits.
    Hysteresis and the Eq. 26 disturbance are reported as active nonlinear blocks.
    """
    sig = result.signals
    if "z1" not in sig:
        raise ValueError("linear_zone_report: the run was not recorded (use record=True)")
    scn, ctrl, t = result.scenario, result.controller, result.t
    t_end0 = t[-1] - (final_window_s if final_window_s else 0.25 * t[-1])
    zones = []
    adrc = not ctrl.is_pid   # a PID has no fal/fhan zones; only its limits
    if adrc and ctrl.eso.kind == "nonlinear":
        ym = sig["y_hat"] if ctrl.uses_predictor else sig["y"]
        zones.append(_zone("fal (ESO)", np.abs(sig["z1"] - ym) / ctrl.eso.delta, t, t_end0))
    v1, v2 = _td_trajectory(scn, ctrl, t)
    if adrc and ctrl.nlsef.kind == "fhan":
        n = ctrl.nlsef
        zones.append(_zone("fhan (NLSEF)", _fhan_ratio(v1 - sig["z1"], n.c * (v2 - sig["z2"]),
                                                       n.r, n.h1), t, t_end0))
    if adrc and ctrl.td.kind == "han":
        ref = scn.reference.samples(t)[0]
        zones.append(_zone("fhan (TD)", _fhan_ratio(v1 - ref, v2, ctrl.td.r0, ctrl.td.h0),
                           t, t_end0))
    if ctrl.saturation.enabled:
        s = ctrl.saturation
        half = 0.5 * (s.u_max - s.u_min)
        zones.append(_zone("saturation", np.abs(sig["u"] - 0.5 * (s.u_max + s.u_min)) / half,
                           t, t_end0))
    other = []
    if scn.hysteresis.enabled:
        other.append(f"hysteresis ({scn.hysteresis.placement})")
    if scn.disturbance.eq26.enabled:
        other.append("Eq. 26 disturbance")
    return LinearZones(zones, other, (float(t_end0), float(t[-1])))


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
    paper_style : Margins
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
    """

    controller: str
    structure: str
    margins: Margins
    paper_style: Margins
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
               "paper_style": {k: self.paper_style.to_dict()[k] for k in SUMMARY_KEYS},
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
        return out


#: ``confirm`` values of :func:`analyse`
CONFIRM = ("auto", True, False)


def analyse(scn: Scenario, controller: str | Controller, *, mode: str = "auto",
            actuator_gain: float = 1.0, at: str = "input", discrete_check: bool = True,
            small_signal: bool = True, simulate_sweep: bool = False,
            sweep_kwargs: dict | None = None,
            paper: dict[str, float] | None = None, confirm: bool | str = "auto",
            confirm_kwargs: dict | None = None) -> ControllerStability:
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
    confirm_kwargs : dict, optional
        Passed to :func:`tdeadrc.analysis.confirm.simulated_margins`.
    """
    import time

    from .confirm import nonlinear_elements, operating_point_check, simulated_margins
    from .linmodel import AUTO
    from .modelchoice import choose_model, sampled_elements

    t0 = time.perf_counter()
    if confirm not in CONFIRM:
        raise ValueError(f"confirm = {confirm!r}: must be 'auto', True or False")
    ctrl = controller if isinstance(controller, Controller) else scn.controller(controller)
    if mode == AUTO:
        if sampled_elements(scn, ctrl):
            choice = choose_model(scn, ctrl)
            ll = LinearLoop(scn, ctrl, choice.mode, actuator_gain)
            m = ll.margins(at)
            other = _other(scn, ctrl, "continuous", actuator_gain, at) if discrete_check \
                else None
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
        other = None
        if discrete_check:
            other = _other(scn, ctrl, "discrete" if used == "continuous" else "continuous",
                           actuator_gain, at)
    ps = ll.paper_style_margins()
    ss = None
    g_ss = hysteresis_small_signal_gain(scn)
    if small_signal and scn.hysteresis.enabled and g_ss != actuator_gain:
        ss = LinearLoop(scn, ctrl, used, g_ss).margins(at)
    sweep = None
    if simulate_sweep:
        pred = None
        for ref in (m, ss):
            if (ref is not None and ref.closed_loop_stable
                    and math.isfinite(ref.delay_margin_s)):
                pred = ref.delay_margin_s
                break
        sweep = simulated_delay_margin(scn, ctrl, predicted_s=pred, **(sweep_kwargs or {}))
    nonlinear = nonlinear_elements(scn, ctrl)
    warns: list[str] = []
    sim = op = None
    if confirm is True or (confirm == "auto" and nonlinear):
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
    return ControllerStability(ctrl.name, ctrl.structure, m, ps, other, actuator_gain, ss,
                               sweep, paper, used, reason, sim, op, nonlinear, warns,
                               time.perf_counter() - t0, ll)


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
