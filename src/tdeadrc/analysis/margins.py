"""Stability margins of a SISO loop from its frequency response, exact delays allowed.

:func:`allmargin` returns what MATLAB's ``allmargin`` returns for a loop transfer ``L``
(negative feedback, closed loop ``1/(1 + L)``), computed from a *callable* frequency
response, so a loop containing exact transport delays ``e^{-jωτ}`` is handled without any
rational approximation:

* every **gain crossover** ``ω_c`` (``|L(jω_c)| = 1``) with its phase margin
  ``PM = (∠L(jω_c) mod 360°) − 180°`` and its delay margin
  ``DM = ((PM mod 360°)·π/180) / ω_c`` [s], the smallest extra loop delay that moves
  that crossover onto −1 (a *margin* only when the closed loop is stable: the summary
  :attr:`Margins.delay_margin_s` is ``None`` for a closed loop found unstable);
* every **phase crossover** ``ω_p`` (``L(jω_p)`` real and negative) with its gain margin
  ``GM = −20 log10 |L(jω_p)|`` [dB], whatever ``|L(jω_p)|``;
* the stability margin ``min |1 + L|`` and its frequency, each local minimum on the grid
  refined by bounded scalar minimisation;
* the **Nyquist count**: the number ``N`` of clockwise encirclements of −1, from the
  winding of ``1 + L`` along the Nyquist contour, and the closed-loop verdict from the
  Nyquist criterion ``Z = P + N`` (``P`` open-loop poles in the right half plane, or outside
  the unit circle for a sampled loop; ``Z`` closed-loop poles there).

The frequency grid is logarithmic and refined adaptively (midpoints are inserted until
``∠(1 + L)``, ``∠L`` and ``log|L|`` change by less than a set step between neighbours),
so crossings and windings are not missed however fast the delay turns the phase; every
crossover is then located to machine precision by bisection on the callable.

Given the loop's pure delay ``τ`` (``delay``; :meth:`tdeadrc.analysis.freqresp.LinearLoop.
margins` passes the plant's), the grid does not follow the phase turn ``ωτ`` where
``|L| < 0.5`` and ``L e^{jωτ}`` varies slowly (:func:`~tdeadrc.analysis.nyquist.
refine_lazy`): there ``1 + L`` stays in the right half plane and no gain crossover lies,
and the crossings of the negative real axis are bracketed from the delay's known rate and
located by Brent's method.  Everywhere else the grid is the full refinement's, point for
point, and it is refined in full where a reported number needs it, so the gain and delay
margins, the stability margin and the summary gain margin are those of the full
computation bit for bit; the other phase crossovers agree with it to a few units in the
last place.  For a typical delayed loop this evaluates the loop at a fifth of the
frequencies.

Conventions next to python-control's ``stability_margins``: it computes the phase margin
with the same expression, ``(∠L(jω_c) mod 360°) − 180°`` at each gain crossover, so both
give the same value, in ``[−180°, 180°)`` (``−180°`` when ``L(jω_c) = +1``); its summary
``pm`` is the crossover's margin smallest in magnitude, as :attr:`Margins.phase_margin_deg`,
and its ``gm`` the gain margin whose ``|log|`` is smallest, as :attr:`Margins.gain_margin_db`
(which is in dB, python-control's is a ratio).  python-control has no delay margin; the one
here takes ``PM mod 360°`` (a negative ``PM`` becomes ``PM + 360°``), the phase an extra
delay must add to bring that crossover onto −1, and is reported for a stable closed loop
only, where it is the size of the smallest destabilising extra delay.

A ``control.FrequencyResponseData`` loop is analysed on its own frequency range, with the
interpolating spline python-control uses for it; it carries no poles, so the Nyquist verdict
needs ``open_loop_unstable_poles`` and is ``None`` (with the reason in
:attr:`Margins.verdict_reason`) without it.

The Nyquist contour runs up the imaginary axis (continuous time) or counter-clockwise
along the unit circle from ``z = 1`` to ``z = −1`` (sampled loops, ``dt`` given); conjugate
symmetry supplies the other half.  Poles of ``L`` at ``s = 0`` (``z = 1``) of order ``k``
are passed by a small indentation into the unstable region's complement, which adds
``−kπ`` to the winding of ``1 + L``: they are not counted in ``P``.  The part of the
contour beyond ``omega_max`` is not evaluated; the count is right when ``|L| < 1/√2``
there (then the missing arc changes ``∠(1 + L)`` by less than a quarter turn) and
:attr:`Margins.reliable` says whether a sparse look beyond ``omega_max`` confirmed it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .crossings import (complete_lazy, crossover_margins, exact_phase_crossovers,
                        phase_brackets, stability_margin_search)
from .nyquist import (BOUNDARY_TOL, MarginError, _initial_grid, boundary_classes,
                      loaded_control, lti_pole_counts, nyquist_winding, refine_grid,
                      refine_lazy, response_function, winding_turns)
from .searches import _brentq_search, _drive, _replay_search

__all__ = ["BOUNDARY_TOL", "MarginError", "Margins", "allmargin", "boundary_classes",
           "lti_pole_counts", "refine_grid", "winding_turns"]

_TAIL_LIMIT = 1.0 / math.sqrt(2.0)

#: with a pole at ``s = 0`` the contour starts where ``|L|`` is at least this large: the
#: indentation adds exactly ``−kπ`` to ``∠(1 + L)`` only where ``1 + L ≈ L``
_INDENT_GAIN = 1e3


@dataclass
class Margins:
    """All stability margins of one loop (see the module docstring for definitions).

    Attributes
    ----------
    gain_crossovers : ndarray
        Every ``ω`` with ``|L(jω)| = 1`` in the analysed range [rad/s], ascending.
    phase_margins_deg : ndarray
        Phase margin at each gain crossover [deg], in ``[−180, 180)`` (python-control's
        convention too, see the module docstring).
    delay_margins_s : ndarray
        At each gain crossover, the extra loop delay that moves it onto −1 [s]; a delay
        *margin* only when the closed loop is stable (:attr:`delay_margin_s`).
    phase_crossovers : ndarray
        Every ``ω`` (``0`` included when ``L(0) < 0``) where ``L(jω)`` is real and negative
        [rad/s], ascending, however small ``|L|`` is there.
    gain_margins_db : ndarray
        Gain margin at each phase crossover [dB] (``+inf`` where ``|L| = 0``).
    stability_margin : float
        ``min |1 + L(jω)|`` over the analysed range (every local minimum of the grid refined
        by bounded scalar minimisation), and ``stability_margin_rad_s`` [rad/s] where.
    nyquist_encirclements : int
        Clockwise encirclements of −1 by the Nyquist curve (negative: counter-clockwise).
    open_loop_unstable_poles : int or None
        ``P``: poles of ``L`` in the open right half plane (outside the unit circle);
        ``None`` when unknown (frequency data given without it).
    poles_at_origin : int
        Poles of ``L`` at ``s = 0`` (``z = 1``), passed by indentation.
    closed_loop_unstable_poles : int or None
        ``Z = P + N`` (``None`` when ``P`` is unknown).
    winding_residual : float
        Distance of the computed winding (in turns) from the nearest integer; large values
        mean the grid or the range was not enough.
    tail_gain : float
        Largest ``|L|`` seen beyond ``omega_max`` (sparse look); see :attr:`reliable`.
    omega_range : tuple of float
        Analysed range [rad/s].
    dt : float or None
        Sample time of a sampled loop [s], else ``None``.
    n_points : int
        Frequency points evaluated after refinement.
    """

    gain_crossovers: np.ndarray
    phase_margins_deg: np.ndarray
    delay_margins_s: np.ndarray
    phase_crossovers: np.ndarray
    gain_margins_db: np.ndarray
    stability_margin: float
    stability_margin_rad_s: float
    nyquist_encirclements: int
    open_loop_unstable_poles: int | None
    poles_at_origin: int
    closed_loop_unstable_poles: int | None
    winding_residual: float
    tail_gain: float
    omega_range: tuple[float, float]
    dt: float | None = None
    n_points: int = 0
    notes: list[str] = field(default_factory=list)

    # ---- summaries (python-control ``stability_margins`` conventions) -------------------
    @property
    def reliable(self) -> bool:
        """The Nyquist count can be trusted: integer winding and a small gain beyond range."""
        return self.winding_residual < 0.05 and self.tail_gain < _TAIL_LIMIT

    @property
    def closed_loop_stable(self) -> bool | None:
        """``Z == 0`` by the Nyquist criterion; ``None`` (see :attr:`verdict_reason`) when
        the count is not reliable or ``P`` is unknown."""
        if not self.reliable or self.closed_loop_unstable_poles is None:
            return None
        return self.closed_loop_unstable_poles == 0

    @property
    def verdict_reason(self) -> str | None:
        """Why :attr:`closed_loop_stable` is ``None`` (``None`` when there is a verdict)."""
        why = []
        if self.open_loop_unstable_poles is None:
            why.append("the number P of open-loop unstable poles is unknown (frequency "
                       "data carry no poles): pass open_loop_unstable_poles")
        if self.winding_residual >= 0.05:
            why.append(f"the winding is {self.winding_residual:.3f} turns away from an "
                       "integer")
        if self.tail_gain >= _TAIL_LIMIT:
            why.append(f"|L| reaches {self.tail_gain:.3g} beyond the analysed range")
        return "; ".join(why) if why else None

    def _gm_index(self) -> int | None:
        finite = np.isfinite(self.gain_margins_db)
        if not finite.any():
            return None
        idx = np.flatnonzero(finite)
        return int(idx[np.argmin(np.abs(self.gain_margins_db[idx]))])

    @property
    def gain_margin_db(self) -> float:
        """The gain margin closest to 0 dB [dB]; ``inf`` without a phase crossover."""
        i = self._gm_index()
        return math.inf if i is None else float(self.gain_margins_db[i])

    @property
    def phase_crossover_rad_s(self) -> float | None:
        """Frequency of :attr:`gain_margin_db` [rad/s]."""
        i = self._gm_index()
        return None if i is None else float(self.phase_crossovers[i])

    @property
    def phase_margin_deg(self) -> float:
        """The phase margin smallest in magnitude [deg]; ``inf`` without a gain crossover."""
        if self.phase_margins_deg.size == 0:
            return math.inf
        return float(self.phase_margins_deg[np.argmin(np.abs(self.phase_margins_deg))])

    @property
    def gain_crossover_rad_s(self) -> float | None:
        """Frequency of :attr:`phase_margin_deg` [rad/s]."""
        if self.phase_margins_deg.size == 0:
            return None
        return float(self.gain_crossovers[np.argmin(np.abs(self.phase_margins_deg))])

    @property
    def delay_margin_s(self) -> float | None:
        """Smallest destabilising extra loop delay, ``min_i (PM_i mod 360°)/ω_i`` [s].

        ``inf`` without a gain crossover; ``None`` when the closed loop is unstable (it has
        no delay margin: the per-crossover delays :attr:`delay_margins_s` then only say
        where the Nyquist curve would pass through −1).  With no verdict
        (:attr:`closed_loop_stable` ``None``) the number is given, valid if the closed
        loop is in fact stable.
        """
        if self.closed_loop_stable is False:
            return None
        if self.delay_margins_s.size == 0:
            return math.inf
        return float(self.delay_margins_s.min())

    @property
    def delay_margin_rad_s(self) -> float | None:
        """Gain crossover that sets :attr:`delay_margin_s` [rad/s] (``None`` without one)."""
        if self.delay_margins_s.size == 0 or self.closed_loop_stable is False:
            return None
        return float(self.gain_crossovers[np.argmin(self.delay_margins_s)])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary and full lists; non-finite numbers become ``None``."""
        return {
            "gain_margin_db": _num(self.gain_margin_db),
            "phase_crossover_rad_s": _num(self.phase_crossover_rad_s),
            "phase_margin_deg": _num(self.phase_margin_deg),
            "gain_crossover_rad_s": _num(self.gain_crossover_rad_s),
            "delay_margin_s": _num(self.delay_margin_s),
            "delay_margin_crossover_rad_s": _num(self.delay_margin_rad_s),
            "stability_margin": _num(self.stability_margin),
            "stability_margin_rad_s": _num(self.stability_margin_rad_s),
            "nyquist_encirclements": int(self.nyquist_encirclements),
            "open_loop_unstable_poles": _int(self.open_loop_unstable_poles),
            "poles_at_origin": int(self.poles_at_origin),
            "closed_loop_unstable_poles": _int(self.closed_loop_unstable_poles),
            "closed_loop_stable": self.closed_loop_stable,
            "verdict_reason": self.verdict_reason,
            "nyquist_reliable": bool(self.reliable),
            "all_gain_crossovers_rad_s": [_num(v) for v in self.gain_crossovers],
            "all_phase_margins_deg": [_num(v) for v in self.phase_margins_deg],
            # an unstable closed loop has no delay margin at any crossover
            "all_delay_margins_s": [None if self.closed_loop_stable is False else _num(v)
                                    for v in self.delay_margins_s],
            "all_phase_crossovers_rad_s": [_num(v) for v in self.phase_crossovers],
            "all_gain_margins_db": [_num(v) for v in self.gain_margins_db],
            "omega_range_rad_s": [_num(v) for v in self.omega_range],
            "sample_time_s": self.dt,
            "notes": list(self.notes),
        }


