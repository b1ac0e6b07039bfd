"""Step-response performance indices (Section 4 of the paper; SPEC §13).

All functions take uniformly sampled signals (``y[k] = y(k dt)``) and are compiled, so the
batch runner evaluates exactly the same code as a single run.  A response that never
reaches a level, or never settles, gives ``nan``; callers turn that into "not reached".
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit, jit_loop


@jit
def _window(n: int, dt: float, t0: float, t1: float) -> tuple[int, int]:
    k0 = max(0, int(math.ceil(t0 / dt - 1e-9)))
    k1 = min(n - 1, int(math.floor(t1 / dt + 1e-9)))
    return k0, k1


@jit_loop
def _integrals(y: np.ndarray, ref: np.ndarray, dt: float, t0: float,
               t1: float) -> tuple[float, float, float]:
    # composite trapezoid rule for ITAE, IAE and ISE in one pass over the window; called,
    # not inlined (metric_vector calls it twice: one compiled copy compiles quicker)
    k0, k1 = _window(y.shape[0], dt, t0, t1)
    if k1 <= k0:
        return 0.0, 0.0, 0.0
    e0 = ref[k0] - y[k0]
    e1 = ref[k1] - y[k1]
    s_t = 0.5 * (k0 * dt * abs(e0) + k1 * dt * abs(e1))
    s_a = 0.5 * (abs(e0) + abs(e1))
    s_s = 0.5 * (e0 * e0 + e1 * e1)
    for k in range(k0 + 1, k1):
        e = ref[k] - y[k]
        a = abs(e)
        s_t += k * dt * a
        s_a += a
        s_s += e * e
    return s_t * dt, s_a * dt, s_s * dt


@jit
def itae(y: np.ndarray, ref: np.ndarray, dt: float, t0: float, t1: float) -> float:
    """ITAE ``∫ t |r − y| dt`` over ``[t0, t1]`` [s²·unit], trapezoid rule on the grid."""
    return _integrals(y, ref, dt, t0, t1)[0]


@jit
def iae(y: np.ndarray, ref: np.ndarray, dt: float, t0: float, t1: float) -> float:
    """IAE ``∫ |r − y| dt`` over ``[t0, t1]`` [s·unit], trapezoid rule."""
    return _integrals(y, ref, dt, t0, t1)[1]


@jit
def ise(y: np.ndarray, ref: np.ndarray, dt: float, t0: float, t1: float) -> float:
    """ISE ``∫ (r − y)² dt`` over ``[t0, t1]`` [s·unit²], trapezoid rule."""
    return _integrals(y, ref, dt, t0, t1)[2]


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
def overshoot(y: np.ndarray, dt: float, final: float, t0: float, t1: float,
              reach: float = 0.02) -> float:
    """Peak overshoot ``(max y − final)/|final| · 100`` [%] over ``[t0, t1]``.

    Measured in the direction of the step (a downward step overshoots below ``final``).
    A peak below ``final`` by at most ``reach·|final|`` reached the set point without
    overshooting: 0 (``reach`` is the settling band, ``metrics.band``, 2 % by default, in
    :func:`metric_vector`: a response that settles in the band from below has no
    overshoot).  A peak further short never reached the set point in the window: ``nan``
    ("not reached"), never a negative overshoot.
    """
    sgn = 1.0 if final > 0.0 else -1.0
    k0, k1 = _window(y.shape[0], dt, t0, t1)
    peak = -math.inf
    for k in range(k0, k1 + 1):
        if sgn * y[k] > peak:
            peak = sgn * y[k]
    rel = (peak - abs(final)) / abs(final)
    if rel >= 0.0:
        return rel * 100.0
    if rel >= -reach:
        return 0.0
    return math.nan


@jit
def steady_state_error(y: np.ndarray, ref: np.ndarray, dt: float, t0: float,
                       t1: float) -> float:
    """Steady-state error: the mean of ``|r_k − y_k|`` over the samples ``k dt`` in
    ``[t0, t1]`` [unit]; ``nan`` when the window holds no sample."""
    k0, k1 = _window(y.shape[0], dt, t0, t1)
    if k1 < k0:
        return math.nan
    s = 0.0
    for k in range(k0, k1 + 1):
        s += abs(ref[k] - y[k])
    return s / (k1 - k0 + 1)


#: order of the entries written by :func:`metric_vector` (the windowed indices follow)
BASE_METRICS = ("itae", "iae", "ise", "rise_time", "settling_time", "sse")
#: entries of :data:`BASE_METRICS` that only a single move (step, trapezoid, S-curve, ramp
#: to a hold) has; ``nan`` (``None`` in results) for the other references
MOVE_METRICS = ("rise_time", "settling_time")

#: layout of the settings vector of :func:`metric_vector`
M_HORIZON = 0          # integrals over [0, horizon] [s]
M_FINAL = 1            # final (reference) value of the step
M_BAND = 2             # settling band, fraction of |final|
M_SETTLE_FROM = 3      # settling looks at t >= this [s]
M_RISE_LOW = 4         # rise-time levels, fractions of final
M_RISE_HIGH = 5
M_SETTLE_TO_FINAL = 6  # 1: settle around the last sample of y instead of final
M_SS_T0 = 7            # steady-state error window [t0, t1] [s]
M_SS_T1 = 8
M_SINGLE_MOVE = 9      # 1: the reference is one move from 0 to final (rise, settling and
                       # overshoot apply); 0: they are nan
NM = 10

#: kinds of a row ``(t0, t1, kind)`` of the windows of :func:`metric_vector`
W_OVERSHOOT = 0
W_ITAE = 1
W_IAE = 2
W_ISE = 3


@jit_loop
def metric_vector(y: np.ndarray, ref: np.ndarray, dt: float, settings: np.ndarray,
                  windows: np.ndarray, out: np.ndarray) -> None:
    """Every index of one run into ``out``: :data:`BASE_METRICS`, then one entry per row
    ``(t0, t1, kind)`` of ``windows``: the overshoot (``kind`` :data:`W_OVERSHOOT`) or the
    ITAE, IAE or ISE over ``[t0, t1]`` (:data:`W_ITAE`, :data:`W_IAE`, :data:`W_ISE`).
    Used by single runs and batches alike.

    ``settings`` is laid out as the ``M_*`` indices of this module.  Rise time, settling
    time and overshoot are measured around the reference's final value ``M_FINAL`` and
    only for a single move (``M_SINGLE_MOVE``); for a staircase, a sine, a table or an
    endless ramp they are ``nan``: there is no one level to rise to.  ``sse`` is
    :func:`steady_state_error` over ``[M_SS_T0, M_SS_T1]``.  ``ref`` may be longer than
    ``y`` (it then carries the profile's derivatives after its first ``len(y)`` samples).

    The three integrals share one pass; rise and settling times stop scanning as soon as
    they have their answer.  Equal bit for bit to calling the functions one by one.
    """
    final = settings[M_FINAL]
    move = settings[M_SINGLE_MOVE] != 0.0
    out[0], out[1], out[2] = _integrals(y, ref, dt, 0.0, settings[M_HORIZON])
    if move:
        out[3] = rise_time(y, dt, final, settings[M_RISE_LOW], settings[M_RISE_HIGH])
        settle = y[y.shape[0] - 1] if settings[M_SETTLE_TO_FINAL] != 0.0 else final
        out[4] = settling_time(y, dt, settle, settings[M_BAND], settings[M_SETTLE_FROM])
    else:
        out[3] = math.nan
        out[4] = math.nan
    out[5] = steady_state_error(y, ref, dt, settings[M_SS_T0], settings[M_SS_T1])
    nb = 6
    for i in range(windows.shape[0]):
        kind = int(windows[i, 2])
        if kind == W_OVERSHOOT:
            out[nb + i] = overshoot(y, dt, final, windows[i, 0], windows[i, 1],
                                    settings[M_BAND]) if move else math.nan
        else:
            # ITAE keeps t measured from 0, as over the whole run
            out[nb + i] = _integrals(y, ref, dt, windows[i, 0], windows[i, 1])[kind - 1]


def improvement(p0: float | None, p1: float | None) -> float | None:
    """Improvement index ``P_i = (P0 − P1)/P0 · 100`` [%] (Eq. 23); ``None`` if undefined."""
    if p0 is None or p1 is None or not np.isfinite(p0) or not np.isfinite(p1) or p0 == 0:
        return None
    return (p0 - p1) / p0 * 100.0
