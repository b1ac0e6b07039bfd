"""Root and minimum searches on a frequency response, many at once.

Bisection of sign changes (:func:`_bisect_shared`), Brent's root finder
(:func:`_brentq_lockstep`) and SciPy's bounded Brent minimisation (:func:`_bounded_minima`),
each run for all its brackets together, so that the vectorised response is called once per
step for every search still open rather than once per point: on the dozen or so brackets of
a loop a call costs mostly its fixed overhead.  Used by :mod:`tdeadrc.analysis.margins`.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

#: a frequency response ``ω [rad/s] -> L(jω)`` evaluated on a 1-D array
FrequencyFunction = Callable[[np.ndarray], np.ndarray]


def _drive(fun: FrequencyFunction, *searches) -> list:
    """Run searches together, one call of ``fun`` per round for all of them.

    A search is a generator that yields the frequencies it needs (a 1-D array, possibly
    empty), is sent ``fun`` at them and returns its result; each round the requests of
    every search still running are evaluated in one call (``fun`` evaluates each point on
    its own, so a search sees the values it would see alone).  Returns the results in
    the order of the searches.
    """
    out: list = [None] * len(searches)
    asks: dict[int, np.ndarray] = {}
    for k, search in enumerate(searches):
        try:
            asks[k] = np.asarray(next(search), float).reshape(-1)
        except StopIteration as stop:
            out[k] = stop.value
    while asks:
        keys = list(asks)
        sizes = [asks[k].size for k in keys]
        x = np.concatenate([asks[k] for k in keys])
        vals = fun(x) if x.size else np.zeros(0, complex)
        for k, part in zip(keys, np.split(vals, np.cumsum(sizes)[:-1])):
            try:
                asks[k] = np.asarray(searches[k].send(part), float).reshape(-1)
            except StopIteration as stop:
                out[k] = stop.value
                del asks[k]
    return out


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
    return _drive(fun, _bisect_search(sets, max_iter))[0]


def _bisect_search(sets: list[tuple], max_iter: int = 80):
    """:func:`_bisect_shared` as a search of :func:`_drive`."""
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
            got = (yield np.concatenate([mid[need], 0.5 * (lo[need] + mid[need]),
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
    return _drive(f, _minima_search(lambda v: v, bounds, xatol, maxiter))[0]


def _minima_search(f_of: Callable[[np.ndarray], np.ndarray], bounds: list[tuple[float, float]],
                   xatol: list[float], maxiter: int):
    """:func:`_bounded_minima` as a search of :func:`_drive`, minimising ``f_of`` of the
    values it is sent."""
    gens = [_brent_bounded(lo, hi, tol, maxiter) for (lo, hi), tol in zip(bounds, xatol)]
    xs = [next(g) for g in gens]
    out: list = [None] * len(gens)
    active = list(range(len(gens)))
    while active:
        vals = f_of((yield np.array([xs[i] for i in active], float)))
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


def _brentq_lockstep(g: Callable[[np.ndarray, np.ndarray], np.ndarray], lo: np.ndarray,
                     hi: np.ndarray,
                     g_lo: np.ndarray, g_hi: np.ndarray, xtol: float = 0.0,
                     rtol: float = 4 * 2.220446049250313e-16, maxiter: int = 100
                     ) -> np.ndarray:
    """A root of the real function ``g`` in each bracket ``[lo_i, hi_i]``, all searched together.

    Each search is :func:`_brentq`, the arithmetic of SciPy's ``brentq`` (Brent's 1973
    ``zeroin``: inverse quadratic interpolation, secant and bisection steps, the bracket
    kept), stopping when the bracket is below ``xtol + rtol·|x|`` (SciPy's smallest
    ``rtol``, ``4 eps``, by default: the root is within a few units in the last place of
    a sign change of ``g``).  ``g(x, i)`` (vectorised, each point on its own; ``i`` the
    brackets the points ``x`` belong to) is called once per step for every search still
    open.  ``g_lo``, ``g_hi`` are ``g`` at the bracket ends (of opposite signs or zero),
    which the caller has.  Tests check each search against ``brentq``.
    """
    return _drive(lambda x: x, _brentq_search(g, lo, hi, g_lo, g_hi, xtol, rtol,
                                              maxiter))[0]


def _brentq_search(g: Callable[[np.ndarray, np.ndarray], np.ndarray], lo: np.ndarray,
                   hi: np.ndarray, g_lo: np.ndarray, g_hi: np.ndarray, xtol: float = 0.0,
                   rtol: float = 4 * 2.220446049250313e-16, maxiter: int = 100):
    """:func:`_brentq_lockstep` as a search of :func:`_drive`: ``g(v, i)`` maps the values
    ``v`` it is sent (at the points of brackets ``i``) to the function whose roots it
    finds."""
    gens = [_brentq(float(a), float(b), float(fa), float(fb), xtol, rtol, maxiter)
            for a, b, fa, fb in zip(lo, hi, g_lo, g_hi)]
    out = np.zeros(len(gens))
    xs: dict[int, float] = {}
    for i, gen in enumerate(gens):
        try:
            xs[i] = next(gen)
        except StopIteration as stop:
            out[i] = stop.value
    while xs:
        idx = list(xs)
        vals = g((yield np.array([xs[i] for i in idx], float)), np.array(idx, np.int64))
        for i, v in zip(idx, vals):
            try:
                xs[i] = gens[i].send(float(v))
            except StopIteration as stop:
                out[i] = stop.value
                del xs[i]
    return out


def _brentq(xa: float, xb: float, fa: float, fb: float, xtol: float, rtol: float,
            maxiter: int):
    """Brent's root finder on ``[xa, xb]`` as a generator (yields ``x``, is sent ``g(x)``,
    returns the root): the steps of SciPy's ``brentq`` (``scipy/optimize/Zeros/brentq.c``)
    with the function values at the two ends given."""
    xpre, xcur, fpre, fcur = xa, xb, fa, fb
    xblk = fblk = spre = scur = 0.0
    if fpre == 0.0:
        return xpre
    if fcur == 0.0:
        return xcur
    for _ in range(maxiter):
        if fpre != 0.0 and fcur != 0.0 and (math.copysign(1.0, fpre)
                                            != math.copysign(1.0, fcur)):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2.0
        sbis = (xblk - xcur) / 2.0
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:        # interpolate (secant)
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:                   # extrapolate (inverse quadratic)
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2.0 * abs(stry) < min(abs(spre), 3.0 * abs(sbis) - delta):
                spre, scur = scur, stry     # a good short step
            else:
                spre = scur = sbis          # bisect
        else:
            spre = scur = sbis              # bisect
        xpre, fpre = xcur, fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0 else -delta
        fcur = yield xcur
    return xcur


def _bisect_replayed(fun: FrequencyFunction, sets: list[tuple], max_iter: int = 80,
                     depth: int = 5, rel: float = 1e-13) -> list[np.ndarray]:
    """The roots :func:`_bisect_shared` finds, bit for bit, from fewer calls of ``fun``,
    given a close root in each bracket.

    Each set ``(g, lo, hi, g_lo, near)`` is one of :func:`_bisect_shared`'s with ``near``, a
    root of ``g(fun(ω))`` close to which each bracket's lies (Brent's, say).  Bisection's
    path is fixed by the signs of ``g`` at its midpoints.  Where a midpoint is farther than
    ``rel·|near|`` from ``near`` its sign is the side it lies on (for a simple root); the
    path is followed on that prediction (the same floating-point midpoints
    ``0.5 (lo + hi)``) until the bracket is that narrow, then ``g`` is evaluated on every
    midpoint the next ``depth`` steps can reach, one call for all brackets of all sets,
    until each bracket closes.  The predicted signs are evaluated in the first of those
    calls and checked: a bracket where one is wrong (another root in it) is bisected by
    :func:`_bisect_shared` from scratch.  So the result is :func:`_bisect_shared`'s always;
    the premise only decides how many calls it takes.
    """
    return _drive(fun, _replay_search(sets, max_iter, depth, rel))[0]


def _replay_search(sets: list[tuple], max_iter: int = 80, depth: int = 5,
                   rel: float = 1e-13):
    """:func:`_bisect_replayed` as a search of :func:`_drive`."""
    gs = [x[0] for x in sets]
    lo = [np.asarray(x[1], float).reshape(-1) for x in sets]
    hi = [np.asarray(x[2], float).reshape(-1) for x in sets]
    g_lo = [np.asarray(x[3], float).reshape(-1) for x in sets]
    near = [np.asarray(x[4], float).reshape(-1) for x in sets]
    # every bracket as (set, index); its state [lo, hi, halvings done, closed]
    keys = [(k, i) for k in range(len(sets)) for i in range(lo[k].size)]
    state = {}
    predicted: list[tuple[tuple[int, int], float, bool]] = []
    for key in keys:
        k, i = key
        a, b, r = float(lo[k][i]), float(hi[k][i]), float(near[k][i])
        tol = rel * abs(r)
        it = 0
        closed = False
        while it < max_iter:
            mid = 0.5 * (a + b)
            if not (a < mid < b):
                closed = True
                break
            if mid < r - tol:
                predicted.append((key, mid, True))
                a = mid
            elif mid > r + tol:
                predicted.append((key, mid, False))
                b = mid
            else:
                break
            it += 1
        state[key] = [a, b, it, closed or it >= max_iter]
    side = {key: np.sign(g_lo[key[0]][key[1]]) for key in keys}
    fallback: set = set()
    first = True
    while keys:
        open_ = [key for key in keys if not state[key][3] and key not in fallback]
        if not open_ and not first:
            break
        trees = {}
        pts: list[float] = []
        owner: list[int] = []
        for key in open_:
            a, b = state[key][0], state[key][1]
            level = [(a, b)]
            nodes = []
            for _ in range(depth):
                nxt = []
                for x, y in level:
                    m = 0.5 * (x + y)
                    nodes.append(m)
                    nxt += [(x, m), (m, y)]
                level = nxt
            trees[key] = len(pts)
            pts += nodes
            owner += [key[0]] * len(nodes)
        base = len(pts)
        if first:
            pts += [m for _, m, _ in predicted]
            owner += [key[0] for key, _, _ in predicted]
        if not pts:
            break
        v_all = yield np.array(pts, float)
        own = np.array(owner)
        vals = np.zeros(len(pts))
        for k, g in enumerate(gs):
            sel = own == k
            if sel.any():
                vals[sel] = g(v_all[sel])
        if first:
            for j, (key, m, right) in enumerate(predicted):
                v = vals[base + j]
                if v == 0.0 or (np.sign(v) == side[key]) != right:
                    fallback.add(key)
            first = False
        for key in open_:
            if key in fallback:
                continue
            start = trees[key]
            a, b, it, _ = state[key]
            node = 0                # breadth-first index in this call's tree
            for _ in range(depth):
                if it >= max_iter:
                    state[key][3] = True
                    break
                m = 0.5 * (a + b)
                if not (a < m < b):
                    state[key][3] = True
                    break
                v = vals[start + node]
                it += 1
                if v == 0.0:
                    a = b = m
                    state[key][3] = True
                    break
                if np.sign(v) == side[key]:
                    a, node = m, 2 * node + 2
                else:
                    b, node = m, 2 * node + 1
            state[key][0], state[key][1], state[key][2] = a, b, it
            if it >= max_iter:
                state[key][3] = True
    out = [np.array([0.5 * (state[(k, i)][0] + state[(k, i)][1])
                     for i in range(lo[k].size)], float) for k in range(len(sets))]
    if fallback:
        redo = []
        for k in range(len(sets)):
            idx = np.array(sorted(i for kk, i in fallback if kk == k), np.int64)
            redo.append((gs[k], lo[k][idx], hi[k][idx], g_lo[k][idx]))
        again = yield from _bisect_search(redo, max_iter)
        for k in range(len(sets)):
            idx = np.array(sorted(i for kk, i in fallback if kk == k), np.int64)
            if idx.size:
                out[k][idx] = again[k]
    return out