def _num(v: float | None) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _int(v: int | None) -> int | None:
    return None if v is None else int(v)


def allmargin(loop: Any, *, omega_min: float | None = None, omega_max: float | None = None,
              dt: float | None = None, open_loop_unstable_poles: int | None = None,
              poles_at_origin: int | None = None, points_per_decade: int = 60,
              max_phase_step: float = 0.15, tail_check: bool = True,
              delay: float | None = None) -> Margins:
    """Every gain and phase crossover, the delay margin and the Nyquist verdict of ``loop``.

    Parameters
    ----------
    loop : callable or control.LTI or control.FrequencyResponseData
        Loop transfer ``L`` (negative feedback): a vectorised ``ω [rad/s] -> L(jω)``
        (``L(e^{jω dt})`` for a sampled loop), or a python-control system.  Frequency data
        are interpolated as python-control does (see :func:`response_function`).
    omega_min, omega_max : float, optional
        Analysed range [rad/s].  Defaults: ``1e-6`` and ``1e5`` for a callable (``π/dt``
        for a sampled loop, always its upper end); for an LTI system two decades beyond its
        poles and zeros; for frequency data their own range, which a given range must not
        leave.  With a pole at the origin the default lower end is lowered (by decades, at
        most twelve) until ``|L| ≥ 10³`` there, as the indentation needs.  Crossings outside
        the range are not reported.
    dt : float, optional
        Sample time [s] when ``loop`` is a callable describing a sampled loop.
    open_loop_unstable_poles : int, optional
        ``P``, the poles of ``L`` in the open right half plane (outside the unit circle);
        computed from the poles of an LTI system, **required** for a callable.  Frequency
        data carry no poles: without ``P`` the margins are computed but the Nyquist verdict
        is ``None`` (:attr:`Margins.verdict_reason` says why).
    poles_at_origin : int, optional
        Order of the pole of ``L`` at ``s = 0`` (``z = 1``); from the poles of an LTI
        system, otherwise 0.
    points_per_decade : int
        Density of the initial logarithmic grid before refinement.
    max_phase_step : float
        Largest phase change [rad] allowed between neighbouring points after refinement.
    tail_check : bool
        Look sparsely beyond ``omega_max`` (continuous time) to bound ``|L|`` there (not
        possible for frequency data, whose last point stands for the tail).
    delay : float, optional
        A pure delay ``τ`` [s] of the loop, ``L(ω) = e^{−jωτ} R(ω)`` (a whole number of
        samples for a sampled loop), for speed only: where ``|L| < 0.5`` and the delay alone
        turns the phase, the grid need not follow that turn (:func:`~tdeadrc.analysis.
        nyquist.refine_lazy`); the phase crossovers there are bracketed from the delay's
        known rate and located by Brent's method to a few units in the last place, and
        every reported number is that of the full refinement (``delay = None``) to about
        ``1e-15`` relative — bit for bit for the gain crossovers, the stability margin and
        the gain margin closest to 0 dB, for which the grid is refined in full where they
        lie.  A wrong ``τ`` costs points, not accuracy.

    Returns
    -------
    Margins

    Raises
    ------
    MarginError
        For an empty or invalid range, or a callable loop without ``P``.
    """
    fun, sdt = response_function(loop, dt)
    control = loaded_control()
    frd = control is not None and isinstance(loop, control.FrequencyResponseData)
    lti = control is not None and isinstance(loop, control.LTI) and not frd
    data_range = None
    if lti:
        P0, k0 = lti_pole_counts(loop)
        P = P0 if open_loop_unstable_poles is None else int(open_loop_unstable_poles)
        k = k0 if poles_at_origin is None else int(poles_at_origin)
        sampled = sdt is not None
        mags = []
        # poles and zeros at the origin (z = 1) set no frequency scale: the same
        # classification as the pole count, or a root at 1 + 1e-13 would pull the range
        # down to 1e-12 rad/s and break the indentation
        for roots in (loop.poles(), loop.zeros()):
            roots = np.asarray(roots, complex)
            _, at, _ = boundary_classes(roots, sampled)
            roots = roots[~at]
            if sampled:
                roots = roots[np.abs(roots) > 0]
                with np.errstate(all="ignore"):
                    roots = np.log(roots) / sdt
            mags.append(np.abs(roots))
        mags = np.concatenate(mags)
        mags = mags[np.isfinite(mags) & (mags > 0)]
        lo_d = (mags.min() / 100.0) if mags.size else 1e-3
        hi_d = (mags.max() * 100.0) if mags.size else 1e3
    elif frd:
        P = None if open_loop_unstable_poles is None else int(open_loop_unstable_poles)
        k = int(poles_at_origin or 0)
        wd = np.asarray(loop.omega, float)
        data_range = (float(wd.min()), float(wd.max()))
        lo_d, hi_d = data_range
    else:
        if open_loop_unstable_poles is None:
            raise MarginError("margins: open_loop_unstable_poles (P) is required for a loop "
                              "given as a function; it sets the Nyquist verdict")
        P, k = int(open_loop_unstable_poles), int(poles_at_origin or 0)
        lo_d, hi_d = 1e-6, 1e5
    if sdt is not None:
        nyq = math.pi / sdt
        hi_d = nyq if data_range is None else min(hi_d, nyq)
        if omega_max is not None and omega_max > nyq * (1 + 1e-12):
            raise MarginError(f"margins: omega_max = {omega_max} rad/s is above the Nyquist "
                              f"frequency pi/dt = {nyq:.6g} rad/s of the sampled loop")
    if data_range is None:
        w_lo = float(omega_min if omega_min is not None else min(lo_d, 1e-3))
    else:
        w_lo = float(omega_min if omega_min is not None else lo_d)
    w_hi = float(omega_max if omega_max is not None else hi_d)
    if not (w_lo > 0 and w_hi > w_lo and math.isfinite(w_hi)):
        raise MarginError(f"margins: need 0 < omega_min < omega_max, got omega_min = {w_lo}, "
                          f"omega_max = {w_hi}")
    if data_range is not None and (w_lo < data_range[0] * (1 - 1e-12)
                                   or w_hi > data_range[1] * (1 + 1e-12)):
        raise MarginError(f"margins: the range [{w_lo:.6g}, {w_hi:.6g}] rad/s leaves the "
                          f"frequency data [{data_range[0]:.6g}, {data_range[1]:.6g}] rad/s")
    if (P is not None and P < 0) or k < 0:
        raise MarginError(f"margins: pole counts must be >= 0, got P = {P}, origin = {k}")
    if k > 0 and omega_min is None and data_range is None:
        floor = w_lo * 1e-12
        if sdt is not None:
            floor = max(floor, 1e-8 / sdt)  # e^{jω dt} must stay distinguishable from 1
        # the lower end is lowered by decades while |L| < _INDENT_GAIN there; every decade
        # the floor allows is evaluated in one call (a dozen calls of a few points cost
        # their fixed overhead each) and the first one that is large enough taken
        ends = [w_lo]
        while ends[-1] / 10.0 >= floor:
            ends.append(ends[-1] / 10.0)
        big = np.abs(fun(np.array(ends[:-1]))) >= _INDENT_GAIN if len(ends) > 1 else []
        w_lo = ends[int(np.argmax(big))] if np.any(big) else ends[-1]

    grid = _initial_grid(w_lo, w_hi, points_per_decade,
                         start_at_zero=(k == 0 and data_range is None))
    if sdt is not None and data_range is None:
        grid[-1] = math.pi / sdt if omega_max is None else w_hi
    tau = float(delay) if delay is not None and data_range is None else 0.0
    if not (math.isfinite(tau) and tau >= 0.0):
        raise MarginError(f"margins: delay = {delay!r} s must be a finite number >= 0")
    if tau > 0.0:
        w, L, lazy = refine_lazy(fun, grid, tau, max_phase_step)
    else:
        w, L = refine_grid(fun, grid, max_phase_step)
        lazy = np.zeros(max(w.size - 1, 0), bool)
    if not np.all(np.isfinite(L)):
        bad = w[~np.isfinite(L)]
        raise MarginError(f"margins: the loop response is not finite at {bad[:3].tolist()} "
                          "rad/s (a pole on the imaginary axis?)")

    zb = None
    if lazy.any():
        w, L, lazy, zb = complete_lazy(fun, w, L, lazy, tau, max_phase_step)

    notes: list[str] = []
    # ---- gain crossovers ----------------------------------------------------------------
    def logmag(v: np.ndarray) -> np.ndarray:
        return np.log(np.abs(v))

    lm = logmag(L)
    wc = []
    brackets = []
    for i in np.flatnonzero(np.sign(lm[1:]) != np.sign(lm[:-1])):
        if lm[i] == 0.0:
            wc.append(w[i])
        elif lm[i + 1] == 0.0:
            wc.append(w[i + 1])  # |L| = 1 exactly on a grid point: no bracket to bisect
        elif w[i] != 0.0:
            brackets.append(i)
    gb = np.array(brackets, dtype=np.int64)

    # ---- phase crossovers ---------------------------------------------------------------
    def negarg(v: np.ndarray) -> np.ndarray:
        return np.angle(-v)

    wp, pb = phase_brackets(w, L, ~lazy)
    # Brent's method on every bracket (the values at the grid points from the grid): the
    # roots inside lazy intervals; the other brackets are then bisected, the path replayed
    # from Brent's root (_bisect_replayed: bisection's roots bit for bit, fewer calls)
    if zb is None or zb[0].size == 0:
        e = np.zeros(0)
        zb = (e, e, e, e, np.zeros(0, np.int64))
    ng, npb = gb.size, pb.size
    b_lo = np.concatenate([w[gb], w[pb], zb[0]])
    b_hi = np.concatenate([w[gb + 1], w[pb + 1], zb[1]])
    b_glo = np.concatenate([lm[gb], negarg(L[pb]), zb[2]])
    b_ghi = np.concatenate([lm[gb + 1], negarg(L[pb + 1]), zb[3]])

    def crossings():
        near = yield from _brentq_search(lambda v, i: np.where(i < ng, logmag(v), negarg(v)),
                                         b_lo, b_hi, b_glo, b_ghi)
        p_ = slice(ng, ng + npb)
        roots = yield from _replay_search([
            (logmag, b_lo[:ng], b_hi[:ng], b_glo[:ng], near[:ng]),
            (negarg, b_lo[p_], b_hi[p_], b_glo[p_], near[p_])])
        return near, roots

    # the least |1 + L| is searched beside them, one call of the loop a round for both
    (near, roots), (sm, w_sm) = _drive(fun, crossings(), stability_margin_search(w, L))
    wc.extend(roots[0].tolist())
    wp.extend(roots[1].tolist())
    wc = np.unique(np.array([x for x in wc if x > 0.0], float))
    if w[0] == 0.0 and L[0].real < 0.0 and abs(L[0].imag) <= 1e-12 * abs(L[0]):
        wp.append(0.0)  # a static loop gain below -1 is a crossing at DC (allmargin counts it)
    zroots = near[ng + npb:]
    zfrom = zb[4]
    wp_all = np.unique(np.array(wp + zroots.tolist(), float))
    wc, pm, dm, wp_k, Lp, gm = crossover_margins(fun, wc, wp_all)
    if zroots.size and gm.size and np.isfinite(gm).any():
        # the gain margin closest to 0 dB as the full refinement gives it, bit for bit
        fin = np.flatnonzero(np.isfinite(gm))
        best = wp_k[fin[np.argmin(np.abs(gm[fin]))]]
        hit = zfrom[zroots == best]
        if hit.size:
            j = int(hit[0])
            exact = exact_phase_crossovers(fun, w, L, j, best, max_phase_step)
            zroots = np.concatenate([zroots[zfrom != j], exact])
            wp_all = np.unique(np.array(wp + zroots.tolist(), float))
            wc, pm, dm, wp_k, Lp, gm = crossover_margins(fun, wc, wp_all)
    wp = wp_k
    with np.errstate(all="ignore"):
        jumps = np.abs(np.angle(L[1:] / L[:-1]))
    jumps = jumps[~lazy]  # across a lazy interval the delay turns the phase, as known
    if jumps.size and np.any(jumps > 0.5 * math.pi):
        notes.append(f"the phase of L still jumps by up to {math.degrees(jumps.max()):.0f} "
                     "deg between grid points (point budget reached): phase crossovers where "
                     "|L| < 1e-3 may be missing")

    # ---- stability margin ---------------------------------------------------------------
    # a sampled loop's response is symmetric about π/dt, so that end is a true extremum
    symmetric_end = sdt is not None and w[-1] >= math.pi / sdt * (1 - 1e-12)
    if (w_sm == w[-1] and not symmetric_end) or w_sm == w[0] > 0.0:
        notes.append(f"min |1 + L| is at an end of the range, {w_sm:.4g} rad/s: it has no "
                     "minimum inside the range and may be smaller beyond")

    # ---- Nyquist count ------------------------------------------------------------------
    ret = 1.0 + L
    if w[0] > 0.0 and k == 0:
        # only frequency data start above 0 without a pole there: L(0) is real, close to
        # Re L at their first point
        ret = np.concatenate([[1.0 + L[0].real], ret])
        notes.append(f"the frequency data start at {w[0]:.4g} rad/s: the Nyquist count takes "
                     "L(0) as Re L there")
    half = winding_turns(ret)
    N_real = nyquist_winding(half, k)
    N = int(round(N_real))
    residual = abs(N_real - N)
    tail = float(np.abs(L[-1]))
    if sdt is None and tail_check and data_range is None:
        wt = np.geomspace(w[-1], w[-1] * 1e3, 400)[1:]
        Lt = fun(wt)
        tail = float(np.max(np.abs(Lt))) if Lt.size else tail
    elif symmetric_end:
        tail = 0.0  # the unit circle is covered completely
    if tail >= _TAIL_LIMIT:
        notes.append(f"|L| reaches {tail:.3g} beyond omega_max = {w[-1]:.4g} rad/s: the "
                     "Nyquist count may miss encirclements there")
    if residual >= 0.05:
        notes.append(f"winding is {N_real:.3f} turns, not an integer: refine or widen the range")
    if P is None:
        notes.append("no Nyquist verdict: the number of open-loop unstable poles is unknown "
                     "for frequency data (pass open_loop_unstable_poles)")
    m = Margins(
        gain_crossovers=wc, phase_margins_deg=pm, delay_margins_s=dm,
        phase_crossovers=wp, gain_margins_db=gm,
        stability_margin=sm, stability_margin_rad_s=w_sm,
        nyquist_encirclements=N, open_loop_unstable_poles=P, poles_at_origin=k,
        closed_loop_unstable_poles=None if P is None else P + N,
        winding_residual=float(residual), tail_gain=tail,
        omega_range=(w_lo, float(w[-1])), dt=sdt,
        n_points=int(w.size), notes=notes)
    if m.closed_loop_stable is False and wc.size:
        notes.append("closed loop unstable: no delay margin")
    return m

