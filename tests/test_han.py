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
