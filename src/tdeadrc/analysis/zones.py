"""Linear zones: whether a recorded run stayed where the linear model of its blocks is exact.

:func:`linear_zone_report` looks at fal (``|z1 − y_m| ≤ δ``), fhan (NLSEF and TD:
``|x1 + h x2| ≤ r h²`` and ``|x1 + 2h x2| ≤ r h²``) and the actuator limits along a run, so
a linear analysis can say whether it applies (re-exported by
:mod:`tdeadrc.analysis.stability`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..scenario.config import Controller, Scenario
from ..sim.timeresp import Result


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


