"""Stability margins of a SISO loop from its frequency response, exact delays allowed.

:func:`allmargin` returns what MATLAB's ``allmargin`` returns for a loop transfer ``L``
(negative feedback, closed loop ``1/(1 + L)``), computed from a *callable* frequency
response, so a loop containing exact transport delays ``e^{-jωτ}`` is handled without any
rational approximation:

* every **gain crossover** ``ω_c`` (``|L(jω_c)| = 1``) with its phase margin
  ``PM = (∠L(jω_c) mod 360°) − 180°`` and its delay margin
  ``DM = ((PM mod 360°)·π/180) / ω_c`` [s], the smallest extra loop delay that moves
  that crossover onto −1;
* every **phase crossover** ``ω_p`` (``L(jω_p)`` real and negative) with its gain margin
  ``GM = −20 log10 |L(jω_p)|`` [dB];
* the stability margin ``min |1 + L|`` and its frequency;
* the **Nyquist count**: the number ``N`` of clockwise encirclements of −1, from the
  winding of ``1 + L`` along the Nyquist contour, and the closed-loop verdict from the
  Nyquist criterion ``Z = P + N`` (``P`` open-loop poles in the right half plane, or outside
  the unit circle for a sampled loop; ``Z`` closed-loop poles there).

The frequency grid is logarithmic and refined adaptively (midpoints are inserted until
``∠(1 + L)``, ``∠L`` and ``log|L|`` change by less than a set step between neighbours),
so crossings and windings are not missed however fast the delay turns the phase; every
crossover is then located to machine precision by Brent's method on the callable.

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
from typing import Any, Callable

import numpy as np

#: a frequency response ``ω [rad/s] -> L(jω)`` evaluated on a 1-D array
FrequencyFunction = Callable[[np.ndarray], np.ndarray]

_TAIL_LIMIT = 1.0 / math.sqrt(2.0)


class MarginError(ValueError):
    """The loop or the requested frequency range cannot be analysed as given."""


@dataclass
class Margins:
    """All stability margins of one loop (see the module docstring for definitions).

    Attributes
    ----------
    gain_crossovers : ndarray
        Every ``ω`` with ``|L(jω)| = 1`` in the analysed range [rad/s], ascending.
    phase_margins_deg : ndarray
        Phase margin at each gain crossover [deg], in ``[−180, 180)``.
    delay_margins_s : ndarray
        Delay margin at each gain crossover [s].
    phase_crossovers : ndarray
        Every ``ω`` (``0`` included when ``L(0) < 0``) where ``L(jω)`` is real and negative [rad/s], ascending.
    gain_margins_db : ndarray
        Gain margin at each phase crossover [dB] (``+inf`` where ``|L| = 0``).
    stability_margin : float
        ``min |1 + L(jω)|`` over the grid (refined), and ``stability_margin_rad_s`` where.
    nyquist_encirclements : int
        Clockwise encirclements of −1 by the Nyquist curve (negative: counter-clockwise).
    open_loop_unstable_poles : int
        ``P``: poles of ``L`` in the open right half plane (outside the unit circle).
    poles_at_origin : int
        Poles of ``L`` at ``s = 0`` (``z = 1``), passed by indentation.
    closed_loop_unstable_poles : int
        ``Z = P + N``.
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
    open_loop_unstable_poles: int
    poles_at_origin: int
    closed_loop_unstable_poles: int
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
        """``Z == 0`` by the Nyquist criterion (``None`` when the count is not reliable)."""
        if not self.reliable:
            return None
        return self.closed_loop_unstable_poles == 0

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
    def delay_margin_s(self) -> float:
        """``min_i PM_i / ω_i`` [s]; ``inf`` without a gain crossover."""
        if self.delay_margins_s.size == 0:
            return math.inf
        return float(self.delay_margins_s.min())

    @property
    def delay_margin_rad_s(self) -> float | None:
        """Gain crossover that sets :attr:`delay_margin_s` [rad/s]."""
        if self.delay_margins_s.size == 0:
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
            "open_loop_unstable_poles": int(self.open_loop_unstable_poles),
            "poles_at_origin": int(self.poles_at_origin),
            "closed_loop_unstable_poles": int(self.closed_loop_unstable_poles),
            "closed_loop_stable": self.closed_loop_stable,
            "nyquist_reliable": bool(self.reliable),
            "all_gain_crossovers_rad_s": [_num(v) for v in self.gain_crossovers],
            "all_phase_margins_deg": [_num(v) for v in self.phase_margins_deg],
            "all_delay_margins_s": [_num(v) for v in self.delay_margins_s],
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


