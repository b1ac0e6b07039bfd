"""Crossovers and the stability margin on a refined frequency grid.

Brackets of the phase crossovers (on ordinary grid intervals, and inside the lazy ones of
:func:`tdeadrc.analysis.nyquist.refine_lazy` from the delay's known rate), the margins at
the crossovers, the lazy intervals refined in full where a number needs the full grid, and
the least ``|1 + L|`` (see :mod:`tdeadrc.analysis.margins`, which uses them).
"""

from __future__ import annotations

import math

import numpy as np

from .nyquist import FrequencyFunction, refine_intervals
from .searches import _bisect_replayed, _drive, _minima_search


def complete_lazy(fun: FrequencyFunction, w: np.ndarray, L: np.ndarray, lazy: np.ndarray,
                  delay: float, max_phase_step: float) -> tuple:
    """Refine in full the lazy intervals where the margins need the full grid.

    Those where ``min |1 + L|`` may come within 5 % of the grid's least value
    (:func:`stability_margin` searches around every such grid point: ``|L|`` inside a lazy
    interval is below 1.25 times its larger end, four samples within ``max_log_step``),
    so that those points and their neighbours are the full refinement's; and those whose
    crossings of the negative real axis do not bracket as the delay predicts
    (:func:`lazy_phase_brackets`).

    Returns
    -------
    (w, L, lazy, brackets) : the grid, the response and the lazy intervals after, and
    :func:`lazy_phase_brackets` on them.
    """
    def expand(idx: np.ndarray) -> None:
        nonlocal w, L, lazy
        wn, Ln = refine_intervals(fun, w, idx, max_phase_step)
        keep = lazy.copy()
        keep[idx] = False
        still = w[:-1][keep] + 1j * w[1:][keep]
        w = np.concatenate([w, wn])
        L = np.concatenate([L, Ln])
        order = np.argsort(w, kind="stable")
        w, L = w[order], L[order]
        lazy = np.isin(w[:-1] + 1j * w[1:], still)

    for _ in range(50):
        dist = np.abs(1.0 + L)
        i = np.flatnonzero(lazy)
        top = np.maximum(np.abs(L[i]), np.abs(L[i + 1]))
        need = i[1.0 - 1.25 * top <= 1.05 * dist.min()]
        if need.size == 0:
            break
        expand(need)
    for _ in range(50):
        zb = lazy_phase_brackets(fun, w, L, lazy, delay)
        if zb[5].size == 0:
            break
        expand(zb[5])
    return w, L, lazy, zb


