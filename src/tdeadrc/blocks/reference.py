"""Reference profiles: time-only signals ``r(t)`` and, where they have one in closed form,
their derivatives ``dr/dt`` and ``d²r/dt²``.

Like the disturbance signals of :mod:`tdeadrc.blocks.disturbance`, a reference depends on
time only, so it is sampled on the run's grid before the loop starts.  Every function here
returns three arrays ``(r, dr, ddr)`` of the grid's shape; the derivatives are what the
controller is fed instead of the tracking differentiator's when
``reference.derivatives = "profile"`` (the jumps of a step have no finite derivative:
their ``dr`` and ``ddr`` are 0).

Kinds (every profile starts from 0 before its first instant, as the plant starts at rest):

=============  ==========================================================================
``step``       ``amplitude`` from ``t_start`` on
``steps``      level ``v_i`` from ``t_i`` to ``t_{i+1}`` (a staircase)
``ramp``       ``slope · (t − t_start)`` from ``t_start`` until ``t_stop``, then held
``trapezoid``  a move to ``target`` with velocity at most ``v_max`` and acceleration at
               most ``a_max`` (constant acceleration, cruise, constant deceleration)
``s-curve``    the same move with jerk at most ``j_max`` as well (seven segments of
               constant jerk: velocity and acceleration are continuous)
``sine``       ``offset + amplitude · sin(2π f (t − t_start) + phase)`` from ``t_start`` on
``table``      linear interpolation of ``(t_i, r_i)``, held before the first and after
               the last point (:func:`numpy.interp`); ``dr`` is each segment's slope
=============  ==========================================================================
"""

from __future__ import annotations

import math

import numpy as np


