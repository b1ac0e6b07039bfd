"""Physics and structural invariants of the closed loop."""

import math

import numpy as np
import pytest
from scipy import linalg

import tdeadrc
from tdeadrc.scenario.config import Controller
from tdeadrc.scenario.load import with_values


def _sim(scn, name, **kw):
    return tdeadrc.simulate(scn, name, **kw)


def test_peso_equals_adrc_di_bit_for_bit_in_nominal_case(paper_results):
    res = paper_results("paper-4.1")
    a, p = res["ADRC-DI"], res["PESO-ADRC"]
    for ch in ("y", "u", "u_A", "z1", "z2", "z3"):
        assert np.array_equal(a.signals[ch], p.signals[ch]), ch
    assert np.array_equal(p.signals["delta_hat"], np.zeros_like(p.t))
    assert np.array_equal(p.signals["y_hat"], p.signals["y"])


def test_exact_model_predictor_does_not_hold_with_hysteresis(paper_results):
    # the invariant is specific to the nominal case: with hysteresis the predictor acts
    res = paper_results("paper-4.2")
    assert not np.array_equal(res["ADRC-DI"].y, res["PESO-ADRC"].y)
    assert np.max(np.abs(res["PESO-ADRC"].signals["delta_hat"])) > 1e-3


def test_same_input_same_numbers():
    scn = tdeadrc.load_scenario("paper-4.4")
    a = _sim(scn, "TDE-PESO-ADRC")
    b = _sim(scn, "TDE-PESO-ADRC")
    for ch in a.signals:
        assert np.array_equal(a.signals[ch], b.signals[ch])
    assert a.metrics == b.metrics
    c = _sim(scn, "TDE-PESO-ADRC", record=False)
    assert np.array_equal(c.y, a.y) and c.metrics == a.metrics


def _fhan(x1, x2, r, h):
    # Han (2009) form, transcribed independently of the package
    d = r * h
    d0 = h * d
    y = x1 + h * x2
    a0 = math.sqrt(d * d + 8 * r * abs(y))
    a = x2 + (a0 - d) / 2 * np.sign(y) if abs(y) > d0 else x2 + y / h
    return -r * np.sign(a) if abs(a) > d else -r * a / d


def _fal(e, a, d):
    return e / d ** (1 - a) if abs(e) <= d else abs(e) ** a * np.sign(e)


def _classical_adrc(T, dt):
    """Textbook ADRC (ESO fed the applied control, no delays) in plain Python."""
    A = np.array([[-3.0, 1.0], [-2.0, 0.0]])
    B = np.array([0.0, 2.0])
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2] = A, B
    E = linalg.expm(M * dt)
    Ad, Bd = E[:2, :2], E[:2, 2]
    c, h1, r, g0, b0, b0dc = 0.7645, 1.0831, 56.035, 0.3097, 3.1303, 1.0314
    x = np.zeros(2)
    z = np.zeros(3)
    v1 = v2 = 0.0
    n = int(round(T / dt)) + 1
    y = np.zeros(n)
    for k in range(n):
        y[k] = x[0]
        fv = _fhan(v1 - 1.0, v2, 100.0, 0.1)
        u0 = -_fhan(v1 - z[0], c * (v2 - z[1]), r, h1)
        u = u0 - g0 * b0dc * z[2]
        e = z[0] - y[k]
        z = z + dt * np.array([z[1] - 100 * e, z[2] - 300 * _fal(e, 0.5, 0.01) + b0 * u,
                               -1000 * _fal(e, 0.25, 0.01)])
        v1, v2 = v1 + dt * v2, v2 + dt * fv
        x = Ad @ x + Bd * u
    return y


def test_zero_delays_adrc_di_equals_classical_adrc():
    scn = tdeadrc.load_scenario("paper-4.1", ["plant.output_delay=0", "simulation.t_final=5"])
    di = with_values(scn, {"controllers.ADRC-DI.eso.design_delay": 0.0})
    classic = with_values(di, {"controllers.ADRC-DI.eso.input": "applied"})
    a, b = _sim(di, "ADRC-DI"), _sim(classic, "ADRC-DI")
    assert np.array_equal(a.y, b.y)
    ref = _classical_adrc(5.0, 0.001)
    np.testing.assert_allclose(a.y, ref, atol=1e-9)


