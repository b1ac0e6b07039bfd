"""One controller sample on packed state, behind the bad-input guard (compiled).

:func:`rt_step` is one sample of :func:`tdeadrc.sim.controller.controller_step` (or
:func:`~tdeadrc.sim.controller.pid_step`) on state kept in a few numpy arrays;
:func:`guarded_step` puts the guard in front of it and :func:`rt_run` steps whole traces.
They are the compiled entries for numba users and what
:class:`tdeadrc.deploy.realtime.RealTimeController` calls.  The guard's policy (status
bits, policies, limits and :func:`guard_settings`) lives here too, and the exported C
controller (:mod:`tdeadrc.deploy.export_c`) takes the same settings from it.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit
from ..errors import InputError
from ..scenario.config import ConfigError, Controller, Scenario
from ..sim.controller import (ADRC, STATE_NAMES, controller_settings, controller_step,
                              pid_settings, pid_step)
from ..sim.layout import I_PID

_NS = len(STATE_NAMES)

# ---- the bad-input guard -------------------------------------------------------------------

#: status-word bits (the exported C header defines the same values)
BAD_Y = 1           #: the measurement was not finite or beyond input_limit
BAD_R = 2           #: the reference (or dr, ddr) was not finite or beyond input_limit
BAD_U_APPLIED = 4   #: u_applied was not finite or beyond input_limit
STATE_LOST = 8      #: a sample produced a non-finite value; latched until reset()
STATUS_BITS = {"BAD_Y": BAD_Y, "BAD_R": BAD_R, "BAD_U_APPLIED": BAD_U_APPLIED,
               "STATE_LOST": STATE_LOST}
#: on_bad_input -> code (the C export's ``on_bad_input`` field takes the same codes)
POLICIES = {"hold": 0, "safe": 1, "raise": 2}
#: default bound on ``|r|``, ``|y|``, ``|u_applied|`` [their units]: far beyond any sensor's range,
#: far below where the observers' products of gains and errors overflow, even in float
INPUT_LIMIT = 1e9
#: bound on a state entry given to set_state: a product of two such values stays finite
STATE_LIMIT = 1e150
#: largest sample count (the compiled step takes it as a 64-bit integer)
K_MAX = 2**62

# layout of the guard vector handed to the compiled step
G_POLICY, G_LIMIT, G_SAFE, G_HOLD, G_STATUS, G_COUNT, G_LOST = range(7)


class BadSampleError(InputError):
    """A sample refused by a real-time controller's guard under ``on_bad_input = "raise"``."""


def guard_settings(scenario: Scenario, ctrl: Controller, on_bad_input: str = "hold",
                   u_safe: float | None = None, input_limit: float = INPUT_LIMIT
                   ) -> tuple[int, float, float]:
    """Check a guard configuration; returns ``(policy code, u_safe, input_limit)``.

    ``u_safe`` [u] defaults to 0 moved into the actuator limits (when they are enabled); a
    given value must be finite and inside them.  ``input_limit`` must be positive and
    finite.  The real-time object and the C exporter both call this, so they agree.
    """
    if on_bad_input not in POLICIES:
        raise ConfigError(f"on_bad_input = {on_bad_input!r}: must be one of "
                          f"{', '.join(map(repr, POLICIES))}")
    try:
        lim = float(input_limit)
    except (TypeError, ValueError):
        raise ConfigError(f"input_limit = {input_limit!r}: must be a number") from None
    if not (math.isfinite(lim) and lim > 0.0):
        raise ConfigError(f"input_limit = {input_limit!r}: must be finite and > 0")
    sat = ctrl.saturation
    lo, hi = (float(sat.u_min), float(sat.u_max)) if sat.enabled else (-math.inf, math.inf)
    if u_safe is None:
        safe = min(max(0.0, lo), hi)
    else:
        try:
            safe = float(u_safe)
        except (TypeError, ValueError):
            raise ConfigError(f"u_safe = {u_safe!r}: must be a number") from None
        if not math.isfinite(safe):
            raise ConfigError(f"u_safe = {u_safe!r}: must be finite")
        if not lo <= safe <= hi:
            raise ConfigError(f"u_safe = {u_safe!r}: outside the actuator limits "
                              f"[{lo!r}, {hi!r}] (saturation.u_min, saturation.u_max)")
    return POLICIES[on_bad_input], safe, lim