def response_function(sys: Any, dt: float | None = None) -> tuple[FrequencyFunction,
                                                                  float | None]:
    """A vectorised ``ω -> L(jω)`` for a callable or a python-control system.

    Parameters
    ----------
    sys : callable, control.LTI or control.FrequencyResponseData
        A callable is used as is; a continuous LTI object is evaluated at ``s = jω``, a
        discrete one at ``z = e^{jω dt}``; an FRD object is interpolated by python-control.
    dt : float, optional
        Sample time [s] of a callable that describes a sampled loop.

    Returns
    -------
    (function, dt)
    """
    import control

    if isinstance(sys, control.FrequencyResponseData):
        frd = control.FRD(sys, smooth=True) if not getattr(sys, "_ifunc", None) else sys
        return (lambda w: np.asarray(frd.eval(np.asarray(w, float)), complex).reshape(-1)), None
    if isinstance(sys, control.LTI):
        if not sys.issiso():
            raise MarginError("margins: the loop must be SISO")
        sdt = sys.dt
        if sdt in (0, None):
            return (lambda w: np.asarray(sys(1j * np.asarray(w, float)), complex).reshape(-1),
                    None)
        if sdt is True:
            raise MarginError("margins: a discrete system needs a numeric sample time")
        return (lambda w: np.asarray(sys(np.exp(1j * np.asarray(w, float) * sdt)),
                                     complex).reshape(-1), float(sdt))
    if callable(sys):
        return (lambda w: np.asarray(sys(np.asarray(w, float)), complex).reshape(-1)), dt
    raise MarginError(f"margins: cannot evaluate a loop of type {type(sys).__name__}")


def lti_pole_counts(sys: Any, tol: float = 1e-9) -> tuple[int, int]:
    """``(unstable poles, poles at the origin / at z = 1)`` of a python-control system."""
    poles = np.asarray(sys.poles(), complex)
    if sys.isdtime(strict=True):
        at = np.abs(poles - 1.0) <= tol
        return int(np.sum((np.abs(poles) > 1.0 + tol) & ~at)), int(np.sum(at))
    at = np.abs(poles) <= tol
    on_axis = (np.abs(poles.real) <= tol) & ~at
    if on_axis.any():
        raise MarginError(f"margins: open-loop poles on the imaginary axis at "
                          f"{poles[on_axis].tolist()} (other than s = 0) are not supported")
    return int(np.sum((poles.real > tol) & ~at)), int(np.sum(at))


def _initial_grid(omega_min: float, omega_max: float, ppd: int, start_at_zero: bool
                  ) -> np.ndarray:
    n = max(int(math.ceil(math.log10(omega_max / omega_min) * ppd)) + 1, 8)
    w = np.geomspace(omega_min, omega_max, n)
    if start_at_zero:
        w = np.concatenate([[0.0], w])
    return w


def _bisect(g: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray,
            max_iter: int = 80) -> np.ndarray:
    """Roots of ``g`` in every bracket ``[lo_i, hi_i]`` (a sign change each), all at once.

    Vectorised bisection: every iteration evaluates ``g`` at all midpoints in one call, so
    the cost is a few dozen evaluations of the loop whatever the number of crossings
    (a scalar root finder per crossing needed thousands).  Stops when every bracket is
    within a few ulps.
    """
    lo = np.array(lo, float)
    hi = np.array(hi, float)
    g_lo = g(lo)
    for _ in range(max_iter):
        mid = 0.5 * (lo + hi)
        open_ = (mid > lo) & (mid < hi)
        if not open_.any():
            break
        g_mid = g(mid)
        exact = g_mid == 0.0
        right = (np.sign(g_mid) == np.sign(g_lo)) & ~exact
        lo = np.where(open_ & (right | exact), mid, lo)
        g_lo = np.where(open_ & right, g_mid, g_lo)
        hi = np.where(open_ & (~right | exact), mid, hi)
    return 0.5 * (lo + hi)


