"""The linearised loop: invariants of its blocks and agreement with independent routes."""

import math

import control
import numpy as np
import pytest

import tdeadrc
from tdeadrc.analysis.freqresp import LinearizationError, LinearLoop
from tdeadrc.analysis.margins import allmargin

W = np.geomspace(1e-2, 300.0, 400)


def _scn(name="paper-4.1", overrides=()):
    return tdeadrc.load_scenario(name, list(overrides))


@pytest.mark.parametrize("ctrl", ["ADRC-DI", "TDE-ADRC", "PESO-ADRC", "TDE-PESO-ADRC"])
def test_break_point_does_not_change_siso_loop(ctrl):
    ll = LinearLoop(_scn(), ctrl)
    np.testing.assert_allclose(ll.loop(W, "input"), ll.loop(W, "output"), rtol=1e-13)


@pytest.mark.parametrize("ctrl", ["ADRC-DI", "TDE-PESO-ADRC"])
def test_plant_delay_enters_as_exact_exponential(ctrl):
    a = LinearLoop(_scn(), ctrl).loop(W)
    b = LinearLoop(_scn(overrides=["plant.output_delay=0.25"]), ctrl).loop(W)
    np.testing.assert_allclose(b, a * np.exp(-1j * W * 0.15), rtol=1e-10)


def test_nominal_peso_closed_loop_equals_adrc_di():
    # with the exact nominal model the predictor gives ŷ = y and δ̂ = 0, so the reference
    # response of PESO-ADRC is that of ADRC with delayed input (the loops themselves differ)
    scn = _scn()
    a, p = LinearLoop(scn, "ADRC-DI"), LinearLoop(scn, "PESO-ADRC")
    np.testing.assert_allclose(p.closed_loop(W), a.closed_loop(W), rtol=1e-7)
    assert np.max(np.abs(p.loop(W) / a.loop(W) - 1.0)) > 0.1


def test_static_offset_matches_simulation(paper_results):
    # paper law u_A = u0 − g0 b0DC z3 with g0 b0DC ≠ 1/b0 leaves a tiny offset; textbook none
    ll = LinearLoop(_scn(), "ADRC-DI")
    T0 = ll.closed_loop(np.array([0.0]))[0].real
    y_end = paper_results("paper-4.1")["ADRC-DI"].y[-1]
    assert abs(1.0 - T0) > 1e-5
    assert T0 == pytest.approx(y_end, abs=1e-6)
    tb = LinearLoop(_scn(overrides=["controllers.ADRC-DI.law={ kind = \"textbook\" }"]), "ADRC-DI")
    assert tb.closed_loop(np.array([0.0]))[0].real == pytest.approx(1.0, abs=1e-12)


def test_integrators_of_the_controller_are_found():
    scn = _scn()
    assert LinearLoop(scn, "ADRC-DI").open_loop_poles() == (0, 0)
    assert LinearLoop(scn, "PESO-ADRC").open_loop_poles() == (0, 1)  # predictor's d̂
    tb = _scn(overrides=["controllers.ADRC-DI.law={ kind = \"textbook\" }"])
    assert LinearLoop(tb, "ADRC-DI").open_loop_poles() == (0, 1)     # exact integral action


@pytest.mark.parametrize("name,ctrl", [("paper-4.1", "TDE-ADRC"), ("paper-4.1", "PESO-ADRC"),
                                       ("paper-4.2", "TDE-PESO-ADRC"),
                                       ("paper-4.2", "PESO-ADRC")])
@pytest.mark.parametrize("mode", ["continuous", "discrete"])
def test_nyquist_verdict_equals_closed_loop_root_count(name, ctrl, mode):
    ll = LinearLoop(_scn(name), ctrl, mode)
    m = ll.margins()
    assert m.reliable
    assert m.closed_loop_unstable_poles == ll.closed_loop_unstable_poles()


