"""Actuator limits: magnitude and rate limiting, the limited signal fed to the observers
(anti-windup), and ``u`` / ``u_sat`` recorded separately.

The reference is an independent transcription of the textbook discrete linear ADRC loop
(explicit-Euler ESO, ZOH plant from scipy's ``cont2discrete``), written here.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

import tdeadrc

# the windup case: r = 5, |u| <= 20, 2/(25 s^2 + 9 s + 1), wc 3, wo 30, b0 0.08
NUM, DEN = [2.0], [25.0, 9.0, 1.0]
R, UMAX, WC, WO, B0, DT, T = 5.0, 20.0, 3.0, 30.0, 0.08, 0.001, 20.0


def _scenario(observers="applied", rate_max=None, enabled=True, umax=UMAX):
    sat = {"enabled": enabled, "u_min": -umax, "u_max": umax, "observers": observers}
    if rate_max is not None:
        sat["rate_max"] = rate_max
    return tdeadrc.load_scenario({
        "name": "windup",
        "simulation": {"dt": DT, "t_final": T},
        "reference": {"amplitude": R},
        "plant": {"num": NUM, "den": DEN, "output_delay": 0.0},
        "controllers": [{"structure": "LADRC", "nlsef": {"omega_c": WC},
                         "eso": {"omega_o": WO, "b0": B0, "design_delay": 0.0},
                         "saturation": sat}],
    })


def textbook_ladrc(rate_max=None, observers_limited=True, n=int(round(T / DT)) + 1):
    """Linear ADRC (Gao 2003): Euler ESO with bandwidth gains, PD on the estimates,
    u = (u0 - z3)/b0, limited to [-UMAX, UMAX] (and in rate); returns y, u, u_sat."""
    A, B, C, D, _ = signal.cont2discrete(signal.tf2ss(NUM, DEN), DT, method="zoh")
    B = B[:, 0]
    C = C[0]
    l1, l2, l3 = 3 * WO, 3 * WO**2, WO**3
    kp, kd = WC**2, 2 * WC
    x = np.zeros(A.shape[0])
    z1 = z2 = z3 = 0.0
    prev = 0.0
    ys, us, uss = np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(n):
        y = C @ x
        u = (kp * (R - z1) - kd * z2 - z3) / B0
        us_k = min(max(u, -UMAX), UMAX)
        if rate_max is not None:
            us_k = min(max(us_k, prev - rate_max * DT), prev + rate_max * DT)
        prev = us_k
        u_eso = us_k if observers_limited else u
        e = z1 - y
        z1, z2, z3 = (z1 + DT * (z2 - l1 * e), z2 + DT * (z3 - l2 * e + B0 * u_eso),
                      z3 + DT * (-l3 * e))
        x = A @ x + B * us_k
        ys[k], us[k], uss[k] = y, u, us_k
    return ys, us, uss


@pytest.mark.slow
def test_limited_signal_fed_to_the_eso_matches_textbook_loop():
    res = tdeadrc.simulate(_scenario())
    y, u, us = textbook_ladrc()
    np.testing.assert_allclose(res.y, y, rtol=0, atol=1e-9 * R)
    np.testing.assert_allclose(res.signals["u_sat"], us, rtol=0, atol=1e-7)
    np.testing.assert_allclose(res.signals["u"], u, rtol=1e-9, atol=1e-7)
    # no windup: settles at the reference with (almost) no overshoot
    assert abs(res.y[-1] - R) < 1e-3 * R
    assert res.metrics["overshoot"] < 1.0
    assert 2.5 < res.metrics["settling_time"] < 5.0
    assert np.max(np.abs(res.signals["u_sat"])) <= UMAX


def test_command_fed_observers_wind_up_as_before():
    res = tdeadrc.simulate(_scenario(observers="command"))
    y, _, _ = textbook_ladrc(observers_limited=False)
    np.testing.assert_allclose(res.y, y, rtol=0, atol=1e-8 * np.max(np.abs(y)))
    assert abs(res.y[-1] - R) > 1.0         # the windup the default now avoids


@pytest.mark.slow
def test_rate_limit():
    rate = 50.0
    res = tdeadrc.simulate(_scenario(rate_max=rate))
    y, _, us = textbook_ladrc(rate_max=rate)
    np.testing.assert_allclose(res.y, y, rtol=0, atol=1e-9 * R)
    np.testing.assert_allclose(res.signals["u_sat"], us, rtol=0, atol=1e-7)
    steps = np.abs(np.diff(np.concatenate([[0.0], res.signals["u_sat"]])))
    assert steps.max() <= rate * DT * (1 + 1e-12)
    assert np.isclose(steps.max(), rate * DT)   # the limit is reached at the step


def test_u_and_u_sat_recorded_separately():
    res = tdeadrc.simulate(_scenario())
    u, us = res.signals["u"], res.signals["u_sat"]
    assert np.abs(u).max() > UMAX and np.abs(us).max() <= UMAX
    free = np.abs(u) < UMAX
    np.testing.assert_array_equal(us[free], u[free])
    np.testing.assert_array_equal(res.signals["r"], np.full_like(u, R))
    np.testing.assert_array_equal(res.signals["e"], R - res.y)


@pytest.mark.parametrize("observers", ["applied", "command"])
def test_inactive_limits_change_nothing(observers):
    # limits never reached: the run equals the run without saturation, bit for bit
    a = tdeadrc.simulate(_scenario(observers=observers, umax=1e9))
    b = tdeadrc.simulate(_scenario(enabled=False))
    for ch in ("y", "u", "z1", "z2", "z3"):
        np.testing.assert_array_equal(a.signals[ch], b.signals[ch])


def test_batch_rate_field_equals_single_runs():
    scn = _scenario()
    rates = [20.0, 80.0]
    batch = tdeadrc.simulate_batch(scn, {"saturation.rate_max": rates}, keep="y")
    for i, rate in enumerate(rates):
        single = tdeadrc.simulate(_scenario(rate_max=rate))
        np.testing.assert_array_equal(batch.y[i], single.y)
