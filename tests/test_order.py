"""ADRC of order n = 1, 2, 3 (eso.order): the third-order LADRC against an independent
transcription of the textbook discrete law, its designed response, its linear model
against python-control, the nonlinear structures at orders 1 and 3, and the refusals."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.signal as sig
from scipy.linalg import expm

import tdeadrc
from tdeadrc.analysis.freqresp import LinearLoop
from tdeadrc.scenario.config import ConfigError, validate_scenario
from tdeadrc.deploy.export_c import ExportError, export_c

THIRD = [1.0, 3.0, 3.0, 1.0]          # (s + 1)^3


def _scn(ctrl, num=(1.0,), den=THIRD, dt=0.01, t_final=10.0, **plant):
    return validate_scenario({"name": "o3", "simulation": {"dt": dt, "t_final": t_final},
                              "plant": {"num": list(num), "den": list(den), **plant},
                              "controllers": [ctrl]})


def _ladrc3(wc, wo, b0, **eso):
    return {"name": "c", "structure": "LADRC", "eso": {"order": 3, "omega_o": wo, "b0": b0,
                                                         **eso},
            "nlsef": {"omega_c": wc}}


def _textbook3(K, h, wc, wo, b0, ref):
    """Textbook third-order LADRC (Gao 2003 generalised to n = 3), explicit-Euler ESO:
    e = z1 − y;  u = (wc³ (r − z1) − 3wc² z2 − 3wc z3 − z4)/b0;
    z1 += h (z2 − 4wo e);  z2 += h (z3 − 6wo² e);  z3 += h (z4 − 4wo³ e + b0 u);
    z4 += h (−wo⁴ e);  plant K/(s+1)³ in controllable canonical form, sampled exactly (ZOH
    through the matrix exponential of the augmented [A B; 0 0])."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -3.0, -3.0]])
    B = np.array([0.0, 0.0, K])
    C = np.array([1.0, 0.0, 0.0])
    M = np.zeros((4, 4))
    M[:3, :3] = A
    M[:3, 3] = B
    E = expm(M * h)
    Ad, Bd = E[:3, :3], E[:3, 3]
    x = np.zeros(3)
    z = np.zeros(4)
    N = ref.size
    y = np.zeros(N)
    u_out = np.zeros(N)
    for k in range(N):
        y[k] = C @ x
        u = (wc**3 * (ref[k] - z[0]) - 3 * wc**2 * z[1] - 3 * wc * z[2] - z[3]) / b0
        e = z[0] - y[k]
        z = np.array([z[0] + h * (z[1] - 4 * wo * e),
                      z[1] + h * (z[2] - 6 * wo**2 * e),
                      z[2] + h * (z[3] - 4 * wo**3 * e + b0 * u),
                      z[3] + h * (-wo**4 * e)])
        u_out[k] = u
        x = Ad @ x + Bd * u
    return y, u_out


# slow: compiles the third-order family loop, which no shipped scenario has
@pytest.mark.slow
@pytest.mark.parametrize("K,b0", [(1.0, 1.0), (-2.0, -1.5)])
def test_third_order_ladrc_matches_textbook(K, b0):
    h, wc, wo = 0.01, 1.2, 12.0
    scn = _scn(_ladrc3(wc, wo, b0), num=(K,), dt=h)
    res = tdeadrc.simulate(scn, "c")
    y, u = _textbook3(K, h, wc, wo, b0, res.signals["r"])
    assert np.max(np.abs(res.y - y)) <= 1e-12
    assert np.max(np.abs(res.signals["u_sat"] - u)) <= 1e-12
    assert abs(res.y[-1] - 1.0) < 1e-2


