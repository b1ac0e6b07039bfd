"""Actuator limits on the controller's command: magnitude, then rate.

``u_sat = clip(clip(u, u_min, u_max), u_prev − rate·dt, u_prev + rate·dt)``; when the
actuator is limited outside the controller, the applied value is taken as it is.  Used by
every controller family's sample (:mod:`tdeadrc.sim.controller`).
"""

from __future__ import annotations

from .._jit import jit


@jit
def limit(u: float, u_prev: float, external: bool, u_applied: float, on: bool, u_min: float,
          u_max: float, rate_on: bool, rate_dt: float) -> tuple[float, float]:
    """``(u_sat, memory)``: what the actuator gets and the rate limiter's new memory.

    Parameters
    ----------
    u : float
        The controller's command.
    u_prev : float
        The limiter's last output (the rate limit's memory).
    external, u_applied : bool, float
        The actuator is limited outside: ``u_applied`` is what it applies.
    on, u_min, u_max : bool, float, float
        Magnitude limits (when ``on``).
    rate_on, rate_dt : bool, float
        Rate limit per sample, ``rate_max·dt`` (when ``rate_on``).
    """
    va = u
    if external:
        va = u_applied
    elif on:
        va = min(max(va, u_min), u_max)
        if rate_on:
            va = min(max(va, u_prev - rate_dt), u_prev + rate_dt)
        u_prev = va
    return va, u_prev
