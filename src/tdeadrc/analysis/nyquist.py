"""Frequency grids and the Nyquist count shared by the margin routines.

Classification of poles against the stability boundary (one tolerance for every check),
open-loop pole counts of python-control systems, the adaptive frequency grid that resolves
every crossing and every fast phase turn, the root and minimum searches on it (bisection,
bounded Brent), and the winding number of ``1 + L`` along the Nyquist contour (see
:mod:`tdeadrc.analysis.margins` for how they are used).
"""

from __future__ import annotations

import math
import sys as _sys
from typing import Any, Callable

import numpy as np

from ..errors import InputError

class MarginError(InputError):
    """The loop or the requested frequency range cannot be analysed as given."""


#: a frequency response ``ω [rad/s] -> L(jω)`` evaluated on a 1-D array
FrequencyFunction = Callable[[np.ndarray], np.ndarray]

#: a root closer than this to the stability boundary counts as *on* it (relative to
#: ``max(1, max|root|)`` in continuous time, absolute in ``z``); see :func:`boundary_classes`
BOUNDARY_TOL = 1e-9

def loaded_control():
    """The ``control`` module if python-control is imported in this process, else None.

    An object can be a python-control system only once python-control is imported, so
    code that accepts such objects tests for it without importing python-control (and
    scipy.signal with it, half a second) for a plain callable.
    """
    return _sys.modules.get("control")


def response_function(sys: Any, dt: float | None = None) -> tuple[FrequencyFunction,
                                                                  float | None]:
    """A vectorised ``ω -> L(jω)`` for a callable or a python-control system.

    Parameters
    ----------
    sys : callable, control.LTI or control.FrequencyResponseData
        A callable is used as is; a continuous LTI object is evaluated at ``s = jω``, a
        discrete one at ``z = e^{jω dt}``; an FRD object is interpolated between its points
        by the spline python-control's ``stability_margins`` uses (``smooth=True``), which
        is meaningful only inside its frequency range.
    dt : float, optional
        Sample time [s] of a callable that describes a sampled loop.

    Returns
    -------
    (function, dt)
    """
    control = loaded_control()
    if control is None:
        # sys cannot be a python-control object (see loaded_control)
        if callable(sys):
            return (lambda w: np.asarray(sys(np.asarray(w, float)), complex).reshape(-1)), dt
        raise MarginError(f"margins: cannot evaluate a loop of type {type(sys).__name__}")

    if isinstance(sys, control.FrequencyResponseData):
        if not sys.issiso():
            raise MarginError("margins: the loop must be SISO")
        frd = control.FRD(sys, smooth=True)
        fdt = sys.dt
        sampled = fdt is not None and fdt is not True and fdt > 0
        return ((lambda w: np.asarray(frd.eval(np.asarray(w, float)), complex).reshape(-1)),
                float(fdt) if sampled else None)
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


