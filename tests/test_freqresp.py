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
