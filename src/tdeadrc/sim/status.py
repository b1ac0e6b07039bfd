"""Status of a closed-loop run: converged, oscillating or diverged (the one classifier).

Every run, single or in a batch, gets one status from :func:`classify`, compiled once with
the project's :data:`tdeadrc._jit.jit_loop` (not inlined: :func:`classify_run` and the
analyses call that one cached copy, which halves its compilation), so the batch kernel
classifies each set with the same machine code as a single run (and keeps only the
verdict, not the output, when it is asked to keep no trajectories).  :func:`tdeadrc.analysis.stability.convergence` is the same
function with its thresholds exposed.

The verdict looks at the end of the run.  Its last ``tail_fraction`` (default half) is split
into two equal windows, ``W1`` then ``W2``; with ``a_i = max |dy/dt|`` over ``W_i`` (first
differences of the output) the envelope growth rate is

    σ = ln(a2 / a1) / T_w   [1/s],   T_w the length of a window.

In this order:

``diverged``
    the output left the divergence bound or became non-finite: the loop stopped the run
    and ``diverged_at`` is that instant.
``converged``
    the output is at rest (``a2 ≤ rest_level·|r|``, round-off), or it has settled: its
    swing over ``W2`` (``max y − min y``) is at most ``band·|r|`` (measurement noise or a
    tiny limit cycle inside the band, whatever its trend).
``diverged``
    the envelope grows: ``σ > growth_rate``.  A slowly growing oscillation never reaches
    the bound within the run but is caught here; its ``diverged_at`` is the first instant
    of ``W2`` at which ``|dy/dt|`` exceeds ``a1``, i.e. where the oscillation has outgrown
    everything it did in ``W1``.
``converged``
    the envelope decays (``σ < −decay_rate``) *and* the swing over ``W2`` is at most
    ``swing·|r|``.  The swing condition matters when a large oscillation happens to shrink
    between the two windows (or a step of the plant's delay at the start of ``W1``
    inflates ``a1``): a run still swinging by more than half the reference step at its
    end has not settled, whatever its trend.
``oscillating``
    everything else: bounded, not growing measurably, not settling by the end of the run
    (a limit cycle, a sustained or too slowly decaying oscillation).

``|r|`` is the reference amplitude (for other references the largest ``|r|``).  When the
reference still moves during the judged tail (a sine, an endless ramp, a level change late
in the run: ``S_TRACK``), the same rules are applied to the tracking error ``y − r``
instead of ``y``: a loop that follows a sine converges when its error settles.  The rate of
change is used rather than ``y − r`` so
that a static offset (the paper's control law leaves one of 1e-4) or a creeping one
(hysteresis) is not mistaken for an oscillation.

Status codes are small integers (:data:`CONVERGED`, :data:`OSCILLATING`,
:data:`DIVERGED`); every output shows them as :data:`STATUS_NAMES`.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit, jit_loop

CONVERGED = 0
OSCILLATING = 1
DIVERGED = 2
#: names of the status codes, index = code
STATUS_NAMES = ("converged", "oscillating", "diverged")

# ---- settings vector layout (one row per run in a batch) --------------------------------
S_SCALE = 0     # |reference amplitude|: the scale of rest_level and swing
S_TAIL = 1      # tail_fraction
S_DECAY = 2     # decay_rate [1/s]
S_GROWTH = 3    # growth_rate [1/s]
S_SWING = 4     # swing, fraction of the scale
S_REST = 5      # rest_level [1/s, fraction of the scale]
S_BAND = 6      # band, fraction of the scale
S_TRACK = 7     # 1: judge the tracking error y - r instead of y (the reference still moves
                # in the judged tail: a sine, an endless ramp, a late level change)
NS = 8

#: default thresholds (also the defaults of the scenario's ``[status]`` table)
DEFAULTS = {"tail_fraction": 0.5, "decay_rate": 1e-3, "growth_rate": 1e-2, "swing": 0.5,
            "band": 0.02, "rest_level": 1e-10}


def status_name(code: int) -> str:
    """``"converged"``, ``"oscillating"`` or ``"diverged"`` for a status code."""
    return STATUS_NAMES[int(code)]


@jit
def envelope(y: np.ndarray, n: int, dt: float, tail_fraction: float
             ) -> tuple[float, float, float, float, int]:
    """Envelope of ``|dy/dt|`` over the two windows at the end of ``y[:n]``.

    Returns ``(a1, a2, swing, T_w, k2)``: the largest ``|dy/dt|`` [1/s] in the first and
    second window, ``max y − min y`` over the samples ``k`` of the second, the window
    length [s] and the first sample index of the second window.  ``a1`` is ``-1`` when the first window holds no
    sample (a run of a few steps).

    The windows are those of ``t = k dt``: with ``T = (n − 1) dt``, ``t0 = T (1 − f)`` and
    ``tm = (t0 + T)/2``, the difference ``y[k] − y[k − 1]`` belongs to the first window
    when ``t0 ≤ k dt < tm`` and to the second when ``k dt ≥ tm``.
    """
    T = (n - 1) * dt
    t0 = T * (1.0 - tail_fraction)
    tm = 0.5 * (t0 + T)
    # first samples of the windows, decided on the instants k*dt themselves (k*dt grows
    # with k, so each window is a run of consecutive samples)
    k1 = max(1, int(t0 / dt) - 1)
    while k1 < n and k1 * dt < t0:
        k1 += 1
    k2 = max(k1, int(tm / dt) - 1)
    while k2 < n and k2 * dt < tm:
        k2 += 1
    # the largest |y[k] - y[k-1]| divided once by dt: a correctly rounded division by a
    # positive number preserves order, so this equals the largest of the quotients
    d1 = -1.0
    for k in range(k1, k2):
        d1 = max(d1, abs(y[k] - y[k - 1]))
    d2 = 0.0
    lo = math.inf
    hi = -math.inf
    for k in range(k2, n):
        v = y[k]
        d2 = max(d2, abs(v - y[k - 1]))
        lo = min(lo, v)
        hi = max(hi, v)
    a1 = d1 / dt if d1 >= 0.0 else -1.0
    a2 = d2 / dt
    swing = hi - lo if hi >= lo else 0.0
    return a1, a2, swing, T - tm, k2


@jit_loop
def classify(y: np.ndarray, n_done: int, n_total: int, dt: float, scale: float,
             tail_fraction: float, decay_rate: float, growth_rate: float, swing_tol: float,
             band: float, rest_level: float) -> tuple[int, int, float, float, float]:
    """Status of one run (see the module docstring).

    Parameters
    ----------
    y : ndarray
        Measured output; ``y[:n_done]`` is valid.
    n_done, n_total : int
        Steps the loop completed, and the run's length in steps.
    dt : float
        Step [s].
    scale : float
        ``|reference amplitude|``, the unit of ``swing_tol`` and ``rest_level``.
    tail_fraction, decay_rate, growth_rate, swing_tol, band, rest_level : float
        Thresholds (``[status]`` table of the scenario; ``swing_tol`` is its ``swing``).

    Returns
    -------
    code : int
        :data:`CONVERGED`, :data:`OSCILLATING` or :data:`DIVERGED`.
    k_div : int
        Step of divergence (``-1`` unless diverged).
    sigma : float
        Envelope growth rate [1/s] (``nan`` when not measured).
    a2 : float
        Largest ``|dy/dt|`` over the last window [1/s] (``nan`` after the bound was left).
    swing : float
        ``max y − min y`` over the last window (``nan`` after the bound was left).
    """
    if n_done < n_total:
        return DIVERGED, n_done, math.nan, math.nan, math.nan
    a1, a2, swing, tw, k2 = envelope(y, n_total, dt, tail_fraction)
    if a2 <= rest_level * scale or swing <= band * scale:
        return CONVERGED, -1, math.nan, a2, swing
    if a1 < 0.0 or tw <= 0.0:
        # too short to measure a trend: moving, and nothing to compare it with
        return OSCILLATING, -1, math.nan, a2, swing
    sigma = math.log(a2 / max(a1, 1e-300)) / tw
    if sigma > growth_rate:
        k_div = k2
        for k in range(k2, n_total):
            if abs(y[k] - y[k - 1]) / dt > a1:
                k_div = k
                break
        return DIVERGED, k_div, sigma, a2, swing
    if sigma < -decay_rate and swing <= swing_tol * scale:
        return CONVERGED, -1, sigma, a2, swing
    return OSCILLATING, -1, sigma, a2, swing


@jit_loop
def classify_run(y: np.ndarray, n_done: int, n_total: int, dt: float,
                 settings: np.ndarray) -> tuple[int, int]:
    """:func:`classify` with its thresholds read from a settings vector (layout ``S_*``);
    returns ``(code, k_div)``.  What the batch kernel and :func:`tdeadrc.simulate` call."""
    code, k_div, _, _, _ = classify(y, n_done, n_total, dt, settings[S_SCALE],
                                    settings[S_TAIL], settings[S_DECAY], settings[S_GROWTH],
                                    settings[S_SWING], settings[S_BAND], settings[S_REST])
    return code, k_div


def settings_vector(scale: float, tail_fraction: float, decay_rate: float,
                    growth_rate: float, swing: float, band: float,
                    rest_level: float, track: bool = False) -> np.ndarray:
    """The settings vector of :func:`classify_run` (layout ``S_*``).  With ``track`` the
    caller classifies the tracking error ``y − r`` instead of ``y`` (:data:`S_TRACK`)."""
    s = np.zeros(NS)
    s[S_SCALE] = abs(scale)
    s[S_TAIL] = tail_fraction
    s[S_DECAY] = decay_rate
    s[S_GROWTH] = growth_rate
    s[S_SWING] = swing
    s[S_BAND] = band
    s[S_REST] = rest_level
    s[S_TRACK] = float(track)
    return s


def describe(code: int, sigma: float, a2: float, swing: float, scale: float,
             diverged_at: float | None, growth_rate: float, decay_rate: float,
             swing_tol: float, rest_level: float = 0.0) -> str:
    """One sentence on why a run got its status (for reports and ``Convergence.reason``)."""
    if code == DIVERGED:
        if math.isnan(sigma):
            return f"left the divergence bound at t = {diverged_at:.3f} s"
        return (f"oscillation envelope grows at {sigma:.3g} 1/s (> {growth_rate:g}), "
                f"beyond its earlier level from t = {diverged_at:.3f} s")
    if code == CONVERGED:
        if math.isnan(sigma):
            if a2 <= rest_level * scale:
                return "output at rest (round-off level)"
            return f"settled: the output swings by {swing:.3g} at most at the end"
        return f"oscillation envelope decays at {sigma:.3g} 1/s"
    if math.isnan(sigma):
        return "run too short to measure a trend"
    if sigma < -decay_rate:
        return (f"oscillation envelope decays at {sigma:.3g} 1/s but the output still swings "
                f"by {swing:.3g} (> {swing_tol:g} × |r| = {swing_tol * scale:.3g}) at the end")
    return (f"oscillation envelope {'grows' if sigma > 0 else 'does not decay'} "
            f"(rate {sigma:.3g} 1/s, max |dy/dt| {a2:.3g} /s)")


__all__ = ["CONVERGED", "DEFAULTS", "DIVERGED", "NS", "OSCILLATING", "STATUS_NAMES",
           "classify", "classify_run", "describe", "envelope", "settings_vector",
           "status_name"]
