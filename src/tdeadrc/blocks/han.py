"""Han's nonlinear functions: the time-optimal synthesis ``fhan`` and the power law ``fal``.

Both are the building blocks of the tracking differentiator, the NLSEF and the
nonlinear ESO.  They are compiled with numba and called from the closed loop; they can
also be called from Python on scalars.
"""

from __future__ import annotations

import math

from .._jit import jit, jit_loop

#: smallest normal double: below it ``d`` and ``a1`` lose their significant digits
_TINY = 2.2250738585072014e-308

#: above this binary exponent the dimensionless arguments of fhan are rescaled
_EXP_LIMIT = 900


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

    The formula is evaluated exactly as written unless an intermediate over- or
    underflows: ``d = r h²`` or ``d (d + 8|y|)`` below the smallest normal double (``a1``
    then loses its digits or becomes 0, and ``a/d`` may overflow), or ``h x2``, ``y``,
    ``d (d + 8|y|)`` or ``a/d`` overflowing to ``inf`` (the result is then NaN).  Only in
    those cases is the same function computed by :func:`_fhan_extreme` instead, so the
    result is finite for all finite arguments with ``r, h > 0`` and bit-identical to the
    formula everywhere else (the closed loop never reaches the guarded cases).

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
    p = d * (d + 8.0 * abs(y))
    a1 = math.sqrt(p)
    a2 = a0 + sign(y) * (a1 - d) * 0.5
    sy = (sign(y + d) - sign(y - d)) * 0.5
    a = (a0 + y - a2) * sy + a2
    sa = (sign(a + d) - sign(a - d)) * 0.5
    out = -r * (a / d - sign(a)) * sa - r * sign(a)
    if d < _TINY or p < _TINY or math.isnan(out):
        return _fhan_extreme(x1, x2, r, h)
    return out


# compiled once and called rather than spliced into every caller: fhan's two sites in an
# ADRC loop each carried its ~40 statements, which cost the paper's family loop about a
# quarter of its compilation and a few ns per step for a path that normal runs never take
@jit_loop
def _fhan_extreme(x1: float, x2: float, r: float, h: float) -> float:
    """:func:`fhan` where its formula over- or underflows (the cold path; see there).

    Han's piecewise form divided by ``d = r h`` depends only on the dimensionless
    ``v = x2/(r h)`` and ``u = (x1 + h x2)/(r h²)``: ``fhan = −r sat(q)`` with
    ``q = v + u`` for ``|u| ≤ 1`` and ``q = v + sign(u)(√(1 + 8|u|) − 1)/2`` beyond, where
    ``sat`` clips to ``[−1, 1]``.  ``v`` and ``u`` are formed from the binary mantissas and
    exponents of the arguments, so nothing overflows; when their exponents exceed
    ``_EXP_LIMIT`` only the sign of ``q`` matters (``|q| ≫ 1``), and it is taken after the
    exact rescaling ``(v, u) → (κv, κ²u)``, ``κ = 2^−K``, which ``v + sign(u)√(2|u|)`` (the
    form ``q`` takes for such ``u``) is homogeneous under.
    """
    mr, er = math.frexp(r)
    mh, eh = math.frexp(h)
    m1, e1 = math.frexp(x1)
    m2, e2 = math.frexp(x2)
    mw = m1 / (mr * mh * mh)      # x1/(r h²) = mw 2^ew
    mv = m2 / (mr * mh)           # x2/(r h)  = mv 2^ev
    ew = e1 - er - 2 * eh
    ev = e2 - er - eh
    # a zero argument must not set the scale
    tw = ew if m1 != 0.0 else -100000
    tv = ev if m2 != 0.0 else -100000
    if tw <= _EXP_LIMIT and tv <= _EXP_LIMIT:
        v = math.ldexp(mv, ev)
        u = math.ldexp(mw, ew) + v
        if abs(u) <= 1.0:
            q = v + u
        else:
            q = v + sign(u) * (math.sqrt(1.0 + 8.0 * abs(u)) - 1.0) * 0.5
        if abs(q) > 1.0:
            return -r * sign(q)
        return -r * q
    k = max(tv, (tw + 1) // 2) - 400
    vk = math.ldexp(mv, ev - k)
    uk = math.ldexp(mw, ew - 2 * k) + math.ldexp(mv, ev - 2 * k)
    return -r * sign(vk + sign(uk) * math.sqrt(2.0 * abs(uk)))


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