def _ladrc_scenario(omega_c, omega_o, b0, dt=0.001, t_final=4.0):
    return tdeadrc.load_scenario({
        "name": "double-integrator",
        "simulation": {"dt": dt, "t_final": t_final},
        "plant": {"A": [[0.0, 1.0], [0.0, 0.0]], "B": [0.0, b0], "C": [1.0, 0.0],
                  "output_delay": 0.0},
        "controllers": [{"structure": "LADRC", "nlsef": {"omega_c": omega_c},
                         "eso": {"omega_o": omega_o, "b0": b0}}],
    })


def test_linear_adrc_poles_on_double_integrator():
    wc, wo, b0 = 3.0, 30.0, 2.0
    scn = _ladrc_scenario(wc, wo, b0)
    ctrl = scn.controllers[0]
    kp, kd = ctrl.nlsef.pd_gains()
    l1, l2, l3, _, _ = ctrl.eso.gains()
    # continuous closed loop, state (x1, x2, z1, z2, z3): u = (kp (r - z1) - kd z2 - z3)/b0
    K = np.array([0, 0, -kp, -kd, -1.0]) / b0
    Acl = np.zeros((5, 5))
    Acl[0, 1] = 1
    Acl[1] = b0 * K
    Acl[2] = [l1, 0, -l1, 1, 0]
    Acl[3] = np.array([l2, 0, -l2, 0, 1]) + b0 * K
    Acl[4] = [l3, 0, -l3, 0, 0]
    poles = np.sort_complex(np.linalg.eigvals(Acl))
    expected = np.array([-wo] * 3 + [-wc] * 2, dtype=complex)
    # repeated poles are ill-conditioned (error ~ eps^(1/3)): compare the polynomial instead
    np.testing.assert_allclose(np.poly(poles).real, np.poly(expected).real, rtol=1e-8)


@pytest.mark.parametrize("dt", [0.004, 0.001])
def test_linear_adrc_step_is_critically_damped_second_order(dt):
    wc, wo, b0 = 3.0, 30.0, 2.0
    res = _sim(_ladrc_scenario(wc, wo, b0, dt=dt), "LADRC")
    analytic = 1 - (1 + wc * res.t) * np.exp(-wc * res.t)
    err = np.max(np.abs(res.y - analytic))
    # the explicit-Euler observer is first order in dt: the error shrinks with the step
    assert err < 3.0 * dt
    assert res.metrics["overshoot"] < 0.5


def test_tde_limits_eta_zero_and_l_zero_double_the_input_gain():
    base = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=10"])
    tde = with_values(base, {"controllers.TDE-ADRC.tde.eta": 0.0,
                             "controllers.TDE-ADRC.tde.L": 0.0})
    doubled = with_values(base, {"plant.B": [0.0, 4.0]})
    # zeta = u_A(t): the plant receives 2 u_A, the ESO still b0 u_A(t - τd)
    a, b = _sim(tde, "TDE-ADRC"), _sim(doubled, "ADRC-DI")
    np.testing.assert_allclose(a.y, b.y, atol=1e-9)
    np.testing.assert_allclose(a.signals["zeta_hat"], a.signals["u_A"], atol=0)


def test_tde_small_eta_and_small_l_converge_to_the_limit():
    base = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=10"])
    lim = _sim(with_values(base, {"controllers.TDE-ADRC.tde.eta": 0.0,
                                  "controllers.TDE-ADRC.tde.L": 0.0}), "TDE-ADRC").y
    errs = []
    for eta, L in ((1e-3, 0.004), (1e-4, 0.002), (1e-5, 0.001)):
        y = _sim(with_values(base, {"controllers.TDE-ADRC.tde.eta": eta,
                                    "controllers.TDE-ADRC.tde.L": L}), "TDE-ADRC").y
        errs.append(np.max(np.abs(y - lim)))
    assert errs[0] > errs[1] > errs[2] > 0


def test_diverging_loop_is_a_result_not_an_exception():
    scn = tdeadrc.load_scenario("paper-4.1", ["plant.B=[0.0, -2.0]"])
    for name in ("ADRC-DI", "TDE-PESO-ADRC"):
        res = _sim(scn, name)
        assert res.status == "diverged" and not res.converged
        assert 0 < res.diverged_at < 20
        assert all(v is None for v in res.metrics.values())
        assert np.all(np.isfinite(res.y)) and len(res.y) == len(res.t)
        # the default bound is 100 x the reference amplitude (1 here)
        assert np.max(np.abs(res.y)) <= 100.0
        assert res.diverged_at == pytest.approx(len(res.t) * scn.simulation.dt)


