"""First-order LADRC (eso.order = 1) against an independent transcription of the textbook
discrete first-order LADRC."""

from __future__ import annotations

import math

import numpy as np
import pytest

import tdeadrc
from tdeadrc.analysis.freqresp import LinearLoop
from tdeadrc.scenario.config import ConfigError, validate_scenario


def _scn(ctrl, K=1.0, T=10.0, delay=0.0, dt=0.01, t_final=20.0, **extra):
    return validate_scenario({"name": "l1", "simulation": {"dt": dt, "t_final": t_final},
                              "plant": {"num": [K], "den": [T, 1.0], "output_delay": delay},
                              "controllers": [ctrl], **extra})


def _textbook(K, T, h, wc, wo, b0, ref, n_delay=0, umin=-np.inf, umax=np.inf):
    """Textbook first-order LADRC (Gao 2003; Herbst 2013), explicit-Euler ESO:
    e = z1 − y;  z1 += h (z2 + b0 u − 2 wo e);  z2 += h (−wo² e);
    u = (wc (r − z1) − z2)/b0, limited to [umin, umax] (the ESO is fed the limited u);
    plant ẏ = (K u − y)/T sampled exactly (ZOH)."""
    a = math.exp(-h / T)
    N = ref.size
    y = np.zeros(N)
    u_out = np.zeros(N)
    x = 0.0
    z1 = z2 = 0.0
    u_hist = np.zeros(N)
    for k in range(N):
        y[k] = x
        u = (wc * (ref[k] - z1) - z2) / b0
        u = min(max(u, umin), umax)
        e = z1 - y[k]
        z1, z2 = z1 + h * (z2 + b0 * u - 2 * wo * e), z2 + h * (-wo * wo * e)
        u_out[k] = u
        u_hist[k] = u
        x = a * x + K * (1 - a) * (u_hist[k - n_delay] if k >= n_delay else 0.0)
    return y, u_out


@pytest.mark.parametrize("K,b0,sat", [(2.0, 0.25, None), (-1.5, -0.2, (-3.0, 3.0))])
def test_first_order_ladrc_matches_textbook(K, b0, sat):
    T, h, wc, wo = 8.0, 0.01, 1.5, 8.0
    ctrl = {"name": "c", "structure": "LADRC",
            "eso": {"order": 1, "omega_o": wo, "b0": b0},
            "nlsef": {"omega_c": wc}}
    if sat:
        ctrl["saturation"] = {"enabled": True, "u_min": sat[0], "u_max": sat[1]}
    scn = _scn(ctrl, K=K, T=T, dt=h)
    res = tdeadrc.simulate(scn, "c")
    y, u = _textbook(K, T, h, wc, wo, b0, res.signals["r"],
                     *(() if not sat else (0, sat[0], sat[1])))
    assert np.max(np.abs(res.y - y)) <= 1e-12
    assert np.max(np.abs(res.signals["u_sat"] - u)) <= 1e-12
    assert abs(res.y[-1] - 1.0) < 1e-3


def test_first_order_ladrc_linear_model_and_checks():
    ctrl = {"name": "c", "structure": "LADRC",
            "eso": {"order": 1, "omega_o": 0.5, "b0": 0.1, "design_delay": 0.0},
            "nlsef": {"omega_c": 0.2}}
    scn = _scn(ctrl, delay=2.0, dt=0.1, t_final=60.0)
    ll = LinearLoop(scn, "c")
    # the controller from the textbook equations in s: with E(s) = s² + 2wo s + wo²,
    # z1 = ((2wo s + wo²) y + b0 s u)/E and z2 = (wo² s y − b0 wo² u)/E ... solved for u
    wc, wo, b0 = 0.2, 0.5, 0.1
    w = np.array([0.01, 0.2, 1.0, 5.0])
    s = 1j * w
    E = s**2 + 2 * wo * s + wo**2
    # u b0 = wc r − (wc z1 + z2):  z1 = [(2wo s + wo²) y + b0 s u]/E, z2 = [wo² s y − b0 wo² u]/E
    num_y = (wc * (2 * wo * s + wo**2) + wo**2 * s) / E
    den_u = b0 + (wc * b0 * s - b0 * wo**2) / E
    Cy = num_y / den_u
    _, Cy_ours = ll.controller_response(w)
    np.testing.assert_allclose(Cy_ours, Cy, rtol=1e-12)
    m = ll.margins()
    assert m.closed_loop_stable and (tdeadrc.simulate(scn, "c").status != "diverged")
    # a faster observer loses stability in both the linear verdict and the simulation
    fast = _scn({**ctrl, "eso": {"order": 1, "omega_o": 1.5, "b0": 0.1, "design_delay": 0.0}},
                delay=2.0, dt=0.1,
                t_final=60.0)
    assert not LinearLoop(fast, "c").margins().closed_loop_stable
    r = tdeadrc.simulate(fast, "c")
    assert r.status == "diverged" or r.metrics["overshoot"] > 100.0   # growing oscillation
    # fhan is a second-order law: asking for it at order 1 is refused by name
    with pytest.raises(ConfigError, match=r"eso\.order = 1: nlsef\.kind = 'fhan'"):
        _scn({"name": "c", "structure": "ADRC-DI", "eso": {"order": 1, "b0": 0.1},
              "nlsef": {"kind": "fhan", "omega_c": 1.0}})
    with pytest.raises(ConfigError, match="b0"):
        _scn({"name": "c", "structure": "LADRC", "eso": {"b0": 0.0}})