def test_unstable_loop_is_reported_unstable():
    m = LinearLoop(_scn("paper-4.2"), "TDE-PESO-ADRC").margins()  # ωe = 4, η = L = 0.001
    assert m.closed_loop_stable is False and m.nyquist_encirclements == 2


def test_discrete_model_approaches_continuous_at_low_frequency():
    scn = _scn()
    for ctrl in ("TDE-ADRC", "TDE-PESO-ADRC"):
        c = LinearLoop(scn, ctrl, "continuous").loop(W)
        d = LinearLoop(scn, ctrl, "discrete").loop(W)
        low = W < 10.0
        assert np.max(np.abs(d[low] / c[low] - 1.0)) < 0.02
        assert np.max(np.abs(d / c - 1.0)) > np.max(np.abs(d[low] / c[low] - 1.0))


# the paper's plant without its delay, linear ADRC set by its bandwidths
DELAY_FREE = {
    "name": "delay-free", "plant": {"A": [[-3.0, 1.0], [-2.0, 0.0]], "B": [0.0, 2.0],
                                    "C": [1.0, 0.0]},
    "controllers": [
        {"structure": "LADRC", "nlsef": {"omega_c": 2.0}, "eso": {"omega_o": 20.0, "b0": 2.5}},
        {"structure": "TDE-LADRC", "nlsef": {"omega_c": 2.0},
         "eso": {"omega_o": 20.0, "b0": 2.5}, "tde": {"L": 0.0, "eta": 0.01}}]}


@pytest.mark.parametrize("ctrl", ["LADRC", "TDE-LADRC"])
def test_to_tf_of_delay_free_loop(ctrl):
    scn = tdeadrc.load_scenario(DELAY_FREE)
    ll = LinearLoop(scn, ctrl)
    tf = ll.to_tf()
    np.testing.assert_allclose(tf(1j * W), ll.loop(W), rtol=1e-7)
    P, k = ll.open_loop_poles()
    assert k == 1  # the textbook law of linear ADRC has exact integral action
    ours = allmargin(lambda w: ll.loop(w), open_loop_unstable_poles=P, poles_at_origin=k,
                     omega_max=1e4)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(tf)
    assert ours.phase_margin_deg == pytest.approx(pm, rel=1e-6)
    assert ours.gain_crossover_rad_s == pytest.approx(wgc, rel=1e-6)
    assert ours.closed_loop_stable == bool(np.all(control.feedback(tf, 1).poles().real < 0))


def test_to_tf_refuses_delays_and_frd_export():
    ll = LinearLoop(_scn(), "TDE-ADRC")
    with pytest.raises(LinearizationError, match="delays"):
        ll.to_tf()
    frd = ll.to_frd(W)
    assert isinstance(frd, control.FrequencyResponseData)
    # frd.eval(ω) reads the stored points back (attribute names differ across releases)
    np.testing.assert_allclose(np.asarray(frd.eval(W)).reshape(-1), ll.loop(W), rtol=1e-14)


def test_bad_input_is_refused():
    scn = _scn(overrides=["controllers.TDE-ADRC.tde.kind=\"classical\""])
    with pytest.raises(LinearizationError, match="tde.kind"):
        LinearLoop(scn, "TDE-ADRC")
    with pytest.raises(LinearizationError, match="mode"):
        LinearLoop(_scn(), "ADRC-DI", mode="laplace")
    with pytest.raises(KeyError):
        LinearLoop(_scn(), "NOPE")
    with pytest.raises(LinearizationError, match="break"):
        LinearLoop(_scn(), "ADRC-DI").loop(W, at="middle")