def refine_grid(fun: FrequencyFunction, omega: np.ndarray, max_phase_step: float = 0.15,
                max_log_step: float = 0.1, max_points: int = 400_000,
                extra: Callable[[np.ndarray], np.ndarray] | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Insert midpoints until ``L`` varies slowly between neighbouring frequencies.

    An interval is split while ``|Δ∠L|``, ``|Δ∠(1 + L)|`` (principal values, rad) exceed
    ``max_phase_step`` or ``|Δ ln|L||`` exceeds ``max_log_step``; ``extra`` may supply more
    complex values (one row per frequency) whose phase steps are bounded the same way.

    Returns
    -------
    (omega, L) : refined grid [rad/s] and the response on it.
    """
    w = np.asarray(omega, float)
    L = fun(w)
    for _ in range(60):
        bad = _steep(L, max_phase_step, max_log_step)
        if extra is not None:
            bad |= _phase_steep(extra(w), max_phase_step)
        if not bad.any():
            break
        if w.size + bad.sum() > max_points:
            break
        lo, hi = w[:-1][bad], w[1:][bad]
        mid = np.where(lo > 0, np.sqrt(lo * hi), 0.5 * (lo + hi))
        Lm = fun(mid)
        w = np.concatenate([w, mid])
        L = np.concatenate([L, Lm])
        order = np.argsort(w, kind="stable")
        w, L = w[order], L[order]
    return w, L


def _phase_steep(v: np.ndarray, step: float) -> np.ndarray:
    v = np.asarray(v)
    if v.ndim == 1:
        v = v[:, None]
    with np.errstate(all="ignore"):
        d = np.abs(np.angle(v[1:] / v[:-1]))
    d = np.where(np.isfinite(d), d, np.pi)
    return (d > step).any(axis=1)


def _steep(L: np.ndarray, phase_step: float, log_step: float) -> np.ndarray:
    with np.errstate(all="ignore"):
        d1 = np.abs(np.angle(L[1:] / L[:-1]))
        d2 = np.abs(np.angle((1.0 + L[1:]) / (1.0 + L[:-1])))
        d3 = np.abs(np.diff(np.log(np.abs(L))))
    bad = (d1 > phase_step) | (d2 > phase_step) | (d3 > log_step)
    # |L| far below 1 cannot move 1 + L nor cross anything: do not chase its phase there
    small = (np.abs(L[1:]) < 1e-3) & (np.abs(L[:-1]) < 1e-3)
    bad &= ~small | (d3 > log_step * 50)
    return bad & np.isfinite(L[1:]) & np.isfinite(L[:-1]) | ~np.isfinite(d2)


def winding_turns(values: np.ndarray) -> float:
    """Total change of ``∠values`` along the array, in turns (needs steps below π)."""
    with np.errstate(all="ignore"):
        return float(np.sum(np.angle(values[1:] / values[:-1])) / (2.0 * math.pi))


def nyquist_winding(half_turns: float, poles_at_origin: int) -> float:
    """Clockwise encirclements from the winding of ``1 + L`` on the positive half contour.

    ``half_turns`` is the change of ``∠(1 + L)`` from ``ω = 0`` (or the indentation) to the
    end of the contour, in turns; the negative half mirrors it and the indentation around
    a pole of order ``k`` at the origin adds ``−k/2`` turn.  Returns ``N = −(total turns)``.
    """
    return -(2.0 * half_turns - 0.5 * poles_at_origin)


def allmargin(loop: Any, *, omega_min: float | None = None, omega_max: float | None = None,
              dt: float | None = None, open_loop_unstable_poles: int | None = None,
              poles_at_origin: int | None = None, points_per_decade: int = 60,
              max_phase_step: float = 0.15, tail_check: bool = True) -> Margins:
    """Every gain and phase crossover, the delay margin and the Nyquist verdict of ``loop``.

    Parameters
    ----------
    loop : callable or control.LTI or control.FrequencyResponseData
        Loop transfer ``L`` (negative feedback): a vectorised ``ω [rad/s] -> L(jω)``
        (``L(e^{jω dt})`` for a sampled loop), or a python-control system.
    omega_min, omega_max : float, optional
        Analysed range [rad/s].  Defaults: ``1e-6`` and ``1e5`` for a callable (``π/dt``
        for a sampled loop, always its upper end); for an LTI system two decades beyond its
        poles and zeros.  Crossings outside the range are not reported.
    dt : float, optional
        Sample time [s] when ``loop`` is a callable describing a sampled loop.
    open_loop_unstable_poles : int, optional
        ``P``, the poles of ``L`` in the open right half plane (outside the unit circle);
        computed from the poles of an LTI system, **required** for a callable.
    poles_at_origin : int, optional
        Order of the pole of ``L`` at ``s = 0`` (``z = 1``); from the poles of an LTI
        system, otherwise 0.
    points_per_decade : int
        Density of the initial logarithmic grid before refinement.
    max_phase_step : float
        Largest phase change [rad] allowed between neighbouring points after refinement.
    tail_check : bool
        Look sparsely beyond ``omega_max`` (continuous time) to bound ``|L|`` there.

    Returns
    -------
    Margins

    Raises
    ------
    MarginError
        For an empty or invalid range, or a callable loop without ``P``.
    """
    import control

    fun, sdt = response_function(loop, dt)
    lti = isinstance(loop, control.LTI)
    if lti:
        P0, k0 = lti_pole_counts(loop)
        P = P0 if open_loop_unstable_poles is None else int(open_loop_unstable_poles)
        k = k0 if poles_at_origin is None else int(poles_at_origin)
        pz = np.concatenate([np.asarray(loop.poles(), complex),
                             np.asarray(loop.zeros(), complex)])
        mags = np.abs(pz)
        if sdt is not None:
            with np.errstate(all="ignore"):
                mags = np.abs(np.log(pz[np.abs(pz) > 0])) / sdt
        mags = mags[np.isfinite(mags) & (mags > 1e-12)]
        lo_d = (mags.min() / 100.0) if mags.size else 1e-3
        hi_d = (mags.max() * 100.0) if mags.size else 1e3
    else:
        if open_loop_unstable_poles is None:
            raise MarginError("margins: open_loop_unstable_poles (P) is required for a loop "
                              "given as a function; it sets the Nyquist verdict")
        P, k = int(open_loop_unstable_poles), int(poles_at_origin or 0)
        lo_d, hi_d = 1e-6, 1e5
    if sdt is not None:
        nyq = math.pi / sdt
        hi_d = nyq
        if omega_max is not None and omega_max > nyq * (1 + 1e-12):
            raise MarginError(f"margins: omega_max = {omega_max} rad/s is above the Nyquist "
                              f"frequency pi/dt = {nyq:.6g} rad/s of the sampled loop")
    w_lo = float(omega_min if omega_min is not None else min(lo_d, 1e-3))
    w_hi = float(omega_max if omega_max is not None else hi_d)
    if not (w_lo > 0 and w_hi > w_lo and math.isfinite(w_hi)):
        raise MarginError(f"margins: need 0 < omega_min < omega_max, got omega_min = {w_lo}, "
                          f"omega_max = {w_hi}")
    if P < 0 or k < 0:
        raise MarginError(f"margins: pole counts must be >= 0, got P = {P}, origin = {k}")

    grid = _initial_grid(w_lo, w_hi, points_per_decade, start_at_zero=(k == 0))
    if sdt is not None:
        grid[-1] = math.pi / sdt if omega_max is None else w_hi
    w, L = refine_grid(fun, grid, max_phase_step)
    if not np.all(np.isfinite(L)):
        bad = w[~np.isfinite(L)]
        raise MarginError(f"margins: the loop response is not finite at {bad[:3].tolist()} "
                          "rad/s (a pole on the imaginary axis?)")

    notes: list[str] = []
    # ---- gain crossovers ----------------------------------------------------------------
    def logmag(x: np.ndarray) -> np.ndarray:
        return np.log(np.abs(fun(x)))

    lm = np.log(np.abs(L))
    wc = []
    brackets = []
    for i in np.flatnonzero(np.sign(lm[1:]) != np.sign(lm[:-1])):
        if lm[i] == 0.0:
            wc.append(w[i])
        elif w[i] != 0.0:
            brackets.append(i)
    if brackets:
        b = np.array(brackets)
        wc.extend(_bisect(logmag, w[b], w[b + 1]).tolist())
    wc = np.unique(np.array([x for x in wc if x > 0.0], float))
    Lc = fun(wc) if wc.size else np.zeros(0, complex)
    pm = np.remainder(np.angle(Lc, deg=True), 360.0) - 180.0
    dm = np.remainder(pm, 360.0) * (math.pi / 180.0) / wc if wc.size else np.zeros(0)

    # ---- phase crossovers ---------------------------------------------------------------
    def negarg(x: np.ndarray) -> np.ndarray:
        return np.angle(-fun(x))

    im = L.imag
    cand = np.flatnonzero((np.sign(im[1:]) != np.sign(im[:-1])) &
                          ((L.real[1:] < 0) | (L.real[:-1] < 0)))
    cand = cand[w[cand] != 0.0]
    wp = []
    if cand.size:
        a, b = negarg(w[cand]), negarg(w[cand + 1])
        wp.extend(w[cand][a == 0.0].tolist())
        ok = (a != 0.0) & (np.sign(a) != np.sign(b)) & (np.abs(a - b) < math.pi)
        if ok.any():
            wp.extend(_bisect(negarg, w[cand][ok], w[cand + 1][ok]).tolist())
    if w[0] == 0.0 and L[0].real < 0.0 and abs(L[0].imag) <= 1e-12 * abs(L[0]):
        wp.append(0.0)  # a static loop gain below -1 is a crossing at DC (allmargin counts it)
    wp = np.unique(np.array(wp, float))
    Lp = fun(wp) if wp.size else np.zeros(0, complex)
    keep = Lp.real <= 0.0
    wp, Lp = wp[keep], Lp[keep]
    with np.errstate(divide="ignore"):
        gm = -20.0 * np.log10(np.abs(Lp))

    # ---- stability margin and Nyquist count ---------------------------------------------
    dist = np.abs(1.0 + L)
    i_sm = int(np.argmin(dist))
    half = winding_turns(1.0 + L)
    N_real = nyquist_winding(half, k)
    N = int(round(N_real))
    residual = abs(N_real - N)
    tail = float(np.abs(L[-1]))
    if sdt is None and tail_check:
        wt = np.geomspace(w[-1], w[-1] * 1e3, 400)[1:]
        Lt = fun(wt)
        tail = float(np.max(np.abs(Lt))) if Lt.size else tail
    elif sdt is not None:
        tail = 0.0  # the unit circle is covered completely
    if tail >= _TAIL_LIMIT:
        notes.append(f"|L| reaches {tail:.3g} beyond omega_max = {w[-1]:.4g} rad/s: the "
                     "Nyquist count may miss encirclements there")
    if residual >= 0.05:
        notes.append(f"winding is {N_real:.3f} turns, not an integer: refine or widen the range")
    return Margins(
        gain_crossovers=wc, phase_margins_deg=pm, delay_margins_s=dm,
        phase_crossovers=wp, gain_margins_db=gm,
        stability_margin=float(dist[i_sm]), stability_margin_rad_s=float(w[i_sm]),
        nyquist_encirclements=N, open_loop_unstable_poles=P, poles_at_origin=k,
        closed_loop_unstable_poles=P + N, winding_residual=float(residual), tail_gain=tail,
        omega_range=(w_lo, float(w[-1])), dt=sdt,
        n_points=int(w.size), notes=notes)
