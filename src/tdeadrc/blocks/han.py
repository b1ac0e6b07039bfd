"""Han's nonlinear functions: the time-optimal synthesis ``fhan`` and the power law ``fal``.

Both are the building blocks of the tracking differentiator, the NLSEF and the
nonlinear ESO.  They are compiled with numba and called from the closed loop; they can
also be called from Python on scalars.
"""

from __future__ import annotations

import math

from .._jit import jit


@jit
def sign(x: float) -> float:
    """Signum with ``sign(0) = 0`` (as in Han's formulas)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@jit
def fhan(x1: float, x2: float, r: float, h: float) -> float:
    """Han's discrete time-optimal control synthesis function.

    Implements

    .. math::
        d = r h^2,\\; a_0 = h x_2,\\; y = x_1 + a_0,\\; a_1 = \\sqrt{d(d + 8|y|)}

        a_2 = a_0 + \\mathrm{sign}(y)(a_1 - d)/2,\\;
        s_y = (\\mathrm{sign}(y+d) - \\mathrm{sign}(y-d))/2

        a = (a_0 + y - a_2) s_y + a_2,\\;
        s_a = (\\mathrm{sign}(a+d) - \\mathrm{sign}(a-d))/2

        \\mathrm{fhan} = -r (a/d - \\mathrm{sign}(a)) s_a - r\\,\\mathrm{sign}(a)

    (Eq. 7 of the paper).  Inside its linear zone it equals ``-(x1 + 2 h x2) / h**2``;
    for large arguments it saturates at ``±r``.

    Parameters
    ----------
    x1, x2 : float
        Position-like and velocity-like error arguments.
    r : float
        Speed (acceleration bound) factor, > 0.
    h : float
        Precision (filter) factor in seconds, > 0.

    Returns
    -------
    float
        The synthesised acceleration command.
    """
    d = r * h * h
    a0 = h * x2
    y = x1 + a0
    a1 = math.sqrt(d * (d + 8.0 * abs(y)))
    a2 = a0 + sign(y) * (a1 - d) * 0.5
    sy = (sign(y + d) - sign(y - d)) * 0.5
    a = (a0 + y - a2) * sy + a2
    sa = (sign(a + d) - sign(a - d)) * 0.5
    return -r * (a / d - sign(a)) * sa - r * sign(a)


@jit
def fhan_han2009(x1: float, x2: float, r: float, h: float) -> float:
    """``fhan`` in the form printed by Han (IEEE TIE 2009), with ``d = r h``, ``d0 = h d``.

    Mathematically identical to :func:`fhan`; kept as an independent transcription so the
    two can be checked against each other.
    """
    d = r * h
    d0 = h * d
    y = x1 + h * x2
    a0 = math.sqrt(d * d + 8.0 * r * abs(y))
    if abs(y) > d0:
        a = x2 + (a0 - d) * 0.5 * sign(y)
    else:
        a = x2 + y / h
    if abs(a) > d:
        return -r * sign(a)
    return -r * a / d


@jit
def fal_scaled(e: float, a: float, delta: float, delta_pow: float) -> float:
    """:func:`fal` with ``delta_pow = delta ** (1 - a)`` precomputed (the loop's hot path)."""
    ae = abs(e)
    if ae <= delta:
        return e / delta_pow
    if a == 1.0:
        return e
    if a == 0.5:
        return math.sqrt(ae) * sign(e)
    if a == 0.25:
        return math.sqrt(math.sqrt(ae)) * sign(e)
    return ae**a * sign(e)


@jit
def fal(e: float, a: float, delta: float) -> float:
    """Han's power-law gain function (Eq. 11).

    .. math::
        \\mathrm{fal}(e, a, \\delta) = \\begin{cases}
            e / \\delta^{1-a} & |e| \\le \\delta \\\\
            |e|^a\\,\\mathrm{sign}(e) & |e| > \\delta \\end{cases}

    Parameters
    ----------
    e : float
        Error signal.
    a : float
        Exponent, ``0 < a <= 1``; ``a = 1`` gives the identity (a linear ESO).
    delta : float
        Half-width of the linear zone, > 0.
    """
    return fal_scaled(e, a, delta, delta ** (1.0 - a))