def lazy_phase_brackets(fun: FrequencyFunction, w: np.ndarray, L: np.ndarray,
                        lazy: np.ndarray, delay: float, width: float = 0.5
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                   np.ndarray]:
    """Brackets of the crossings of the negative real axis inside the lazy intervals of
    :func:`refine_lazy`.

    Across a lazy interval ``[a, b]``, ``∠L`` changes from ``∠L(a)`` by
    ``∠(R_b/R_a) − (b − a)τ`` (``R = L e^{jωτ}``), nearly linearly in ``ω`` (the delay's
    part is linear, the step of ``∠R`` at most ``max_phase_step``, on each of the pieces
    the probes cut it into too): each odd multiple ``θ`` of ``π`` it passes is bracketed by
    the frequencies where the linear phase is ``θ ± width`` [rad], and the bracket is
    checked on the response (``∠(−L)`` changes sign across it, within a quarter turn).

    Returns
    -------
    (lo, hi, g_lo, g_hi, interval) : checked brackets, ``∠(−L)`` at their ends, and the
    index of the lazy interval of each; then ``failed``, the lazy intervals where a
    bracket did not check (to be refined in full), as a sixth element.
    """
    idx = np.flatnonzero(lazy)
    a, b = w[idx], w[idx + 1]
    La, Lb = L[idx], L[idx + 1]
    with np.errstate(all="ignore"):
        fall = (b - a) * delay - np.angle(Lb / La * np.exp(1j * (b - a) * delay))
    phi = np.angle(La)
    # odd multiples θ = π (2k + 1) of π between φ_a and φ_a − fall (ends included: a
    # crossing on a grid point is found from both sides, the same root)
    lo_ph, hi_ph = np.minimum(phi, phi - fall), np.maximum(phi, phi - fall)
    k_lo = np.ceil((lo_ph / math.pi - 1.0) / 2.0)
    k_hi = np.floor((hi_ph / math.pi - 1.0) / 2.0)
    ks = np.maximum(k_hi - k_lo + 1, 0).astype(np.int64)
    rows = np.repeat(np.arange(idx.size), ks)
    if rows.size == 0:
        e = np.zeros(0)
        return e, e, e, e, np.zeros(0, np.int64), np.zeros(0, np.int64)
    first = np.repeat(np.cumsum(ks) - ks, ks)
    down = fall[rows] >= 0.0               # the phase falls across the interval
    sgn = np.where(down, 1.0, -1.0)
    # in order of ω: falling phase meets the larger θ first
    j = np.arange(rows.size) - first
    k = np.where(down, k_hi[rows] - j, k_lo[rows] + j)
    theta = math.pi * (2.0 * k + 1.0)
    fr = np.abs(fall[rows])
    with np.errstate(all="ignore"):
        f_lo = np.where(fr > 0, (phi[rows] - theta - sgn * width) / fall[rows], 0.0)
        f_hi = np.where(fr > 0, (phi[rows] - theta + sgn * width) / fall[rows], 1.0)
    f_lo, f_hi = np.clip(f_lo, 0.0, 1.0), np.clip(f_hi, 0.0, 1.0)
    span = (b - a)[rows]
    lo = np.where(f_lo > 0.0, a[rows] + f_lo * span, a[rows])
    hi = np.where(f_hi < 1.0, a[rows] + f_hi * span, b[rows])
    inner = np.concatenate([lo[f_lo > 0.0], hi[f_hi < 1.0]])
    got = fun(inner) if inner.size else np.zeros(0, complex)
    L_lo = La[rows].copy()
    L_hi = Lb[rows].copy()
    n_lo = int(np.sum(f_lo > 0.0))
    L_lo[f_lo > 0.0] = got[:n_lo]
    L_hi[f_hi < 1.0] = got[n_lo:]
    g_lo, g_hi = np.angle(-L_lo), np.angle(-L_hi)
    # ∠(−L) passes 0 downwards (falling phase) or upwards, within a quarter turn
    ok = ((sgn * g_lo >= 0.0) & (sgn * g_hi <= 0.0) & (np.abs(g_lo) < 0.5 * math.pi)
          & (np.abs(g_hi) < 0.5 * math.pi) & (lo < hi))
    failed = np.unique(idx[rows[~ok]])
    good = ok & ~np.isin(idx[rows], failed)
    return lo[good], hi[good], g_lo[good], g_hi[good], idx[rows[good]], failed


def phase_brackets(w: np.ndarray, L: np.ndarray, where: np.ndarray
                    ) -> tuple[list[float], np.ndarray]:
    """Phase crossovers on the grid intervals marked ``where``: the grid points where
    ``L`` is real and negative, and the intervals over which ``∠(−L)`` changes sign
    (``L`` crossing the negative real axis, within half a turn), to bisect."""
    im = L.imag
    cand = np.flatnonzero((np.sign(im[1:]) != np.sign(im[:-1])) &
                          ((L.real[1:] < 0) | (L.real[:-1] < 0)) & where)
    cand = cand[w[cand] != 0.0]
    wp: list[float] = []
    pb = np.zeros(0, dtype=np.int64)
    if cand.size:
        a, b = np.angle(-L[cand]), np.angle(-L[cand + 1])
        wp.extend(w[cand][a == 0.0].tolist())
        ok = (a != 0.0) & (np.sign(a) != np.sign(b)) & (np.abs(a - b) < math.pi)
        pb = cand[ok]
    return wp, pb