def test_bandwidth_gains_are_binomial_coefficients():
    wc, wo, amp = 1.3, 7.0, 2.0
    for n in (1, 2, 3):
        c = _scn({"name": "c", "structure": "LADRC",
                  "eso": {"order": n, "omega_o": wo, "b0": 1.0},
                  "nlsef": {"omega_c": wc}}).controllers[0]
        betas = [c.eso.beta01, c.eso.beta02, c.eso.beta03, c.eso.beta04][:n + 1]
        assert betas == pytest.approx([math.comb(n + 1, i) * wo**i for i in range(1, n + 2)],
                                      rel=1e-15)
        gains = list(c.nlsef.state_gains(n))[:n]     # coefficients of (s + ωc)^n
        assert gains == pytest.approx([math.comb(n, i) * wc**(n - i) for i in range(n)],
                                      rel=1e-15)
    # nonlinear order 3: each β_i times δ^(1 − a_i), Han's exponents 1/2^(i−1)
    scn = validate_scenario({"name": "o3", "simulation": {"dt": 0.001, "t_final": 1.0},
                             "reference": {"amplitude": amp},
                             "plant": {"num": [1.0], "den": THIRD},
                             "controllers": [{"name": "c", "structure": "ADRC-DI",
                                              "eso": {"order": 3, "omega_o": wo, "b0": 1.0},
                                              "nlsef": {"omega_c": wc}}]})
    e = scn.controllers[0].eso
    d = amp / 100
    assert (e.a2, e.a3, e.a4) == (0.5, 0.25, 0.125)
    assert [e.beta01, e.beta02, e.beta03, e.beta04] == pytest.approx(
        [4 * wo, 6 * wo**2 * d**0.5, 4 * wo**3 * d**0.75, wo**4 * d**0.875], rel=1e-14)
    assert scn.controllers[0].nlsef.kind == "fal"     # fhan is second order


def test_exact_model_approaches_designed_response():
    # Plant 1/(s+1)^3 with the right b0: the ESO cancels f = −3ÿ − 3ẏ − y with a lag
    # ~1/ωo, so the deviation from the designed ωc³/(s+ωc)³ must shrink like ωc/ωo
    # (first order: halving when ωo doubles) and stay below 2 ωc/ωo.
    wc, dt = 1.0, 1e-3
    errs = []
    for wo in (50.0, 100.0, 200.0):
        res = tdeadrc.simulate(_scn(_ladrc3(wc, wo, 1.0), dt=dt, t_final=12.0), "c")
        _, yd = sig.step(([wc**3], [1.0, 3 * wc, 3 * wc**2, wc**3]), T=res.t)
        errs.append(float(np.max(np.abs(res.y - yd))))
        assert errs[-1] < 2.0 * wc / wo
    assert 1.7 < errs[0] / errs[1] < 2.3 and 1.7 < errs[1] / errs[2] < 2.3


@pytest.mark.slow
def test_first_order_nonlinear_adrc_di_converges():
    # K/(T s + 1): y' = −y/T + (K/T) u, so b0 = K/T; a step load at t = 15 s is rejected
    K, T = 2.0, 5.0
    ctrl = {"name": "c", "structure": "ADRC-DI",
            "eso": {"order": 1, "omega_o": 4.0, "b0": K / T, "design_delay": 0.0},
            "nlsef": {"omega_c": 1.0}}
    scn = validate_scenario({"name": "o1", "simulation": {"dt": 0.01, "t_final": 30.0},
                             "plant": {"num": [K], "den": [T, 1.0]},
                             "disturbance": {"input": [{"kind": "step", "amplitude": 0.3,
                                                        "t_start": 15.0}]},
                             "controllers": [ctrl]})
    c = scn.controllers[0]
    assert c.nlsef.kind == "fal" and c.eso.kind == "nonlinear" and c.eso.a2 == 0.5
    res = tdeadrc.simulate(scn, "c")
    assert res.status == "converged"
    k15 = int(round(15.0 / 0.01))
    assert abs(res.y[k15 - 1] - 1.0) < 1e-3      # settled before the load
    assert abs(res.y[-1] - 1.0) < 1e-3           # and after it
    assert np.max(np.abs(res.y[k15:] - 1.0)) > 1e-3   # the load did push it