def test_perturbation_keeps_state_continuous(paper_results):
    # the switch at 20 s changes the realisation but not the state: no jump in y
    y = paper_results("paper-4.3")["ADRC-DI"].y
    k = 20000
    assert abs(y[k + 1] - y[k]) < 1e-3
    # and it is identical to 4.2 before the switch (plus the delay lengthening)
    y42 = paper_results("paper-4.2")["ADRC-DI"].y
    assert np.array_equal(y[:k], y42[:k])


def test_alternative_readings_run_and_differ():
    base = tdeadrc.load_scenario("paper-4.2")
    ref = _sim(base, "TDE-ADRC").metrics["itae"]
    for ov in ("hysteresis.placement=\"additive\"", "hysteresis.method=\"euler\"",
               "controllers.TDE-ADRC.tde.ydd=\"eso\"", "controllers.TDE-ADRC.law={ kind = \"textbook\" }",
               "controllers.TDE-ADRC.tde.kind=\"classical\""):
        res = _sim(tdeadrc.load_scenario("paper-4.2", [ov]), "TDE-ADRC")
        assert res.metrics["itae"] != ref, ov
    euler = _sim(tdeadrc.load_scenario("paper-4.2", ["hysteresis.method=\"euler\""]), "ADRC-DI")
    exact = _sim(base, "ADRC-DI")
    for m in ("itae", "rise_time", "settling_time", "overshoot"):
        assert euler.metrics[m] == pytest.approx(exact.metrics[m], rel=0.01), m


def test_predictor_options_run_and_predict():
    for ov in ("controllers.PESO-ADRC.espo.input=\"applied\"",
               "controllers.PESO-ADRC.espo.discretization=\"euler\""):
        res = _sim(tdeadrc.load_scenario("paper-4.1", [ov]), "PESO-ADRC")
        assert res.converged and res.metrics["itae"] < 0.7, ov
        assert np.max(np.abs(res.y - res.signals["y_hat"])) < 1e-3, ov


def test_model_free_predictor_tracks_at_moderate_bandwidth():
    # the model-free ESPO closes its correction through the delay τd, so its bandwidth is
    # limited (at ωe = 3 with τd = 0.1 s it oscillates); at ωe = 2 it predicts and settles
    scn = tdeadrc.load_scenario("paper-4.1", ["controllers.PESO-ADRC.espo.kind=\"model_free\"",
                                              "controllers.PESO-ADRC.espo.omega_e=2.0"])
    res = _sim(scn, "PESO-ADRC")
    late = res.t > 15
    assert res.converged and res.metrics["settling_time"] is not None
    assert np.max(np.abs(res.y[late] - res.signals["y_hat"][late])) < 1e-3
    osc = _sim(tdeadrc.load_scenario("paper-4.1", [
        "controllers.PESO-ADRC.espo.kind=\"model_free\""]), "PESO-ADRC")
    assert osc.metrics["settling_time"] is None and osc.status == "oscillating"


def test_saturation_bounds_the_actuator():
    scn = tdeadrc.load_scenario("paper-4.1", [
        "controllers.ADRC-DI.saturation.enabled=true",
        "controllers.ADRC-DI.saturation.u_min=-0.6",
        "controllers.ADRC-DI.saturation.u_max=0.6"])
    res = _sim(scn, "ADRC-DI")
    assert np.max(res.signals["u_p"]) <= 0.6 and np.min(res.signals["u_p"]) >= -0.6
    assert np.max(res.signals["u"]) > 0.6  # the controller asked for more


def test_hysteresis_on_a_state_equation():
    res = _sim(tdeadrc.load_scenario("paper-4.2", ["hysteresis.placement=\"state\""]), "ADRC-DI")
    assert res.converged
    assert np.array_equal(res.signals["u_p"], res.signals["u"])  # the input path is clean
    assert np.max(np.abs(res.signals["w"])) > 0


def test_controller_defaults_follow_structure():
    lin = Controller(structure="LADRC")
    assert (lin.td.kind, lin.nlsef.kind, lin.eso.kind, lin.law.kind) == \
        ("none", "linear", "linear", "textbook")
    assert Controller(structure="TDE-PESO-ADRC").uses_predictor
    assert not Controller(structure="ADRC-DI").uses_tde