def exact_phase_crossovers(fun: FrequencyFunction, w: np.ndarray, L: np.ndarray, j: int,
                           near: float, max_phase_step: float) -> np.ndarray:
    """The phase crossovers inside the lazy interval ``j`` as the full refinement finds
    them: the interval refined in full, its brackets bisected (replayed from ``near``,
    Brent's root of the one wanted, close to all of them).  Returns their frequencies."""
    ws, Ls = refine_intervals(fun, w, np.array([j]), max_phase_step)
    ws = np.concatenate([[w[j]], ws, [w[j + 1]]])
    Ls = np.concatenate([[L[j]], Ls, [L[j + 1]]])
    on_grid, pb = phase_brackets(ws, Ls, np.ones(ws.size - 1, bool))
    negarg = lambda v: np.angle(-v)  # noqa: E731
    roots = _bisect_replayed(fun, [(negarg, ws[pb], ws[pb + 1], negarg(Ls[pb]),
                                    np.full(pb.size, near))])[0]
    return np.concatenate([np.array(on_grid, float), roots])


def crossover_margins(fun: FrequencyFunction, wc: np.ndarray, wp: np.ndarray) -> tuple:
    """``(wc, pm, dm, wp, L(wp), gm)``: the margins at the gain crossovers ``wc`` and at
    the phase crossovers ``wp`` (those where ``Re L ≤ 0`` kept), from one evaluation."""
    Lcp = fun(np.concatenate([wc, wp])) if wc.size + wp.size else np.zeros(0, complex)
    Lc, Lp = Lcp[:wc.size], Lcp[wc.size:]
    pm = np.remainder(np.angle(Lc, deg=True), 360.0) - 180.0
    dm = np.remainder(pm, 360.0) * (math.pi / 180.0) / wc if wc.size else np.zeros(0)
    keep = Lp.real <= 0.0
    wp, Lp = wp[keep], Lp[keep]
    with np.errstate(divide="ignore"):
        gm = -20.0 * np.log10(np.abs(Lp))
    return wc, pm, dm, wp, Lp, gm


def stability_margin(fun: FrequencyFunction, w: np.ndarray, L: np.ndarray
                     ) -> tuple[float, float]:
    """``(min |1 + L|, ω [rad/s] where)``, every competitive grid minimum refined.

    Each grid point not above its neighbours and within 5 % of the grid minimum (the
    refined grid resolves ``|1 + L|`` far better than that) is refined by bounded scalar
    minimisation between its neighbours (SciPy's ``minimize_scalar(method="bounded")``,
    run for all of them together by :func:`~tdeadrc.analysis.searches._bounded_minima`);
    a range end counts with its one neighbour.
    """
    return _drive(fun, stability_margin_search(w, L))[0]


def stability_margin_search(w: np.ndarray, L: np.ndarray):
    """:func:`stability_margin` as a search of
    :func:`~tdeadrc.analysis.searches._drive` (run beside other searches of the same
    response)."""
    dist = np.abs(1.0 + L)
    n = dist.size
    best = int(np.argmin(dist))
    sm, w_sm = float(dist[best]), float(w[best])
    if n < 3:
        return sm, w_sm
    left = np.concatenate([[np.inf], dist[:-1]])
    right = np.concatenate([dist[1:], [np.inf]])
    cand = np.flatnonzero((dist <= left) & (dist <= right) & (dist <= 1.05 * sm))
    bounds = [(float(w[max(i - 1, 0)]), float(w[min(i + 1, n - 1)])) for i in cand]
    # xatol far below the sqrt(eps)·ω resolution Brent's method stops at anyway
    found = yield from _minima_search(lambda v: np.abs(1.0 + v), bounds,
                                      [1e-14 * max(hi, 1e-300) for _, hi in bounds], 500)
    for x, fx in found:
        if fx < sm:
            sm, w_sm = float(fx), float(x)
    return sm, w_sm