# ---- a grid evaluation is the pointwise one -----------------------------------------------
# The margin routines evaluate the loop on whole grids and pool the bisection steps of many
# crossovers into one call; that relies on the response at a frequency not depending on
# the other frequencies of the call.
GRID_PLANT = {"num": [1.0], "den": [1.0, 2.0, 1.0], "output_delay": 0.05}
GRID_CONTROLLERS = {
    "ADRC-DI": {"structure": "ADRC-DI", "td": {"kind": "han"}, "nlsef": {"omega_c": 3.0},
                "eso": {"b0": 1.0}},
    "TDE-ADRC": {"structure": "TDE-ADRC", "nlsef": {"omega_c": 2.0}, "eso": {"b0": 1.0},
                 "tde": {"eta": 0.001, "L": 0.003}},
    "PESO-ADRC": {"structure": "PESO-ADRC", "nlsef": {"omega_c": 2.0}, "eso": {"b0": 1.0},
                  "espo": {"omega_e": 3.0}},
    "TDE-PESO-ADRC": {"structure": "TDE-PESO-ADRC", "nlsef": {"omega_c": 2.0},
                      "eso": {"b0": 1.0}, "tde": {"eta": 0.001}},
    "LADRC": {"structure": "LADRC", "nlsef": {"omega_c": 3.0},
              "eso": {"b0": 1.0, "omega_o": 15.0}},
    "LADRC-1": {"structure": "LADRC", "nlsef": {"omega_c": 1.0},
                "eso": {"order": 1, "b0": 0.5, "omega_o": 5.0}},
    "LADRC-ZOH-Ts": {"structure": "LADRC", "nlsef": {"omega_c": 3.0}, "sample_time": 0.004,
                     "eso": {"b0": 1.0, "omega_o": 15.0, "discretization": "zoh",
                             "design_delay": 0.048}},  # the plant's 0.05 s: 12.5 samples
    "TDE-LADRC": {"structure": "TDE-LADRC", "nlsef": {"omega_c": 3.0},
                  "eso": {"b0": 1.0, "omega_o": 15.0}, "tde": {"eta": 0.002, "L": 0.002}},
    "PID": {"structure": "PID", "pid": {"kp": 2.0, "ki": 1.0, "kd": 0.3, "tf": 0.05}},
    "SP-PID": {"structure": "SP-PID", "pid": {"kp": 1.0, "ki": 0.5, "kd": 0.1, "tf": 0.02}},
    "FSP-PID": {"structure": "FSP-PID", "pid": {"kp": 1.0, "ki": 0.5},
                "smith": {"filter_tf": 0.1, "filter_lead": 0.3}},
}


def _grid_scn(kind, plant=GRID_PLANT, dt=0.001, **ctrl):
    c = {"name": "c", **GRID_CONTROLLERS[kind]}
    for block, values in ctrl.items():
        c[block] = {**c.get(block, {}), **values}
    return tdeadrc.load_scenario({"name": "g", "simulation": {"dt": dt, "t_final": 4.0},
                                  "plant": plant, "controllers": [c]})


@pytest.mark.parametrize("mode", ["continuous", "discrete"])
@pytest.mark.parametrize("kind", list(GRID_CONTROLLERS))
def test_response_on_a_grid_is_the_pointwise_response(kind, mode):
    ll = LinearLoop(_grid_scn(kind), "c", mode)
    rng = np.random.default_rng(7)
    # unsorted, with repeats, up to the Nyquist frequency of the sampled loop
    w = np.concatenate([np.geomspace(1e-3, math.pi / ll.dt, 120), rng.uniform(0.1, 50.0, 40)])
    w = rng.permutation(np.concatenate([w, w[:5]]))
    fns = {"loop": ll.loop, "closed_loop": ll.closed_loop, "sensitivity": ll.sensitivity,
           "disturbance": ll.disturbance_response, "det": ll.controller_determinant,
           "C_r": lambda x: ll.controller_response(x)[0],
           "C_y": lambda x: ll.controller_response(x)[1]}
    for name, f in fns.items():
        grid = f(w)
        point = np.concatenate([f(w[i:i + 1]) for i in range(w.size)])
        chunks = np.concatenate([f(w[i:i + 7]) for i in range(0, w.size, 7)])
        assert np.all(np.isfinite(grid)), name
        np.testing.assert_allclose(grid, point, rtol=1e-13, atol=0, err_msg=name)
        np.testing.assert_allclose(grid, chunks, rtol=1e-13, atol=0, err_msg=name)
    # the loop transfer solves for C_y alone: the same C_y
    Cy = ll.controller_response(w)[1]
    P = ll.plant_response(w)
    np.testing.assert_allclose(ll.loop(w), Cy * P, rtol=1e-13, atol=0)