@jit
def _state_finite(state: np.ndarray, n: int) -> bool:
    for i in range(n):
        if not math.isfinite(state[i]):
            return False
    return True


@jit
def guarded_step(fp: np.ndarray, ip: np.ndarray, pred: np.ndarray, state: np.ndarray,
                 rings: np.ndarray, offs: np.ndarray, k: int, r: float, dr: float,
                 ddr: float, y: float, external: bool, u_applied: float, origin: float,
                 out: np.ndarray, guard: np.ndarray):
    """:func:`rt_step` behind the bad-input guard; returns ``(value, accepted)``.

    ``r``, ``y`` (and ``u_applied`` when ``external``) are the raw inputs; ``origin`` is
    subtracted from ``r`` and ``y`` after the check.  A sample is rejected, before
    anything is updated, when ``|r|``, ``|y|`` or ``|u_applied|`` is not ``<=
    guard[G_LIMIT]`` (NaN and inf fail that test) or ``dr``, ``ddr`` are not finite; and
    from the first sample whose command or state came out non-finite until a reset
    (:data:`STATE_LOST`).  A rejected sample returns ``guard[G_HOLD]`` (policy hold: the
    last value returned, initially ``u_safe``) or ``guard[G_SAFE]``, sets
    ``guard[G_STATUS]`` to the status bits and counts in ``guard[G_COUNT]``; an accepted
    one clears the status.  ``accepted`` tells the caller whether to advance ``k``.
    """
    lim = guard[G_LIMIT]
    st = 0
    if not abs(y) <= lim:
        st |= BAD_Y
    if not (abs(r) <= lim and math.isfinite(dr) and math.isfinite(ddr)):
        st |= BAD_R
    if external and not abs(u_applied) <= lim:
        st |= BAD_U_APPLIED
    if guard[G_LOST] != 0.0:
        st |= STATE_LOST
    if st == 0:
        va = rt_step(fp, ip, pred, state, rings, offs, k, r - origin, dr, ddr, y - origin,
                     external, u_applied, out)
        value = out[0] if external else va
        if (math.isfinite(out[0]) and math.isfinite(va)
                and _state_finite(state, state.shape[0])):
            guard[G_HOLD] = value
            guard[G_STATUS] = 0.0
            return value, True
        guard[G_LOST] = 1.0
        st |= STATE_LOST
    guard[G_STATUS] = float(st)
    guard[G_COUNT] += 1.0
    if guard[G_POLICY] == 0.0:
        return guard[G_HOLD], False
    return guard[G_SAFE], False


@jit
def _rings_of(buf, offs):
    return (buf[offs[0]:offs[1]], buf[offs[1]:offs[2]], buf[offs[2]:offs[3]],
            buf[offs[3]:offs[4]], buf[offs[4]:offs[5]])


