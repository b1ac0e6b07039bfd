"""Han's fhan and fal against the published forms (Han 2009 and the paper's Eq. 7), their
linear zones, saturation, symmetry and finiteness at extreme arguments."""

import math

import numpy as np
import pytest

from tdeadrc.blocks.han import fal, fhan, fhan_han2009


def test_fhan_published_forms_agree():
    rng = np.random.default_rng(1)
    for _ in range(5000):
        x1, x2 = rng.normal(0, 10, 2) * 10 ** rng.uniform(-4, 1)
        r = 10 ** rng.uniform(-1, 3)
        h = 10 ** rng.uniform(-3, 0.5)
        a, b = fhan(x1, x2, r, h), fhan_han2009(x1, x2, r, h)
        assert a == pytest.approx(b, rel=1e-9, abs=1e-9 * r)


def test_fhan_linear_zone_is_pd():
    r, h = 56.035, 1.0831
    for x1, x2 in [(0.3, -0.1), (-1.0, 0.2), (2.0, 1.0), (0.0, 0.5)]:
        assert fhan(x1, x2, r, h) == pytest.approx(-(x1 + 2 * h * x2) / h**2, rel=1e-12)


def test_fhan_saturates_at_r():
    r, h = 5.0, 0.1
    assert fhan(1e3, 0.0, r, h) == pytest.approx(-r)
    assert fhan(-1e3, 0.0, r, h) == pytest.approx(r)
    xs = np.linspace(-100, 100, 401)
    assert max(abs(fhan(x, 3.0, r, h)) for x in xs) <= r * (1 + 1e-12)


def test_fhan_is_odd():
    for x1, x2 in [(0.7, 0.1), (-3.0, 2.0), (10.0, -4.0)]:
        assert fhan(-x1, -x2, 10.0, 0.05) == pytest.approx(-fhan(x1, x2, 10.0, 0.05))


def test_fal_zones():
    d = 0.01
    assert fal(0.005, 0.5, d) == pytest.approx(0.005 / d**0.5)
    assert fal(-0.004, 0.25, d) == pytest.approx(-0.004 / d**0.75)
    assert fal(4.0, 0.5, d) == pytest.approx(2.0)
    assert fal(-16.0, 0.25, d) == pytest.approx(-2.0)
    assert fal(2.0, 0.7, d) == pytest.approx(2.0**0.7)
    assert fal(3.0, 1.0, d) == 3.0 and fal(0.001, 1.0, d) == pytest.approx(0.001)
    # continuous at the zone edge
    for a in (0.25, 0.5, 0.7):
        assert fal(d * (1 + 1e-12), a, d) == pytest.approx(fal(d, a, d), rel=1e-9)
    assert math.copysign(1, fal(-1.0, 0.5, d)) == -1


# ---- fhan: the formula bit for bit, and finite everywhere ---------------------------------
def _sgn(x):
    return float(np.sign(x))


def _spec_fhan(x1, x2, r, h):
    """SPEC §3 (the paper's Eq. 7) transcribed term by term, in Python floats."""
    d = r * h * h
    a0 = h * x2
    y = x1 + a0
    a1 = math.sqrt(d * (d + 8.0 * abs(y)))
    a2 = a0 + _sgn(y) * (a1 - d) / 2.0
    sy = (_sgn(y + d) - _sgn(y - d)) / 2.0
    a = (a0 + y - a2) * sy + a2
    sa = (_sgn(a + d) - _sgn(a - d)) / 2.0
    return -r * (a / d - _sgn(a)) * sa - r * _sgn(a)


def _bits(v):
    return np.float64(v).view(np.int64)


