"""Step-response performance indices (Section 4 of the paper; SPEC §13).

All functions take uniformly sampled signals (``y[k] = y(k dt)``) and are compiled, so the
batch runner evaluates exactly the same code as a single run.  A response that never
reaches a level, or never settles, gives ``nan``; callers turn that into "not reached".
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit


@jit
def _window(n: int, dt: float, t0: float, t1: float) -> tuple[int, int]:
    k0 = max(0, int(math.ceil(t0 / dt - 1e-9)))
    k1 = min(n - 1, int(math.floor(t1 / dt + 1e-9)))
    return k0, k1


@jit
def itae(y: np.ndarray, ref: np.ndarray, dt: float, t0: float, t1: float) -> float:
    """ITAE ``∫ t |r − y| dt`` over ``[t0, t1]`` [s²·unit], trapezoid rule on the grid."""
    k0, k1 = _window(y.shape[0], dt, t0, t1)
    acc = 0.0
    for k in range(k0, k1):
        f0 = k * dt * abs(ref[k] - y[k])
        f1 = (k + 1) * dt * abs(ref[k + 1] - y[k + 1])
        acc += 0.5 * (f0 + f1) * dt
    return acc


@jit
def iae(y: np.ndarray, ref: np.ndarray, dt: float, t0: float, t1: float) -> float:
    """IAE ``∫ |r − y| dt`` over ``[t0, t1]`` [s·unit], trapezoid rule."""
    k0, k1 = _window(y.shape[0], dt, t0, t1)
    acc = 0.0
    for k in range(k0, k1):
        acc += 0.5 * (abs(ref[k] - y[k]) + abs(ref[k + 1] - y[k + 1])) * dt
    return acc


@jit
def ise(y: np.ndarray, ref: np.ndarray, dt: float, t0: float, t1: float) -> float:
    """ISE ``∫ (r − y)² dt`` over ``[t0, t1]`` [s·unit²], trapezoid rule."""
    k0, k1 = _window(y.shape[0], dt, t0, t1)
    acc = 0.0
    for k in range(k0, k1):
        a = ref[k] - y[k]
        b = ref[k + 1] - y[k + 1]
        acc += 0.5 * (a * a + b * b) * dt
    return acc


@jit
def _first_crossing(y: np.ndarray, dt: float, level: float, sgn: float, k_from: int) -> float:
    # first crossing of `level` in the direction of the step, linearly interpolated
    for k in range(k_from, y.shape[0]):
        if sgn * y[k] >= sgn * level:
            if k == 0 or sgn * y[k - 1] >= sgn * level:
                return k * dt
            frac = (level - y[k - 1]) / (y[k] - y[k - 1])
            return (k - 1 + frac) * dt
    return math.nan


@jit
def rise_time(y: np.ndarray, dt: float, final: float, low: float, high: float) -> float:
    """Time from the first crossing of ``low·final`` to the first crossing of ``high·final`` [s].

    Crossing instants are interpolated linearly between samples; a negative ``final`` (a
    downward step) is measured the same way.  ``nan`` if a level is never reached.
    """
    sgn = 1.0 if final > 0.0 else -1.0
    t_lo = _first_crossing(y, dt, low * final, sgn, 0)
    if math.isnan(t_lo):
        return math.nan
    t_hi = _first_crossing(y, dt, high * final, sgn, int(t_lo / dt))
    return t_hi - t_lo


@jit
def settling_time(y: np.ndarray, dt: float, final: float, band: float, t0: float) -> float:
    """Last instant the response enters the band ``|y − final| ≤ band·|final|`` for good [s].

    Looks at ``t ≥ t0`` only.  Returns ``t0`` if it never leaves the band and ``nan`` if
    the last sample is outside it (not settled).  The entry instant is interpolated.
    """
    n = y.shape[0]
    tol = band * abs(final)
    k0 = max(0, int(math.ceil(t0 / dt - 1e-9)))
    if abs(y[n - 1] - final) > tol:
        return math.nan
    last_out = -1
    for k in range(n - 1, k0 - 1, -1):
        if abs(y[k] - final) > tol:
            last_out = k
            break
    if last_out < 0:
        return k0 * dt
    a = abs(y[last_out] - final) - tol
    b = abs(y[last_out + 1] - final) - tol
    frac = a / (a - b) if a != b else 1.0
    return (last_out + frac) * dt


@jit
def overshoot(y: np.ndarray, dt: float, final: float, t0: float, t1: float) -> float:
    """Peak overshoot ``(max y − final)/|final| · 100`` [%] over ``[t0, t1]``.

    Measured in the direction of the step (a downward step overshoots below ``final``).
    Negative when the response stays short of ``final`` in the window.
    """
    sgn = 1.0 if final > 0.0 else -1.0
    k0, k1 = _window(y.shape[0], dt, t0, t1)
    peak = -math.inf
    for k in range(k0, k1 + 1):
        if sgn * y[k] > peak:
            peak = sgn * y[k]
    return (peak - abs(final)) / abs(final) * 100.0


#: order of the entries written by :func:`metric_vector` (overshoot windows follow)
BASE_METRICS = ("itae", "iae", "ise", "rise_time", "settling_time")


@jit
def _interp_crossing(y: np.ndarray, dt: float, level: float, k: int) -> float:
    # same arithmetic as _first_crossing once the crossing sample k is known
    if k == 0:
        return 0.0
    frac = (level - y[k - 1]) / (y[k] - y[k - 1])
    return (k - 1 + frac) * dt


@jit
def metric_vector(y: np.ndarray, ref: np.ndarray, dt: float, horizon: float, final: float,
                  band: float, settle_from: float, rise_low: float, rise_high: float,
                  windows: np.ndarray, out: np.ndarray) -> None:
    """Every index of one run into ``out``: :data:`BASE_METRICS`, then one overshoot per
    row ``(t0, t1)`` of ``windows``.  Used by single runs and batches alike.

    One pass over the samples instead of one per index (the batch runner spends a sixth of
    its time here otherwise); the result equals :func:`itae`, :func:`iae`, :func:`ise`,
    :func:`rise_time`, :func:`settling_time` and :func:`overshoot` bit for bit.
    """
    n = y.shape[0]
    k0, k1 = _window(n, dt, 0.0, horizon)
    sgn = 1.0 if final > 0.0 else -1.0
    lo = rise_low * final
    hi = rise_high * final
    tol = band * abs(final)
    ks = max(0, int(math.ceil(settle_from / dt - 1e-9)))
    W = windows.shape[0]
    wk0 = np.empty(W, dtype=np.int64)
    wk1 = np.empty(W, dtype=np.int64)
    for i in range(W):
        out[5 + i] = -math.inf
        wk0[i], wk1[i] = _window(n, dt, windows[i, 0], windows[i, 1])
    a_itae = 0.0
    a_iae = 0.0
    a_ise = 0.0
    k_lo = -1
    k_hi = -1
    last_out = -1
    for k in range(n):
        yk = y[k]
        if k0 <= k < k1:
            e0 = ref[k] - yk
            e1 = ref[k + 1] - y[k + 1]
            a_itae += 0.5 * (k * dt * abs(e0) + (k + 1) * dt * abs(e1)) * dt
            a_iae += 0.5 * (abs(e0) + abs(e1)) * dt
            a_ise += 0.5 * (e0 * e0 + e1 * e1) * dt
        if k_lo < 0 and sgn * yk >= sgn * lo:
            k_lo = k
        if k_hi < 0 and sgn * yk >= sgn * hi:
            k_hi = k
        if k >= ks and abs(yk - final) > tol:
            last_out = k
        for i in range(W):
            if wk0[i] <= k <= wk1[i] and sgn * yk > out[5 + i]:
                out[5 + i] = sgn * yk
    out[0] = a_itae
    out[1] = a_iae
    out[2] = a_ise
    if k_lo < 0:
        out[3] = math.nan
    else:
        t_lo = _interp_crossing(y, dt, lo, k_lo)
        out[3] = math.nan if k_hi < 0 else _interp_crossing(y, dt, hi, k_hi) - t_lo
    if abs(y[n - 1] - final) > tol:
        out[4] = math.nan
    elif last_out < 0:
        out[4] = ks * dt
    else:
        a = abs(y[last_out] - final) - tol
        b = abs(y[last_out + 1] - final) - tol
        frac = a / (a - b) if a != b else 1.0
        out[4] = (last_out + frac) * dt
    for i in range(W):
        out[5 + i] = (out[5 + i] - abs(final)) / abs(final) * 100.0


def improvement(p0: float | None, p1: float | None) -> float | None:
    """Improvement index ``P_i = (P0 − P1)/P0 · 100`` [%] (Eq. 23); ``None`` if undefined."""
    if p0 is None or p1 is None or not np.isfinite(p0) or not np.isfinite(p1) or p0 == 0:
        return None
    return (p0 - p1) / p0 * 100.0