# slow: a loop of its own per case (both forms are controllers of one scenario, so they
# share their family's loop, and the fal/linear choice is made as the loop runs)
@pytest.mark.slow
@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize("structure", ["ADRC-DI", "TDE-ADRC"])
def test_fal_exponents_one_give_the_linear_observer_and_feedback(n, structure):
    # fal(e, 1, δ) = e: the nonlinear ESO and the fal NLSEF with all exponents 1 are the
    # linear ones with the same gains, to the last bit
    wo, wc = 10.0, 1.0
    den = {1: [1.0, 1.0], 2: [1.0, 2.0, 1.0], 3: THIRD}[n]
    betas = {f"beta0{i}": math.comb(n + 1, i) * wo**i for i in range(1, n + 2)}
    ones = {a: 1.0 for a in ("a2", "a3", "a4")[:n]}
    lin = {"name": "lin", "structure": structure,
           "eso": {"order": n, "kind": "linear", "b0": 1.0, **betas},
           "nlsef": {"kind": "linear", "omega_c": wc}}
    nl = {"name": "nl", "structure": structure,
          "eso": {"order": n, "kind": "nonlinear", "b0": 1.0, "delta": 0.01, **betas, **ones},
          "nlsef": {"kind": "fal", "omega_c": wc, **{f"alpha{i}": 1.0 for i in range(1, n + 1)}}}
    scn = validate_scenario({"name": "o3", "simulation": {"dt": 0.01, "t_final": 5.0},
                             "plant": {"num": [1.0], "den": den}, "controllers": [lin, nl]})
    c = scn.controller("nl")
    assert c.eso.kind == "nonlinear" and c.nlsef.kind == "fal"
    a, b = tdeadrc.simulate(scn, "lin"), tdeadrc.simulate(scn, "nl")
    for ch in ("y", "u", "z1", "z2", "z3"):
        np.testing.assert_array_equal(a.signals[ch], b.signals[ch])


def test_third_order_margins_match_python_control():
    wc, wo, b0, K = 1.0, 6.0, 1.0, 1.0
    scn = _scn(_ladrc3(wc, wo, b0, design_delay=0.0), num=(K,))
    ll = LinearLoop(scn, "c")
    # the controller u = −C_y y from the textbook equations: ż = A_o z + l y + b0 e3 u,
    # u = −k·z (r = 0), k = (wc³, 3wc², 3wc, 1)/b0
    l = np.array([4 * wo, 6 * wo**2, 4 * wo**3, wo**4])
    A_o = np.diag(np.ones(3), 1)
    A_o[:, 0] = -l
    Bu = np.array([0.0, 0.0, b0, 0.0])
    k = np.array([wc**3, 3 * wc**2, 3 * wc, 1.0]) / b0
    Cy = control.ss(A_o - np.outer(Bu, k), l.reshape(-1, 1), k.reshape(1, -1), 0.0)
    L = control.tf(Cy) * control.tf([K], THIRD)
    w = np.array([0.05, 0.5, 2.0, 20.0])
    np.testing.assert_allclose(ll.loop(w), L(1j * w), rtol=1e-10)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(L)
    m = ll.margins()
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-9, abs=1e-9)
    assert m.gain_crossover_rad_s == pytest.approx(wgc, rel=1e-9)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(gm), rel=1e-9)
    assert m.phase_crossover_rad_s == pytest.approx(wpc, rel=1e-9)
    assert m.closed_loop_stable == bool(np.all(control.feedback(L, 1).poles().real < 0))
    assert m.closed_loop_stable


@pytest.mark.parametrize("n", [1, 3])
def test_tde_ladrc_linear_model_uses_the_nth_derivative(n):
    # continuous model of TDE-LADRC with τd = 0: u_A = −G y with
    # G = k (sI − A_o + b0 e_n k)⁻¹ l, and the TDE adds u_A(t − L) − η y⁽ⁿ⁾(t − L):
    # C_y = (1 + e^{−sL}) G + η e^{−sL} sⁿ
    wc, wo, b0, L, eta = 1.0, 6.0, 1.0, 0.05, 0.02
    den = [1.0, 1.0] if n == 1 else THIRD
    scn = _scn({"name": "c", "structure": "TDE-LADRC",
                "eso": {"order": n, "omega_o": wo, "b0": b0, "design_delay": 0.0},
                "nlsef": {"omega_c": wc}, "tde": {"L": L, "eta": eta}}, den=den)
    l = np.array([math.comb(n + 1, i) * wo**i for i in range(1, n + 2)])
    A_o = np.diag(np.ones(n), 1)
    A_o[:, 0] = -l
    Bu = np.zeros(n + 1)
    Bu[n - 1] = b0
    k = np.array([math.comb(n, i) * wc**(n - i) for i in range(n)] + [1.0]) / b0
    w = np.array([0.03, 0.3, 3.0, 30.0])
    s = 1j * w
    G = np.array([k @ np.linalg.solve(si * np.eye(n + 1) - A_o + np.outer(Bu, k), l)
                  for si in s])
    DL = np.exp(-s * L)
    _, Cy = LinearLoop(scn, "c").controller_response(w)
    np.testing.assert_allclose(Cy, (1.0 + DL) * G + eta * DL * s**n, rtol=1e-11)


