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
# the searches lived here; imported back for the modules and tests that use them from here
from .searches import (FrequencyFunction, _bisect_shared,  # noqa: F401
                       _bounded_minima, _brent_bounded)


class MarginError(InputError):
    """The loop or the requested frequency range cannot be analysed as given."""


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

    Each interval is thus refined by a rule that looks at that interval alone, so the
    points inside one interval of ``omega`` do not depend on the rest of the grid (short of
    the budget); :func:`refine_lazy` relies on it.

    Returns
    -------
    (omega, L) : refined grid [rad/s] and the response on it.
    """
    w, L, _ = _refine(fun, omega, max_phase_step, max_log_step, max_points, extra, 0.0,
                      LAZY_GAIN)
    return w, L


def refine_intervals(fun: FrequencyFunction, omega: np.ndarray, idx: np.ndarray,
                     max_phase_step: float = 0.15, max_log_step: float = 0.1
                     ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`refine_grid` on each interval ``[omega[i], omega[i+1]]``, ``i`` in ``idx``, on
    its own: the points :func:`refine_grid` puts inside them (sorted) and the response
    there.  One refinement serves all of them; the gaps between them are left alone."""
    idx = np.asarray(idx, np.int64)
    if idx.size == 0:
        return np.zeros(0), np.zeros(0, complex)
    ends = np.unique(np.concatenate([omega[idx], omega[idx + 1]]))
    pairs = ends[:-1] + 1j * ends[1:]
    skip = pairs[~np.isin(pairs, omega[idx] + 1j * omega[idx + 1])]
    w, L, _ = _refine(fun, ends, max_phase_step, max_log_step, 400_000, None, 0.0,
                      LAZY_GAIN, skip)
    inside = ~np.isin(w, ends)
    return w[inside], L[inside]


#: :func:`refine_lazy` leaves an interval unexpanded only where ``|L|`` is below this at
#: both ends and at both probes: ``1 + L`` then stays in the disc of radius ``≈ 0.55``
#: about 1, in the right half plane, so its winding there is its principal step
LAZY_GAIN = 0.5