def boundary_classes(roots: Any, sampled: bool = False, tol: float = BOUNDARY_TOL
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where roots lie against the stability boundary, with one tolerance for every check.

    Parameters
    ----------
    roots : array_like of complex
        Poles (or zeros) in ``s`` [rad/s], or in ``z`` for a sampled loop.
    sampled : bool
        ``roots`` are in ``z`` (boundary: the unit circle; origin: ``z = 1``).
    tol : float
        Distance from the boundary below which a root counts as on it: relative to
        ``max(1, max|root|)`` in ``s`` (eigenvalues are accurate relative to the matrix'
        size), absolute in ``z``.

    Returns
    -------
    (unstable, at_origin, on_boundary) : boolean arrays, mutually exclusive
        Strictly inside the unstable region (``Re s > tol``, ``|z| > 1 + tol``); at ``s = 0``
        (``|z − 1| ≤ tol``), passed by indentation; elsewhere on the boundary (within
        ``tol`` of the imaginary axis or the unit circle), which no count here supports.
    """
    r = np.atleast_1d(np.asarray(roots, complex))
    if sampled:
        at = np.abs(r - 1.0) <= tol
        off = np.abs(r) - 1.0
        band = tol
    else:
        band = tol * max(1.0, float(np.abs(r).max())) if r.size else tol
        at = np.abs(r) <= band
        off = r.real
    on = (np.abs(off) <= band) & ~at
    return (off > band) & ~at, at, on


def lti_pole_counts(sys: Any, tol: float = BOUNDARY_TOL) -> tuple[int, int]:
    """``(unstable poles, poles at the origin / at z = 1)`` of a python-control system.

    Classified by :func:`boundary_classes`; other poles on the imaginary axis (unit circle)
    raise :class:`MarginError`.
    """
    poles = np.asarray(sys.poles(), complex)
    sampled = bool(sys.isdtime(strict=True))
    unstable, at, on = boundary_classes(poles, sampled, tol)
    if on.any():
        where = "on the unit circle (other than z = 1)" if sampled else \
            "on the imaginary axis (other than s = 0)"
        raise MarginError(f"margins: open-loop poles {where} at {poles[on].tolist()} are "
                          "not supported")
    return int(np.sum(unstable)), int(np.sum(at))


def _initial_grid(omega_min: float, omega_max: float, ppd: int, start_at_zero: bool
                  ) -> np.ndarray:
    n = max(int(math.ceil(math.log10(omega_max / omega_min) * ppd)) + 1, 8)
    w = np.geomspace(omega_min, omega_max, n)
    if start_at_zero:
        w = np.concatenate([[0.0], w])
    return w


def _bisect_shared(fun: FrequencyFunction, sets: list[tuple], max_iter: int = 80
                   ) -> list[np.ndarray]:
    """Roots in every bracket of several functions of one response, by bisection, with
    pooled evaluations of the response.

    Each set ``(g, lo, hi, g_lo)`` holds brackets ``[lo_i, hi_i]`` over which
    ``g(fun(ω))`` changes sign, ``g_lo`` being ``g(fun(lo))`` (the caller has it from its
    grid).  Every iteration halves every bracket still open (a midpoint strictly inside
    it), keeping the half whose ends differ in sign, until each is within a few ulps; the
    cost is a few dozen calls of ``fun`` whatever the number of brackets (a scalar root
    finder per crossing needed thousands).  One call serves the midpoints of every set,
    which gives the same numbers as a call per set because ``fun`` evaluates each
    frequency on its own (its value at a point does not depend on the other points of
    the array; NumPy may take other instructions for arrays above 256 kB, which can move
    a last bit, and only the signs of the values steer the bisection).  Returns the
    roots per set.

    The call that evaluates a midpoint also evaluates the two midpoints the next
    iteration can ask for, ``(lo + mid)/2`` and ``(mid + hi)/2`` (the same expressions
    the next iteration computes, so the same numbers): every other iteration then needs
    no call.  On the dozen or so brackets of a typical loop a call costs mostly its fixed
    overhead, so halving the calls saves far more than the unused third point costs.
    """
    # all brackets in one array (set by set), so that each step is a few array operations
    # whatever the number of sets; only g is applied set by set
    lo = np.concatenate([np.asarray(x[1], float).reshape(-1) for x in sets] + [np.zeros(0)])
    hi = np.concatenate([np.asarray(x[2], float).reshape(-1) for x in sets] + [np.zeros(0)])
    g_lo = np.concatenate([np.asarray(x[3], float).reshape(-1) for x in sets]
                          + [np.zeros(0)])
    sizes = [np.asarray(x[1]).size for x in sets]
    which = np.repeat(np.arange(len(sets)), sizes)
    members = [(x[0], which == i) for i, x in enumerate(sets) if sizes[i]]
    # the response at each bracket's next midpoint where the previous call fetched it
    ahead = np.zeros(lo.shape, complex)
    have = np.zeros(lo.shape, bool)
    for _ in range(max_iter):
        mid = 0.5 * (lo + hi)
        open_ = (mid > lo) & (mid < hi)
        if not open_.any():
            break
        need = open_ & ~have
        Lmid = np.where(have, ahead, 0.0)
        k = int(need.sum())
        if k:
            got = fun(np.concatenate([mid[need], 0.5 * (lo[need] + mid[need]),
                                      0.5 * (mid[need] + hi[need])])).reshape(3, k)
            Lmid[need] = got[0]
        g_mid = np.zeros(mid.shape)
        for g, member in members:
            sel = open_ & member
            if sel.any():
                g_mid[sel] = g(Lmid[sel])
        exact = g_mid == 0.0
        right = (np.sign(g_mid) == np.sign(g_lo)) & ~exact
        lo, g_lo, hi = (np.where(open_ & (right | exact), mid, lo),
                        np.where(open_ & right, g_mid, g_lo),
                        np.where(open_ & (~right | exact), mid, hi))
        # the next midpoint is (lo + mid)/2 after a left half, (mid + hi)/2 after a right
        # one; only the brackets just fetched have it
        ahead = np.zeros(mid.shape, complex)
        if k:
            ahead[need] = np.where(right[need], got[2], got[1])
        have = need & ~exact
    roots = 0.5 * (lo + hi)
    return list(np.split(roots, np.cumsum(sizes)[:-1])) if sets else []


def _bounded_minima(f: FrequencyFunction, bounds: list[tuple[float, float]],
                    xatol: list[float], maxiter: int) -> list[tuple[float, float]]:
    """``(x, f(x))`` at the minimum of ``f`` in each interval, all searched together.

    Each search is :func:`_brent_bounded`, SciPy's bounded Brent method step for step;
    the searches advance in lockstep, so ``f`` (vectorised, evaluating each point on its
    own) is called once per step for every search still running rather than once per
    point (reproduce's 4.7 analyses: 257 calls instead of 1090).
    """
    gens = [_brent_bounded(lo, hi, tol, maxiter) for (lo, hi), tol in zip(bounds, xatol)]
    xs = [next(g) for g in gens]
    out: list = [None] * len(gens)
    active = list(range(len(gens)))
    while active:
        vals = f(np.array([xs[i] for i in active], float))
        running = []
        for i, v in zip(active, vals):
            try:
                xs[i] = gens[i].send(float(v))
                running.append(i)
            except StopIteration as stop:
                out[i] = stop.value
        active = running
    return out


def _brent_bounded(x1: float, x2: float, xatol: float, maxiter: int):
    """Bounded Brent minimisation of a scalar function on ``[x1, x2]``, as a generator.

    The arithmetic of SciPy's ``optimize._optimize._minimize_scalar_bounded`` (golden
    section steps, parabolic steps when acceptable, the same stopping tolerance), written
    as a coroutine: it yields each ``x`` to evaluate, is sent ``f(x)`` and returns
    ``(x_min, f(x_min))``.  Tests check it against ``minimize_scalar`` bit for bit.
    """
    sqrt_eps = np.sqrt(2.2e-16)
    golden_mean = 0.5 * (3.0 - np.sqrt(5.0))
    a, b = x1, x2
    fulc = a + golden_mean * (b - a)
    nfc, xf = fulc, fulc
    rat = e = 0.0
    x = xf
    fx = yield x
    num = 1
    ffulc = fnfc = fx
    xm = 0.5 * (a + b)
    tol1 = sqrt_eps * np.abs(xf) + xatol / 3.0
    tol2 = 2.0 * tol1
    while np.abs(xf - xm) > (tol2 - 0.5 * (b - a)):
        golden = True
        if np.abs(e) > tol1:        # try a parabola through the three best points
            golden = False
            r = (xf - nfc) * (fx - ffulc)
            q = (xf - fulc) * (fx - fnfc)
            p = (xf - fulc) * q - (xf - nfc) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = np.abs(q)
            r = e
            e = rat
            if (np.abs(p) < np.abs(0.5 * q * r)) and (p > q * (a - xf)) and (p < q * (b - xf)):
                rat = (p + 0.0) / q
                x = xf + rat
                if ((x - a) < tol2) or ((b - x) < tol2):
                    si = np.sign(xm - xf) + ((xm - xf) == 0)
                    rat = tol1 * si
            else:
                golden = True
        if golden:                  # golden-section step into the larger part
            e = a - xf if xf >= xm else b - xf
            rat = golden_mean * e
        si = np.sign(rat) + (rat == 0)
        x = xf + si * np.maximum(np.abs(rat), tol1)
        fu = yield x
        num += 1
        if fu <= fx:
            if x >= xf:
                a = xf
            else:
                b = xf
            fulc, ffulc = nfc, fnfc
            nfc, fnfc = xf, fx
            xf, fx = x, fu
        else:
            if x < xf:
                a = x
            else:
                b = x
            if (fu <= fnfc) or (nfc == xf):
                fulc, ffulc = nfc, fnfc
                nfc, fnfc = x, fu
            elif (fu <= ffulc) or (fulc == xf) or (fulc == nfc):
                fulc, ffulc = x, fu
        xm = 0.5 * (a + b)
        tol1 = sqrt_eps * np.abs(xf) + xatol / 3.0
        tol2 = 2.0 * tol1
        if num >= maxiter:
            break
    return xf, fx


def refine_grid(fun: FrequencyFunction, omega: np.ndarray, max_phase_step: float = 0.15,
                max_log_step: float = 0.1, max_points: int = 400_000,
                extra: Callable[[np.ndarray], np.ndarray] | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Insert points until ``L`` varies slowly between neighbouring frequencies.

    An interval is split while ``|Δ∠L|``, ``|Δ∠(1 + L)|`` (principal values, rad) exceed
    ``max_phase_step`` or ``|Δ ln|L||`` exceeds ``max_log_step``; ``extra`` may supply more
    complex values (one row per frequency) whose phase steps are bounded the same way.
    ``∠L`` is followed however small ``|L|`` is (phase crossovers at any gain), unless that
    would exceed ``max_points``: then it is no longer followed where ``|L| < 10⁻³`` on both
    sides of an interval, and refinement stops for good at the budget.

    Principal values cannot see an interval over which a delay turns the phase by whole
    turns (the grid aliasing with ``2π/τ``).  So once every interval looks smooth, each is
    probed at two irrational fractions of its (logarithmic) width — ``0.382`` and ``0.707``
    — and refinement goes on wherever a probe shows a steep step; it ends when a probe pass
    finds nothing.  An interval a probe pass found smooth and that is still whole is not
    probed again: the same points would give the same values and the same verdict (``fun``
    and ``extra`` evaluate each frequency on its own).

    Returns
    -------
    (omega, L) : refined grid [rad/s] and the response on it.
    """
    w = np.asarray(omega, float)
    L = fun(w)
    small_gain = None
    # intervals found smooth by a probe pass, as lo + 1j·hi, and the small_gain they were
    # judged with
    smooth, smooth_gain = np.zeros(0, complex), None

    def steep(v: np.ndarray, ww: np.ndarray) -> np.ndarray:
        bad = _steep(v, max_phase_step, max_log_step, small_gain)
        if extra is not None:
            bad |= _phase_steep(extra(ww), max_phase_step)
        return bad

    for _ in range(80):
        bad = steep(L, w)
        if w.size + bad.sum() > max_points and small_gain is None:
            # over budget: stop following the phase of a loop too small to matter for
            # 1 + L (a delay turns it without end), keep everything else
            small_gain = 1e-3
            bad = steep(L, w)
        if bad.any():
            if w.size + bad.sum() > max_points:
                break
            lo, hi = w[:-1][bad], w[1:][bad]
            new = np.where(lo > 0, np.sqrt(lo * hi), 0.5 * (lo + hi))
        else:
            if w.size >= max_points:
                break
            pairs = w[:-1] + 1j * w[1:]
            todo = (np.ones(pairs.size, bool) if smooth_gain != small_gain or not smooth.size
                    else ~np.isin(pairs, smooth))
            lo, hi = w[:-1][todo], w[1:][todo]
            q = _fractions(lo, hi, (0.381966011250105, 0.707106781186548))
            n = lo.size
            Lq = fun(q)
            # each interval as the path lo -> q1 -> q2 -> hi, one row per interval; the step
            # from a row's end to the next row's start is zero
            seq = np.stack([L[:-1][todo], Lq[:n], Lq[n:], L[1:][todo]], axis=1).reshape(-1)
            wseq = np.stack([lo, q[:n], q[n:], hi], axis=1).reshape(-1)
            hid = np.append(steep(seq, wseq), False).reshape(n, 4)[:, :3].any(axis=1)
            hidden = np.zeros(pairs.size, bool)
            hidden[todo] = hid
            smooth, smooth_gain = pairs[~hidden], small_gain
            if not hidden.any() or w.size + 2 * hidden.sum() > max_points:
                break
            keep = np.concatenate([hid, hid])
            w = np.concatenate([w, q[keep]])
            L = np.concatenate([L, Lq[keep]])
            order = np.argsort(w, kind="stable")
            w, L = w[order], L[order]
            continue
        Lm = fun(new)
        w = np.concatenate([w, new])
        L = np.concatenate([L, Lm])
        order = np.argsort(w, kind="stable")
        w, L = w[order], L[order]
    return w, L


def _fractions(lo: np.ndarray, hi: np.ndarray, fracs: tuple[float, ...]) -> np.ndarray:
    """Points at the given fractions of each interval, geometrically where ``lo > 0``."""
    out = []
    with np.errstate(all="ignore"):
        for f in fracs:
            geo = lo * (hi / np.where(lo > 0, lo, 1.0)) ** f
            out.append(np.where(lo > 0, geo, lo + f * (hi - lo)))
    return np.concatenate(out)


def _phase_steep(v: np.ndarray, step: float) -> np.ndarray:
    v = np.asarray(v)
    if v.ndim == 1:
        v = v[:, None]
    with np.errstate(all="ignore"):
        d = np.abs(np.angle(v[1:] / v[:-1]))
    d = np.where(np.isfinite(d), d, np.pi)
    return (d > step).any(axis=1)


def _steep(L: np.ndarray, phase_step: float, log_step: float,
           small_gain: float | None = None) -> np.ndarray:
    with np.errstate(all="ignore"):
        d1 = np.abs(np.angle(L[1:] / L[:-1]))
        d2 = np.abs(np.angle((1.0 + L[1:]) / (1.0 + L[:-1])))
        d3 = np.abs(np.diff(np.log(np.abs(L))))
    bad = (d1 > phase_step) | (d2 > phase_step) | (d3 > log_step)
    if small_gain is not None:
        # |L| far below 1 cannot move 1 + L: only its phase crossovers are lost here
        small = (np.abs(L[1:]) < small_gain) & (np.abs(L[:-1]) < small_gain)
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
