"""Duhem backlash-like hysteresis: the exact update against the closed form of the ODE on
monotone segments (Eq. 2), rate independence, Euler convergence, the paper's Figure 1 loop."""

import numpy as np
import pytest

from tdeadrc.blocks.hysteresis import (
    duhem_closed_form,
    duhem_euler,
    duhem_exact,
    duhem_response,
)

G, A, B = 0.1, 1.16, 0.35


@pytest.mark.parametrize("gamma", [0.1, 1.0, 5.0])
def test_exact_update_matches_closed_form_on_monotone_segments(gamma):
    rng = np.random.default_rng(3)
    for _ in range(50):
        v0, w0 = rng.uniform(-3, 3, 2)
        v = v0 + rng.uniform(-4, 4)
        got = duhem_exact(w0, v0, v, gamma, A, B)
        assert got == pytest.approx(duhem_closed_form(v, v0, w0, gamma, A, B), rel=1e-10,
                                    abs=1e-12)


def test_exact_is_rate_independent_and_step_size_free():
    # one big step equals many small steps along the same monotone path
    w_big = duhem_exact(0.3, -1.0, 2.0, 1.0, A, B)
    v = np.linspace(-1.0, 2.0, 10001)
    w_path = duhem_response(v, 1.0, A, B, w0=0.3)
    assert w_path[-1] == pytest.approx(w_big, rel=1e-12)


def test_euler_converges_to_exact():
    v = 3 * np.sin(2.5 * np.linspace(0, 10, 200001))
    exact = duhem_response(v, 1.0, A, B)
    euler = duhem_response(v, 1.0, A, B, method="euler")
    assert np.max(np.abs(exact - euler)) < 1e-4
    coarse = 3 * np.sin(2.5 * np.linspace(0, 10, 2001))
    err_coarse = np.max(np.abs(duhem_response(coarse, 1.0, A, B)
                               - duhem_response(coarse, 1.0, A, B, method="euler")))
    assert err_coarse > np.max(np.abs(exact - euler))


def test_no_input_change_no_output_change():
    assert duhem_exact(0.42, 1.0, 1.0, G, A, B) == 0.42
    assert duhem_euler(0.42, 1.0, 1.0, G, A, B) == 0.42


def test_figure1_loop_shape():
    t = np.arange(0, 10.001, 0.001)
    v = 3 * np.sin(2.5 * t)
    w = duhem_response(v, 1.0, A, B)
    # the loop is bounded and spans about ±2.7 (as the paper's Figure 1)
    assert 2.6 < w.max() < 2.9 and -2.9 < w.min() < -2.6
    # on the ascending branch far from the last reversal, w approaches alpha*v + (beta-alpha)/gamma
    # (the asymptote of the closed form)
    asc = (np.gradient(v) > 0) & (t > 5)
    idx = np.argmax(np.where(asc, v, -np.inf))
    assert w[idx] == pytest.approx(A * v[idx] + (B - A) / 1.0, abs=0.1)
    # the loop is traversed anticlockwise: ascending branch below descending at v = 0
    period = 2 * np.pi / 2.5
    last = t > t[-1] - period
    up = [w[i] for i in np.nonzero(last)[0] if v[i - 1] < 0 <= v[i]]
    down = [w[i] for i in np.nonzero(last)[0] if v[i - 1] > 0 >= v[i]]
    assert up[-1] < 0 < down[-1]