@jit
def rt_step(fp: np.ndarray, ip: np.ndarray, pred: np.ndarray, state: np.ndarray,
            rings: np.ndarray, offs: np.ndarray, k: int, r: float, dr: float, ddr: float,
            y: float, external: bool, u_applied: float, out: np.ndarray) -> float:
    """One controller sample on packed state (the compiled entry for numba users).

    Parameters
    ----------
    fp, ip : ndarray
        Packed settings (:mod:`tdeadrc.sim.layout`).
    pred : ndarray, shape (5, m, m+?)
        Predictor observer packed as rows ``[Phi | Gu | Gi | c | g]`` (see
        :meth:`RealTimeController.arrays`).
    state : ndarray, shape (7 + 2 m,)
        Scalar state (:data:`~tdeadrc.sim.controller.STATE_NAMES`), then ``ξ`` and a
        scratch vector; updated in place.
    rings, offs : ndarray
        The five ring buffers laid end to end and their boundaries.
    k : int
        Sample index.
    r, y : float
        Reference and measured output of this sample.
    dr, ddr : float
        The reference's ``dr/dt`` [unit/s] and ``d²r/dt²`` [unit/s²]; read only when the
        scenario has ``reference.derivatives = "profile"``.
    external, u_applied : bool, float
        Feed the observers ``u_applied`` (the actuator is limited outside).
    out : ndarray, shape (6,)
        Receives :data:`OUT_NAMES`.

    Returns
    -------
    float
        What the actuator gets (``u_sat``; the command itself without limits).
    """
    m = pred.shape[1]
    Phi = pred[0]
    Gu = pred[1, 0]
    Gi = pred[2, 0]
    c = pred[3, 0]
    g = pred[4, 0]
    xi = state[_NS:_NS + m]
    xin = state[_NS + m:_NS + 2 * m]
    y_ring, ua_ring, u_ring, ydd_ring, yh_ring = _rings_of(rings, offs)
    if ip[I_PID] == ADRC:
        f, i = controller_settings(fp, ip)
        (u, va, z1, z2, z3, v1, v2, v_lim, z4, u_a, y_hat, d_hat, zeta, _z1, _z2,
         _z3) = controller_step(f, i, Phi, Gu, Gi, c, g, xi, xin, y_ring, ua_ring, u_ring,
                                ydd_ring, yh_ring, k, r, dr, ddr, y, state[0], state[1],
                                state[2], state[3], state[4], state[5], state[6], external,
                                u_applied)
    else:
        fq, iq = pid_settings(fp, ip)
        (u, va, z1, z2, z3, v1, v2, v_lim, z4, u_a, y_hat, d_hat, zeta, _z1, _z2,
         _z3) = pid_step(fq, iq, Phi, Gu, Gi, c, g, xi, xin, y_ring, ua_ring, u_ring,
                         ydd_ring, yh_ring, k, r, dr, ddr, y, state[0], state[1], state[2],
                         state[3], state[4], state[5], state[6], external, u_applied)
    state[0] = z1
    state[1] = z2
    state[2] = z3
    state[3] = v1
    state[4] = v2
    state[5] = v_lim
    state[6] = z4
    out[0] = u
    out[1] = va
    out[2] = u_a
    out[3] = y_hat
    out[4] = d_hat
    out[5] = zeta
    return va


@jit
def rt_run(fp, ip, pred, state, rings, offs, k0: int, r: np.ndarray, dr: np.ndarray,
           ddr: np.ndarray, y: np.ndarray, origin: float, u_out: np.ndarray,
           status: np.ndarray, out: np.ndarray, guard: np.ndarray):
    """:func:`guarded_step` over whole traces ``r``, ``dr``, ``ddr``, ``y`` from sample
    ``k0``; ``u_out`` gets the actuator values and ``status`` the status words.  Under
    policy raise it stops at the first rejected sample.  Returns ``(samples stepped,
    samples accepted)``."""
    k = k0
    for j in range(r.shape[0]):
        v, ok = guarded_step(fp, ip, pred, state, rings, offs, k, r[j], dr[j], ddr[j], y[j],
                             False, 0.0, origin, out, guard)
        u_out[j] = v
        status[j] = int(guard[G_STATUS])
        if ok:
            k += 1
        elif guard[G_POLICY] == 2.0:
            return j + 1, k - k0
    return r.shape[0], k - k0


__all__ = ["BAD_R", "BAD_U_APPLIED", "BAD_Y", "BadSampleError", "INPUT_LIMIT", "K_MAX",
           "POLICIES", "STATE_LIMIT", "STATE_LOST", "STATUS_BITS", "guard_settings",
           "guarded_step", "rt_run", "rt_step"]
