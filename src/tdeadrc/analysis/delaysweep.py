"""Convergence of a simulated run and the trend-based sweep of the simulated delay margin.

:func:`convergence` classifies a run with the thresholds of :mod:`tdeadrc.sim.status`
exposed; :func:`with_extra_delay` lengthens a scenario's plant output delay;
:func:`simulated_delay_margin` is the forward scan and bisection of Section 4.7.  All are
re-exported by :mod:`tdeadrc.analysis.stability` (see there for the full description).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..scenario.config import Controller, Scenario
from ..sim import status as st
from ..sim.build import time_grid, tracks_error
from ..sim.timeresp import Result, simulate
from .zones import LinearZones, linear_zone_report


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