@pytest.mark.slow
def test_batch_and_realtime_equal_single_runs_at_orders_1_and_3():
    ctrls = [_ladrc3(1.0, 8.0, 1.0),
             {"name": "c", "structure": "TDE-PESO-ADRC",
              "eso": {"order": 3, "omega_o": 8.0, "b0": 1.0}, "nlsef": {"omega_c": 1.0}}]
    for ctrl in ctrls:
        scn = _scn(ctrl, output_delay=0.1)
        b = tdeadrc.simulate_batch(scn, {"eso.b0": [0.8, 1.25]}, keep="y")
        for j, b0 in enumerate((0.8, 1.25)):
            one = _scn({**ctrl, "eso": {**ctrl["eso"], "b0": b0}}, output_delay=0.1)
            np.testing.assert_array_equal(b.y[j], tdeadrc.simulate(one, "c").y)
        res = tdeadrc.simulate(scn, "c")
        rt = tdeadrc.realtime(scn, "c")
        u = [rt.step(r, y) for r, y in zip(res.signals["r"], res.y)]
        np.testing.assert_array_equal(np.array(u), res.signals["u_sat"])
        assert rt.state_dict["z4"] != 0.0
    # order 1, nonlinear, with a fast-path field (eso.b0) and a slow-path one (nlsef.omega_c)
    o1 = {"name": "c", "structure": "TDE-ADRC", "eso": {"order": 1, "omega_o": 4.0, "b0": 0.4},
          "nlsef": {"omega_c": 1.0}}
    scn = _scn(o1, num=(2.0,), den=(5.0, 1.0))
    b = tdeadrc.simulate_batch(scn, {"eso.b0": [0.3, 0.5], "nlsef.omega_c": [0.8, 1.2]},
                               keep="y")
    for j, (b0, wc) in enumerate(((0.3, 0.8), (0.5, 1.2))):
        one = _scn({**o1, "eso": {**o1["eso"], "b0": b0}, "nlsef": {"omega_c": wc}},
                   num=(2.0,), den=(5.0, 1.0))
        np.testing.assert_array_equal(b.y[j], tdeadrc.simulate(one, "c").y)


@pytest.mark.parametrize("ctrl,pattern", [
    ({"structure": "ADRC-DI", "eso": {"order": 3, "b0": 1.0},
      "nlsef": {"kind": "fhan", "omega_c": 1.0}}, r"eso\.order = 3: nlsef\.kind = 'fhan'"),
    ({"structure": "PESO-ADRC", "eso": {"order": 1, "b0": 1.0}, "nlsef": {"omega_c": 1.0},
      "espo": {"kind": "model_free"}}, r"eso\.order = 1: espo\.kind = 'model_free'"),
    ({"structure": "LADRC", "eso": {"b0": 1.0}, "nlsef": {"omega_c": 1.0, "kdd": 3.0}},
     r"nlsef\.kdd is not used by eso\.order = 2"),
    ({"structure": "LADRC", "eso": {"b0": 1.0, "beta04": 5.0}, "nlsef": {"omega_c": 1.0}},
     r"beta04 is not used by order = 2"),
    ({"structure": "LADRC", "eso": {"order": 1, "b0": 1.0, "beta03": 5.0},
      "nlsef": {"omega_c": 1.0}}, r"beta03 is not used by order = 1"),
    ({"structure": "LADRC", "eso": {"order": 4, "b0": 1.0}, "nlsef": {"omega_c": 1.0}},
     r"eso\.order"),
    ({"structure": "LADRC", "eso": {"order": 3, "b0": 1.0, "omega_o": 5.0},
      "nlsef": {"kp": 1.0, "kd": 3.0}}, r"nlsef\.kdd: required key is missing"),
])
def test_bad_combinations_are_one_line_errors(ctrl, pattern):
    with pytest.raises(ConfigError, match=pattern) as e:
        _scn({"name": "c", **ctrl})
    assert len(str(e.value).strip().splitlines()) <= 2      # "invalid scenario:" + the line


@pytest.mark.parametrize("n", [1, 3])
def test_c_export_refuses_orders_other_than_two_by_name(n, tmp_path):
    scn = _scn({"name": "c", "structure": "LADRC", "eso": {"order": n, "b0": 1.0},
                "nlsef": {"omega_c": 1.0}})
    with pytest.raises(ExportError, match=rf"eso\.order = {n} is not supported"):
        export_c(scn, "c", tmp_path)