def test_fhan_is_the_spec_formula_bit_for_bit():
    xs = [0.0, -0.0, 1e-9, -3e-4, 0.01, -0.2, 0.7, 1.0, -2.5, 13.0, -150.0, 4e3]
    rs = [0.1, 1.0, 5.0, 56.035, 400.0, 1e4]
    hs = [1e-3, 0.005, 0.01, 0.1, 1.0831]
    n = 0
    for x1 in xs:
        for x2 in xs:
            for r in rs:
                for h in hs:
                    assert _bits(fhan(x1, x2, r, h)) == _bits(_spec_fhan(x1, x2, r, h)), \
                        (x1, x2, r, h)
                    n += 1
    assert n == len(xs) ** 2 * len(rs) * len(hs)


def _wide(rng, n, signed):
    """Finite doubles spread over every binary exponent, subnormals and zero included."""
    v = np.ldexp(rng.uniform(0.5, 1.0, n), rng.integers(-1075, 1025, n))
    v[rng.random(n) < 0.02] = 0.0
    return v * rng.choice([-1.0, 1.0], n) if signed else np.where(v > 0, v, 5e-324)


EXTREMES = [0.0, 5e-324, 2.2250738585072014e-308, 1e-300, 1e-160, 1e-12, 1.0, 1e12, 1e160,
            1e300, 1.7976931348623157e308]


def test_fhan_is_finite_for_all_finite_arguments():
    # every combination of extreme magnitudes, then random doubles over the whole exponent
    # range (plain sampling: the test environment has no hypothesis)
    signed = EXTREMES + [-x for x in EXTREMES]
    pos = [x for x in EXTREMES if x > 0]
    cases = [(x1, x2, r, h) for x1 in signed for x2 in signed for r in pos for h in pos]
    rng = np.random.default_rng(7)
    n = 100_000
    cases += list(zip(_wide(rng, n, True), _wide(rng, n, True), _wide(rng, n, False),
                      _wide(rng, n, False)))
    cases.append((0.0, 1e300, 1e-6, 1e-12))   # was NaN: a/d overflows where sa = 0
    for x1, x2, r, h in cases:
        f = fhan(x1, x2, r, h)
        assert math.isfinite(f) and abs(f) <= r * (1 + 1e-15), (x1, x2, r, h, f)


def _han_piecewise_q(x1, x2, r, h, w_scale, v_scale):
    """``a/d`` of Han's piecewise form (``d = r h``), in 60-digit decimal arithmetic.

    The dimensionless ``w = x1/(r h²)`` and ``v = x2/(r h)`` are scaled by the given factors
    (bounds for the rounding of the double computation), ``u = w + v``.
    """
    from decimal import Decimal

    X1, X2, R, H = (Decimal(float(t)) for t in (x1, x2, r, h))
    w = X1 / (R * H * H) * w_scale
    v = X2 / (R * H) * v_scale
    u = w + v
    if abs(u) <= 1:
        return v + u
    return v + (Decimal(1) + 8 * abs(u)).sqrt().__sub__(1) / 2 * (1 if u > 0 else -1)


def test_fhan_at_extreme_arguments_is_hans_piecewise_form():
    from decimal import Decimal, localcontext

    rng = np.random.default_rng(11)
    n = 4000
    args = zip(_wide(rng, n, True), _wide(rng, n, True), _wide(rng, n, False),
               _wide(rng, n, False))
    lo_s, hi_s = Decimal(1) - Decimal("1e-12"), Decimal(1) + Decimal("1e-12")
    with localcontext() as ctx:
        ctx.prec, ctx.Emax, ctx.Emin = 60, 10**6, -10**6
        for x1, x2, r, h in args:
            # q grows with w and v: its range over relative perturbations of 1e-12
            qs = []
            for s in (lo_s, hi_s):
                sw = s if x1 >= 0 else 2 - s
                sv = s if x2 >= 0 else 2 - s
                qs.append(_han_piecewise_q(x1, x2, r, h, sw, sv))
            sat = [max(-1.0, min(1.0, float(q))) for q in qs]
            f = fhan(x1, x2, r, h)
            lo, hi = -r * max(sat), -r * min(sat)
            assert lo - 1e-12 * r <= f <= hi + 1e-12 * r, (x1, x2, r, h, f, lo, hi)