def _ladrc_cy(wc, wo, b0, ts=None):
    """``C_y`` of linear ADRC (textbook law, r = 0) written out here: ``u = −K ẑ`` around
    the ESO ``ż = A ẑ + l (y − ẑ1) + e2 b0 u``; Euler at ``ts`` when given."""
    A = np.diag([1.0, 1.0], 1)
    B = np.array([[0.0], [1.0], [0.0]])
    C = np.array([[1.0, 0.0, 0.0]])
    l = np.array([[3 * wo], [3 * wo**2], [wo**3]])
    K = np.array([[wc * wc, 2.0 * wc, 1.0]]) / b0
    Ac = A - l @ C - B * b0 @ K
    if ts is None:
        return control.ss(Ac, l, K, 0.0)           # −u = K ẑ
    return control.ss(np.eye(3) + ts * Ac, ts * l, K, 0.0, ts)


def test_grid_response_equals_python_control_continuous():
    # LADRC and PID, exact plant delay as the factor e^{-jωτ}
    w = np.geomspace(1e-3, 1e3, 500)
    tau = GRID_PLANT["output_delay"]
    P = control.tf([1.0], [1.0, 2.0, 1.0])
    delay = np.exp(-1j * w * tau)
    # the ESO without input delay (its design delay defaults to the plant's)
    ll = LinearLoop(_grid_scn("LADRC", eso={"design_delay": 0.0}), "c")
    ref = control.frequency_response(_ladrc_cy(3.0, 15.0, 1.0) * P, w).complex.reshape(-1)
    np.testing.assert_allclose(ll.loop(w), ref * delay, rtol=1e-10)
    s = control.tf("s")
    Cpid = 2.0 + 1.0 / s + 0.3 * s / (0.05 * s + 1)
    ref = control.frequency_response(Cpid * P, w).complex.reshape(-1)
    np.testing.assert_allclose(LinearLoop(_grid_scn("PID"), "c").loop(w), ref * delay,
                               rtol=1e-10)


def test_grid_response_equals_python_control_discrete():
    # LADRC (Euler ESO), PID and SP-PID sampled at h; the plant delay is m whole samples
    h, m = 0.01, 5
    plant = {**GRID_PLANT, "output_delay": m * h}
    w = np.geomspace(1e-3, math.pi / h, 500)
    P = control.sample_system(control.tf([1.0], [1.0, 2.0, 1.0]), h, "zoh")
    zm = control.tf([1.0], [1.0] + [0.0] * m, h)
    z = control.tf([1.0, 0.0], [1.0], h)

    def response(sys):
        return control.frequency_response(sys, w).complex.reshape(-1)

    ll = LinearLoop(_grid_scn("LADRC", plant, h, eso={"design_delay": 0.0}), "c", "discrete")
    np.testing.assert_allclose(ll.loop(w), response(_ladrc_cy(3.0, 15.0, 1.0, h) * P * zm),
                               rtol=1e-9)
    # forward-Euler integral, backward-Euler filtered derivative (blocks/pid.py)
    kp, ki, kd, tf = 1.0, 0.5, 0.1, 0.02
    Cpid = kp + ki * h / (z - 1) + kd * (z - 1) / ((tf + h) * z - tf)
    ll = LinearLoop(_grid_scn("SP-PID", plant, h), "c", "discrete")
    # Smith predictor with the nominal model: y_p = y + G_m (1 − z^{-m}) u
    Cy = response(Cpid) / (1.0 + response(Cpid) * response(P) * (1.0 - response(zm)))
    np.testing.assert_allclose(ll.controller_response(w)[1], Cy, rtol=1e-9)
    np.testing.assert_allclose(ll.loop(w), Cy * response(P * zm), rtol=1e-9)