def refine_lazy(fun: FrequencyFunction, omega: np.ndarray, delay: float,
                max_phase_step: float = 0.15, max_log_step: float = 0.1,
                max_points: int = 400_000, lazy_gain: float = LAZY_GAIN
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`refine_grid` where it matters, with the fast turn of a pure delay left out.

    For a loop ``L(ω) = e^{−jωτ} R(ω)`` (``τ = delay`` [s], ``R`` the rest) the delay turns
    ``∠L`` by ``ωτ``, which :func:`refine_grid` follows step by step, however small ``|L|``
    is.  Here an interval of the refinement is left whole (*lazy*) when

    * ``|L| < lazy_gain`` at both ends and ``|Δ ln|L|| ≤ max_log_step``,
    * the phase of ``R = L e^{jωτ}`` changes by at most ``max_phase_step`` across it,

    and these hold again on the three pieces its two probes (the fractions
    :func:`refine_grid` probes at) cut it into, the phase steps of ``R`` adding up.  Any
    other interval is refined exactly as :func:`refine_grid` refines it, so the points of
    the returned grid are points of :func:`refine_grid`'s grid and each lazy interval is an
    interval of that refinement left unexpanded: ``refine_grid(fun, [lo, hi])`` on it gives
    the points :func:`refine_grid` would have put there.

    Across a lazy interval the winding of ``1 + L`` is its principal step (``|L| < 1``);
    ``∠L`` changes by ``∠(R_hi/R_lo) − (hi − lo)τ`` exactly, which tells where it crosses
    the negative real axis (:func:`~tdeadrc.analysis.crossings.lazy_phase_brackets`).
    ``delay`` only saves points: the checks above hold or fail on the values whatever
    ``τ`` is (with a wrong ``τ`` little is left lazy); ``delay = 0`` is
    :func:`refine_grid`.

    Returns
    -------
    (omega, L, lazy) : the grid [rad/s], the response on it, and for each interval
    ``[omega[i], omega[i+1]]`` whether it is lazy.
    """
    return _refine(fun, omega, max_phase_step, max_log_step, max_points, None,
                   float(delay), float(lazy_gain))


def _refine(fun: FrequencyFunction, omega: np.ndarray, max_phase_step: float,
            max_log_step: float, max_points: int, extra, delay: float, lazy_gain: float,
            skip: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The refinement of :func:`refine_grid` and :func:`refine_lazy` (``delay > 0``);
    intervals in ``skip`` (as ``lo + 1j·hi``) are neither split nor probed.

    Rounds: every interval found steep is split at its (geometric) midpoint; when none
    is, a probe pass.  An interval's verdict depends on its two ends only, so each one is
    judged once, when it appears (``settled``), and the per-interval flags follow the
    intervals through the insertions: a round costs in proportion to the intervals it
    creates, not to the grid.
    """
    w = np.asarray(omega, float)
    L = fun(w)
    n0 = max(w.size - 1, 0)
    small_gain = None
    smooth_gain = None
    lazy_on = delay > 0.0 and math.isfinite(delay) and extra is None
    fracs = (0.381966011250105, 0.707106781186548)
    # per interval [w[i], w[i+1]]: judged (not steep, or lazy); lazy; found smooth by a
    # probe pass that is still whole; a lazy one whose probes agreed; one refused lazy
    skipped = np.zeros(n0, bool)
    if skip is not None and np.size(skip) and n0:
        skipped = np.isin(w[:-1] + 1j * w[1:], np.asarray(skip, complex))
    settled = skipped.copy()
    lazy = skipped.copy()
    smooth = np.zeros(n0, bool)
    verified = skipped.copy()
    refused = np.zeros(n0, bool)

    def steep(i: np.ndarray) -> np.ndarray:
        """The intervals ``i`` that refine_grid's criteria split."""
        if i.size == 0:
            return np.zeros(0, bool)
        a, b = L[i], L[i + 1]
        bad = _steep_pairs(a, b, max_phase_step, max_log_step, small_gain)
        if extra is not None:
            ex = np.asarray(extra(np.concatenate([w[i], w[i + 1]])))
            ex = ex.reshape(2, i.size, -1) if ex.ndim > 1 else ex.reshape(2, i.size, 1)
            with np.errstate(all="ignore"):
                d = np.abs(np.angle(ex[1] / ex[0]))
            bad |= (np.where(np.isfinite(d), d, np.pi) > max_phase_step).any(axis=1)
        return bad

    def lazy_ok(i: np.ndarray) -> np.ndarray:
        if not lazy_on:
            return np.zeros(i.size, bool)
        ok, _ = _lazy_ok(w[i], w[i + 1], L[i], L[i + 1], delay, lazy_gain, max_phase_step,
                         max_log_step)
        return ok & ~refused[i]

    def insert(at: np.ndarray, pts: np.ndarray, vals: np.ndarray, per: int) -> None:
        """``per`` new points inside each interval ``at`` (ascending); its pieces are new
        intervals, judged in the next round."""
        nonlocal w, L, settled, lazy, smooth, verified, refused, skipped
        # what np.insert(x, repeat(at + 1, per), new) does, with the index work done once
        # for the eight arrays
        dest = np.repeat(at + 1, per) + np.arange(at.size * per)

        def put(x: np.ndarray, new) -> np.ndarray:
            out = np.empty(x.size + dest.size, x.dtype)
            old = np.ones(out.size, bool)
            old[dest] = False
            out[old] = x
            out[dest] = new
            return out

        w, L = put(w, pts), put(L, vals)
        flags = []
        for f in (settled, lazy, smooth, verified, refused, skipped):
            f[at] = False
            flags.append(put(f, False))
        settled, lazy, smooth, verified, refused, skipped = flags

    for _ in range(80):
        u = np.flatnonzero(~settled)
        lz = lazy_ok(u)
        bad = steep(u) & ~lz
        if w.size + bad.sum() > max_points and small_gain is None:
            # over budget: stop following the phase of a loop too small to matter for
            # 1 + L (a delay turns it without end), keep everything else; every interval
            # is judged again
            small_gain = 1e-3
            settled = skipped.copy()
            u = np.flatnonzero(~settled)
            lz = lazy_ok(u)
            bad = steep(u) & ~lz
        lazy[u] = lz
        settled[u[~bad]] = True
        if bad.any():
            if w.size + bad.sum() > max_points:
                break
            split = u[bad]
            lo, hi = w[split], w[split + 1]
            new = np.where(lo > 0, np.sqrt(lo * hi), 0.5 * (lo + hi))
            insert(split, new, fun(new), 1)
            continue
        if w.size >= max_points:
            break
        if smooth_gain != small_gain:
            smooth[:] = False
        todo = ~smooth & ~lazy
        check = lazy & ~verified
        probe = np.flatnonzero(todo | check)
        lo, hi = w[probe], w[probe + 1]
        q = _fractions(lo, hi, fracs)
        n = lo.size
        Lq = fun(q)
        # each interval as the path lo -> q1 -> q2 -> hi, one row per interval
        seq = np.stack([L[probe], Lq[:n], Lq[n:], L[probe + 1]], axis=1)
        wseq = np.stack([lo, q[:n], q[n:], hi], axis=1)
        hid = _steep_pairs(seq[:, :-1].reshape(-1), seq[:, 1:].reshape(-1), max_phase_step,
                           max_log_step, small_gain).reshape(n, 3)
        if extra is not None:
            ex = np.asarray(extra(wseq.reshape(-1)))
            ex = ex.reshape(n, 4, -1) if ex.ndim > 1 else ex.reshape(n, 4, 1)
            with np.errstate(all="ignore"):
                d = np.abs(np.angle(ex[:, 1:] / ex[:, :-1]))
            hid |= (np.where(np.isfinite(d), d, np.pi) > max_phase_step).any(axis=2)
        hid = hid.any(axis=1)
        again = False
        chk = check[probe]
        if chk.any():
            good = _lazy_pieces_ok(wseq[chk], seq[chk], delay, lazy_gain, max_phase_step,
                                   max_log_step)
            ok = np.zeros(n, bool)
            ok[chk] = good
            no = chk & ~ok
            verified[probe[ok]] = True
            refused[probe[no]] = True
            lazy[probe[no]] = False
            # a refused interval that refine_grid would split is split in the next round;
            # one it finds smooth is judged by these probes now, as refine_grid's probe
            # pass would judge it
            whole = steep(probe[no])
            settled[probe[no][whole]] = False
            again = bool(whole.any())
            hid &= ~chk | no
            hid[np.flatnonzero(no)[whole]] = False
        hidden = np.zeros(settled.size, bool)
        hidden[probe] = hid
        smooth = ~hidden & ~lazy
        smooth_gain = small_gain
        if (not hidden.any() and not again) or w.size + 2 * hidden.sum() > max_points:
            break
        if not hidden.any():
            continue
        at = np.flatnonzero(hidden)
        rows = hid.nonzero()[0]
        pts = np.stack([q[:n][rows], q[n:][rows]], axis=1).reshape(-1)
        vals = np.stack([Lq[:n][rows], Lq[n:][rows]], axis=1).reshape(-1)
        insert(at, pts, vals, 2)
    return w, L, lazy & verified & ~skipped


def _steep_pairs(a: np.ndarray, b: np.ndarray, phase_step: float, log_step: float,
                 small_gain: float | None = None) -> np.ndarray:
    """Intervals from ``L = a`` to ``L = b`` that :func:`refine_grid` splits."""
    with np.errstate(all="ignore"):
        d1 = np.abs(np.angle(b / a))
        d2 = np.abs(np.angle((1.0 + b) / (1.0 + a)))
        d3 = np.abs(np.log(np.abs(b)) - np.log(np.abs(a)))
    bad = (d1 > phase_step) | (d2 > phase_step) | (d3 > log_step)
    if small_gain is not None:
        # |L| far below 1 cannot move 1 + L: only its phase crossovers are lost here
        small = (np.abs(b) < small_gain) & (np.abs(a) < small_gain)
        bad &= ~small | (d3 > log_step * 50)
    return bad & np.isfinite(b) & np.isfinite(a) | ~np.isfinite(d2)


def _lazy_ok(wa: np.ndarray, wb: np.ndarray, La: np.ndarray, Lb: np.ndarray, delay: float,
             gain: float, phase_step: float, log_step: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """Intervals where ``|L| < gain`` at both ends, ``|Δ ln|L|| ≤ log_step`` and the phase of
    ``L e^{jωτ}`` steps by at most ``phase_step``; and that step [rad].

    Where ``|L| < 10⁻³`` at both ends the magnitude may step by fifty times more (as
    :func:`refine_grid` allows over its budget): it is still far below 1 between them."""
    with np.errstate(all="ignore"):
        aa, ab = np.abs(La), np.abs(Lb)
        r = np.angle(Lb / La * np.exp(1j * (wb - wa) * delay))
        dlog = np.abs(np.log(ab) - np.log(aa))
        tiny = (aa < _TINY_GAIN) & (ab < _TINY_GAIN)
        ok = ((aa < gain) & (ab < gain) & ((dlog <= log_step) | tiny & (dlog <= 50 * log_step))
              & (np.abs(r) <= phase_step) & np.isfinite(r))
    return ok, r


#: below this ``|L|`` a lazy interval's magnitude may step by ``50·max_log_step``
_TINY_GAIN = 1e-3


def _lazy_pieces_ok(ww: np.ndarray, vv: np.ndarray, delay: float, gain: float,
                    phase_step: float, log_step: float) -> np.ndarray:
    """Rows ``(lo, q1, q2, hi)``: every piece passes :func:`_lazy_ok` and the pieces' steps
    of ``∠(L e^{jωτ})`` add up to the whole interval's (no turn hidden between them)."""
    ok = np.ones(ww.shape[0], bool)
    total = np.zeros(ww.shape[0])
    for i in range(3):
        o, r = _lazy_ok(ww[:, i], ww[:, i + 1], vv[:, i], vv[:, i + 1], delay, gain,
                        phase_step, log_step)
        ok &= o
        total += np.where(o, r, 0.0)
    _, whole = _lazy_ok(ww[:, 0], ww[:, 3], vv[:, 0], vv[:, 3], delay, gain, phase_step,
                        log_step)
    return ok & (np.abs(total - whole) <= 1e-6)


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
    return _steep_pairs(L[:-1], L[1:], phase_step, log_step, small_gain)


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