def step_profile(t: np.ndarray, amplitude: float, t_start: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``amplitude`` for ``t >= t_start``, 0 before."""
    r = np.where(t >= t_start, amplitude, 0.0)
    z = np.zeros_like(t)
    return r, z, z.copy()


def steps_profile(t: np.ndarray, times, values) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Staircase: ``values[i]`` on ``[times[i], times[i+1])``, 0 before ``times[0]``.

    ``times`` must increase strictly (checked by the configuration).
    """
    times = np.asarray(times, float)
    values = np.asarray(values, float)
    idx = np.searchsorted(times, t, side="right") - 1
    r = np.where(idx >= 0, values[np.clip(idx, 0, None)], 0.0)
    z = np.zeros_like(t)
    return r, z, z.copy()


def ramp_profile(t: np.ndarray, slope: float, t_start: float, t_stop: float = math.inf
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``slope · (t − t_start)`` on ``[t_start, t_stop)`` [unit/s · s], 0 before, held after."""
    tau = np.clip(t, t_start, t_stop) - t_start
    r = slope * tau
    dr = np.where((t >= t_start) & (t < t_stop), slope, 0.0)
    return r, dr, np.zeros_like(t)


def motion_segments(target: float, v_max: float, a_max: float, j_max: float | None = None
                    ) -> list[tuple[float, float]]:
    """Segments ``(duration [s], jerk or acceleration)`` of a rest-to-rest move over
    ``|target|``.

    Without ``j_max`` (trapezoid) the second entry is the acceleration of each of the three
    segments (accelerate, cruise, decelerate); the peak velocity is ``v_max`` when the
    move is long enough (``|target| ≥ v_max²/a_max``), else ``√(|target| a_max)`` (a
    triangle).  With ``j_max`` (S-curve) it is the jerk of each of seven segments; the
    peak acceleration is ``a_max`` or ``√(v_p j_max)`` when the velocity ``v_p`` is reached
    before ``a_max`` is, and the peak velocity ``v_p`` is ``v_max`` or the largest one the
    distance allows: ``v_p²/a + v_p a/j = D`` (acceleration limit reached) or
    ``2 v_p^{3/2}/√j = D`` (not reached).
    """
    D = abs(target)
    if j_max is None:
        vp = v_max if D >= v_max * v_max / a_max else math.sqrt(D * a_max)
        ta = vp / a_max
        tc = D / vp - ta if vp > 0 else 0.0
        return [(ta, a_max), (max(tc, 0.0), 0.0), (ta, -a_max)]
    a, j = a_max, j_max

    def accel_time(v):   # (Tj, Ta): jerk time and whole acceleration time to reach v
        if v * j >= a * a:
            return a / j, v / a + a / j
        tj = math.sqrt(v / j)
        return tj, 2.0 * tj

    vp = v_max
    tj, ta = accel_time(vp)
    if vp * ta > D:   # the cruise velocity is not reached: the largest vp that fits
        vp = 0.5 * a * (-a / j + math.sqrt((a / j) ** 2 + 4.0 * D / a))
        if vp * j < a * a:
            vp = (0.5 * D * math.sqrt(j)) ** (2.0 / 3.0)
        tj, ta = accel_time(vp)
    tv = D / vp - ta if vp > 0 else 0.0
    tconst = max(ta - 2.0 * tj, 0.0)
    return [(tj, j), (tconst, 0.0), (tj, -j), (max(tv, 0.0), 0.0), (tj, -j), (tconst, 0.0),
            (tj, j)]


def motion_profile(t: np.ndarray, target: float, v_max: float, a_max: float,
                   t_start: float = 0.0, j_max: float | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest-to-rest move from 0 to ``target`` starting at ``t_start`` (trapezoid without
    ``j_max``, S-curve with it); ``r`` is exactly ``target`` once the move has ended.

    Each segment is a polynomial in ``τ = t − t_seg`` continued from the position,
    velocity and acceleration at its start: ``p + v τ + a τ²/2 + j τ³/6``.
    """
    sgn = 1.0 if target >= 0.0 else -1.0
    segs = motion_segments(target, v_max, a_max, j_max)
    r = np.zeros_like(t)
    dr = np.zeros_like(t)
    ddr = np.zeros_like(t)
    p = v = acc = 0.0
    t0 = t_start
    for dur, c in segs:
        jerk, a_seg = (c, None) if j_max is not None else (0.0, c)
        if a_seg is not None:
            acc = a_seg
        if dur <= 0.0:
            continue
        m = (t >= t0) & (t < t0 + dur)
        tau = t[m] - t0
        r[m] = p + v * tau + acc * tau ** 2 / 2.0 + jerk * tau ** 3 / 6.0
        dr[m] = v + acc * tau + jerk * tau ** 2 / 2.0
        ddr[m] = acc + jerk * tau
        p, v, acc = (p + v * dur + acc * dur ** 2 / 2.0 + jerk * dur ** 3 / 6.0,
                     v + acc * dur + jerk * dur ** 2 / 2.0, acc + jerk * dur)
        t0 += dur
    r[t >= t0] = abs(target)
    return sgn * r, sgn * dr, sgn * ddr


def motion_duration(target: float, v_max: float, a_max: float,
                    j_max: float | None = None) -> float:
    """Duration of the move of :func:`motion_profile` [s]."""
    return float(sum(d for d, _ in motion_segments(target, v_max, a_max, j_max)))


def sine_profile(t: np.ndarray, amplitude: float, frequency: float, offset: float = 0.0,
                 phase: float = 0.0, t_start: float = 0.0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``offset + amplitude · sin(2π frequency (t − t_start) + phase)`` for ``t >= t_start``
    (frequency in Hz, phase in rad), 0 before."""
    w = 2.0 * math.pi * frequency
    arg = w * (t - t_start) + phase
    on = t >= t_start
    r = np.where(on, offset + amplitude * np.sin(arg), 0.0)
    dr = np.where(on, amplitude * w * np.cos(arg), 0.0)
    ddr = np.where(on, -amplitude * w * w * np.sin(arg), 0.0)
    return r, dr, ddr


def table_profile(t: np.ndarray, times, values) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear interpolation of ``(times, values)`` (:func:`numpy.interp`: held before the
    first and after the last point); ``dr`` is the slope of the segment ``t`` lies in
    (0 outside the table), ``ddr = 0``."""
    tt = np.asarray(times, float)
    vv = np.asarray(values, float)
    r = np.interp(t, tt, vv)
    dr = np.zeros_like(t)
    if tt.shape[0] > 1:
        slopes = np.diff(vv) / np.diff(tt)
        i = np.searchsorted(tt, t, side="right") - 1
        inside = (i >= 0) & (i < tt.shape[0] - 1)
        dr[inside] = slopes[i[inside]]
    return r, dr, np.zeros_like(t)


def reference_samples(kind: str, t: np.ndarray, params: dict
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(r, dr/dt, d²r/dt²)`` of a reference of ``kind`` with ``params`` (the keyword
    arguments of that kind's ``*_profile`` function) on the grid ``t`` [s]."""
    fn = {"step": step_profile, "steps": steps_profile, "ramp": ramp_profile,
          "trapezoid": motion_profile, "s-curve": motion_profile, "sine": sine_profile,
          "table": table_profile}.get(kind)
    if fn is None:
        raise ValueError(f"reference kind = {kind!r}: must be step, steps, ramp, trapezoid, "
                         "s-curve, sine or table")
    return fn(t, **params)
