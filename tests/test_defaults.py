"""Neutral schema defaults, the derived controller defaults, refused unused settings, and the
warnings about a scenario (issue 8 §2).

The derived values are checked against the design they are meant to reproduce, written
out here: the critically damped PD ``u0 = ωc² e1 + 2 ωc e2`` and the observer with all
poles at ``−ωo`` (characteristic polynomial ``(s + ωo)³``).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import tdeadrc
from tdeadrc.blocks.han import fhan
from tdeadrc.scenario.checks import (
    ControlLawWarning,
    DiscretizationWarning,
    TdeadrcWarning,
    scenario_warnings,
)
from tdeadrc.scenario.config import ConfigError
from tdeadrc.scenario.load import shipped_names, with_values

MOTOR = {"num": [10.0], "den": [0.05, 1.0, 0.0], "input_delay": 0.02}   # ÿ = −20ẏ + 200u


def _scn(controllers, plant=MOTOR, **extra):
    return tdeadrc.load_scenario({"name": "u", "plant": plant, "controllers": controllers,
                                  **extra})


def _err(controllers, plant=MOTOR, **extra) -> str:
    with pytest.raises(ConfigError) as e:
        _scn(controllers, plant, **extra)
    return str(e.value)


# ---- neutral schema ------------------------------------------------------------------------

def test_plant_has_no_default_and_no_delay():
    with pytest.raises(ConfigError, match="plant: required key is missing"):
        tdeadrc.load_scenario({"name": "x", "controllers": [
            {"structure": "LADRC", "nlsef": {"omega_c": 1.0}, "eso": {"b0": 1.0}}]})
    scn = _scn([{"structure": "LADRC", "nlsef": {"omega_c": 1.0}, "eso": {"b0": 1.0}}],
               plant={"num": [1.0], "den": [1.0, 1.0]})
    assert (scn.plant.input_delay, scn.plant.output_delay) == (0.0, 0.0)
    assert scn.controllers[0].eso.design_delay == 0.0


def test_b0_is_required_and_the_hint_is_the_plant_gain():
    msg = _err([{"structure": "ADRC-DI", "nlsef": {"omega_c": 10.0}}])
    # 10/(0.05 s² + s): ÿ = −20 ẏ + (10/0.05) u, the high-frequency gain is 200
    assert "controllers[0].eso.b0: required key is missing" in msg and "C·A·B = 200" in msg
    msg = _err([{"structure": "TDE-ADRC", "nlsef": {"omega_c": 10.0}}])
    assert "2·C·A·B = 400" in msg
    msg = _err([{"structure": "LADRC", "nlsef": {"omega_c": 1.0}}],
               plant={"num": [1.0], "den": [10.0, 1.0]})
    assert "relative degree 1" in msg and "2K/(Tτ)" in msg


def test_bandwidth_is_required_when_no_gains_are_given():
    assert "controllers[0].nlsef.omega_c: required key is missing" in _err(
        [{"structure": "ADRC-DI", "eso": {"b0": 200.0}}])
    assert "controllers[0].nlsef.omega_c: required key is missing" in _err(
        [{"structure": "LADRC", "eso": {"b0": 200.0}}])
    # gains without a bandwidth: the observer bandwidth is then required
    assert "controllers[0].eso.omega_o: required key is missing" in _err(
        [{"structure": "LADRC", "nlsef": {"kp": 1.0, "kd": 2.0}, "eso": {"b0": 200.0}}])


# ---- derived defaults ------------------------------------------------------------------------

def test_linear_blocks_follow_the_bandwidths():
    wc = 12.5
    scn = _scn([{"structure": "TDE-LADRC", "nlsef": {"omega_c": wc}, "eso": {"b0": 200.0}}],
               simulation={"dt": 0.0005})
    c = scn.controllers[0]
    wo = 5 * wc
    assert c.nlsef.pd_gains() == (wc**2, 2 * wc)
    A_o = np.array([[-c.eso.beta01, 1, 0], [-c.eso.beta02, 0, 1], [-c.eso.beta03, 0, 0]])
    np.testing.assert_allclose(np.poly(A_o), [1, 3 * wo, 3 * wo**2, wo**3], rtol=1e-12)
    assert c.eso.design_delay == 0.02                        # the plant's delay
    assert c.tde.L == 0.0005 and c.tde.eta == 0.0 and c.td.kind == "none"
    assert c.law.kind == "textbook" and c.law.g0 is None


def test_nonlinear_blocks_have_the_linear_design_in_their_linear_zones():
    wc, amp = 4.0, 2.0
    scn = _scn([{"structure": "ADRC-DI", "nlsef": {"omega_c": wc}, "eso": {"b0": 200.0}}],
               reference={"amplitude": amp})
    c = scn.controllers[0]
    n, e = c.nlsef, c.eso
    # NLSEF: −fhan(e1, c e2, r, h1) equals the critically damped PD for small errors
    for e1, e2 in ((0.01, -0.02), (-0.3, 0.5), (1.0, 0.0)):
        assert -fhan(e1, n.c * e2, n.r, n.h1) == pytest.approx(wc**2 * e1 + 2 * wc * e2,
                                                               rel=1e-12)
    # ... and stays linear for errors up to ten reference amplitudes
    assert n.r * n.h1**2 == pytest.approx(10 * amp)
    # ESO: fal(e) = e/δ^(1−a) inside |e| ≤ δ, so β·fal = the bandwidth gains there
    wo = 5 * wc
    assert e.delta == pytest.approx(0.01 * amp) and (e.a2, e.a3) == (0.5, 0.25)
    lin = (e.beta01, e.beta02 / e.delta ** (1 - e.a2), e.beta03 / e.delta ** (1 - e.a3))
    np.testing.assert_allclose(lin, (3 * wo, 3 * wo**2, wo**3), rtol=1e-12)


def test_paper_law_defaults_give_the_textbook_loop():
    # with law.kind = "paper" the feedback is in control units: the derived gains are
    # divided by b0 and g0 b0dc = 1/b0, so the loop is the textbook one
    base = {"structure": "LADRC", "nlsef": {"omega_c": 12.5}, "eso": {"b0": 200.0}}
    scn = _scn([base, {**base, "name": "paper-law", "law": {"kind": "paper"}}],
               simulation={"t_final": 1.0})
    p = scn.controller("paper-law")
    assert p.law.g0 * p.law.b0dc * p.eso.b0 == pytest.approx(1.0, rel=1e-15)
    a, b = (tdeadrc.simulate(scn, n).y for n in ("LADRC", "paper-law"))
    assert np.max(np.abs(a - b)) < 1e-9 and np.max(np.abs(a)) > 0.5


def test_predictor_and_classical_tde_defaults():
    scn = _scn([{"structure": "TDE-PESO-ADRC", "nlsef": {"omega_c": 10.0},
                 "eso": {"b0": 200.0}, "tde": {"kind": "classical"}}])
    c = scn.controllers[0]
    assert c.espo.omega_e == pytest.approx(50.0 / 5) and c.tde.eta == pytest.approx(1 / 200)


def test_explicit_values_win_and_contradictions_are_refused():
    scn = _scn([{"structure": "ADRC-DI", "nlsef": {"omega_c": 10.0, "c": 0.8, "r": 7.0},
                 "eso": {"b0": 200.0, "beta01": 120.0, "design_delay": 0.0}}])
    c = scn.controllers[0]
    assert (c.nlsef.c, c.nlsef.r, c.eso.beta01, c.eso.design_delay) == (0.8, 7.0, 120.0, 0.0)
    assert c.eso.beta02 == pytest.approx(3 * 50.0**2 * 0.01**0.5)   # still derived
    assert "nlsef.c" not in c.derived() and "nlsef.h1" in c.derived()
    msg = _err([{"structure": "ADRC-DI", "nlsef": {"omega_c": 10.0, "h1": 0.2},
                 "eso": {"b0": 200.0}}])
    assert "controllers[0].nlsef.h1 = 0.2 contradicts nlsef.omega_c = 10.0" in msg
    msg = _err([{"structure": "LADRC", "nlsef": {"omega_c": 10.0},
                 "eso": {"b0": 200.0, "omega_o": 30.0, "beta01": 60.0}}])
    assert "controllers[0].eso.beta01 = 60.0 contradicts eso.omega_o = 30.0" in msg


def test_derived_values_follow_a_changed_source():
    scn = _scn([{"structure": "ADRC-DI", "nlsef": {"omega_c": 10.0}, "eso": {"b0": 200.0}}])
    s2 = with_values(scn, {"controllers.0.nlsef.omega_c": 5.0, "plant.input_delay": 0.03})
    c = s2.controllers[0]
    assert c.nlsef.h1 == pytest.approx(0.2) and c.eso.omega_o == pytest.approx(25.0)
    assert c.eso.design_delay == pytest.approx(0.03)
    # the paper gives its design delay: it stays 0.1 s when the plant delay moves (4.6)
    paper = tdeadrc.load_scenario("paper-4.6")
    moved = with_values(paper, {"plant.output_delay": 0.15})
    assert all(c.eso.design_delay == 0.1 for c in moved.controllers)


@pytest.mark.parametrize("name", [n for n in shipped_names()
                                  if n.startswith(("paper-4", "study-"))])
def test_paper_scenarios_spell_out_every_value(name):
    # nothing of the paper comes from a default: no value of its controllers is derived
    with warnings.catch_warnings():
        warnings.simplefilter("error", TdeadrcWarning)
        scn = tdeadrc.load_scenario(name)
    for c in scn.controllers:
        assert c.derived() == {}, (c.name, c.derived())
        assert c.law.kind == "paper" and c.td.kind == "han" and c.eso.b0 == 3.1303
    assert scn.plant.output_delay == 0.1


# ---- settings the structure does not use -----------------------------------------------------

@pytest.mark.parametrize("override, needle", [
    ("controllers.ADRC-DI.tde.eta=0.5", "controllers[0].tde: TDE settings given for structure "
                                        "ADRC-DI"),
    ("controllers.PESO-ADRC.tde.eta=0.5", "controllers[2].tde: TDE settings"),
    ("controllers.TDE-ADRC.espo.omega_e=3", "controllers[1].espo: predictor (ESPO) settings "
                                            "given for structure TDE-ADRC"),
    ("controllers.ADRC-DI.nlsef.kp=1.0", "controllers[0].nlsef.kp = 1.0: kp is not used by "
                                         "nlsef kind = 'fhan'"),
    ("controllers.ADRC-DI.td.kind=\"none\"", "controllers[0].td.r0 = 100.0: r0 is not used"),
    ("controllers.ADRC-DI.eso.kind=\"linear\"", "controllers[0].eso.a2 = 0.5: a2 is not used"),
    ("controllers.ADRC-DI.law.kind=\"textbook\"", "controllers[0].law.g0 = 0.3097: g0 is not "
                                                  "used"),
    ("plant.D=0.0", "plant.D = 0.0"),
])
def test_unused_settings_are_errors_naming_the_key(override, needle):
    data = tdeadrc.scenario.load.read_raw("paper-4.1")[0]
    if override.startswith("plant.D"):
        data["plant"] = {"num": [2.0], "den": [1.0, 3.0, 2.0], "output_delay": 0.1}
    with pytest.raises(ConfigError) as e:
        tdeadrc.load_scenario(data, [override])
    assert needle in str(e.value)


def test_linear_blocks_refuse_nonlinear_settings():
    msg = _err([{"structure": "LADRC", "nlsef": {"omega_c": 1.0, "h1": 1.0},
                 "eso": {"b0": 1.0, "delta": 0.01}}])
    assert "controllers[0].nlsef.h1 = 1.0: h1 is not used by nlsef kind = 'linear'" in msg
    assert "controllers[0].eso.delta = 0.01: delta is not used by eso kind = 'linear'" in msg


# ---- warnings --------------------------------------------------------------------------------

def _categories(scn):
    return [cat for cat, _ in scenario_warnings(scn)]


def _quiet(*args, **kw):
    """:func:`_scn` without issuing the warnings (the tests ask for them directly)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TdeadrcWarning)
        return _scn(*args, **kw)


@pytest.mark.parametrize("product, warns", [(1.02, True), (0.985, True), (1.005, False),
                                            (0.9991, False)])
def test_paper_law_off_its_zero_offset_condition_warns(product, warns):
    b0, b0dc = 3.1303, 1.0314
    raw = tdeadrc.scenario.load.read_raw("paper-4.1")[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TdeadrcWarning)
        data = tdeadrc.load_scenario(raw, ["controllers.ADRC-DI.law.g0=" +
                                           repr(product / (b0 * b0dc))]).given()
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        tdeadrc.scenario.config.validate_scenario(data)
    law = [w for w in rec if issubclass(w.category, ControlLawWarning)]
    assert bool(law) == warns
    if warns:
        assert "controllers[0] (ADRC-DI)" in str(law[0].message)


@pytest.mark.parametrize("wo_dt, warns", [(1.9, False), (2.1, True)])
def test_euler_eso_stability_limit_of_the_bandwidth_design(wo_dt, warns):
    # all poles at −ωo: Euler's update matrix has the eigenvalue 1 − ωo dt (triple), so it
    # is stable exactly when ωo dt < 2
    dt = 0.1
    scn = _quiet([{"structure": "LADRC", "nlsef": {"omega_c": 1.0},
                 "eso": {"b0": 1.0, "omega_o": wo_dt / dt}}],
               plant={"num": [1.0], "den": [1.0, 1.0, 0.0]}, simulation={"dt": dt})
    assert (DiscretizationWarning in _categories(scn)) == warns


@pytest.mark.parametrize("wo_dt, warns", [(1.0, False), (1.9, False), (2.1, True)])
def test_euler_eso_stability_limit_of_the_first_order_design(wo_dt, warns):
    # first-order LADRC: a 2-state ESO, poles at −ωo, Euler eigenvalue 1 − ωo dt (double);
    # it used to be checked as a 3-state ESO with l3 = 0, whose eigenvalue 1 always warned
    dt = 0.1
    scn = _quiet([{"structure": "LADRC", "nlsef": {"omega_c": 0.3},
                 "eso": {"order": 1, "b0": 0.1, "omega_o": wo_dt / dt}}],
               plant={"num": [1.0], "den": [10.0, 1.0]}, simulation={"dt": dt})
    assert (DiscretizationWarning in _categories(scn)) == warns


def test_euler_eso_check_matches_the_eigenvalues_of_the_update_matrix():
    rng = np.random.default_rng(5)
    dt = 0.01
    seen = set()
    for _ in range(40):
        b1, b2, b3 = rng.uniform(1, 400), rng.uniform(1, 3e4), rng.uniform(1, 5e5)
        scn = _quiet([{"structure": "ADRC-DI", "nlsef": {"omega_c": 1.0},
                     "eso": {"b0": 1.0, "beta01": b1, "beta02": b2, "beta03": b3,
                             "delta": 0.05}}], simulation={"dt": dt})
        l1, l2, l3 = b1, b2 * 0.05**-0.5, b3 * 0.05**-0.75
        M = np.eye(3) + dt * np.array([[-l1, 1, 0], [-l2, 0, 1], [-l3, 0, 0]])
        unstable = bool(np.max(np.abs(np.linalg.eigvals(M))) >= 1)
        assert (DiscretizationWarning in _categories(scn)) == unstable
        seen.add(unstable)
    assert seen == {True, False}


@pytest.mark.parametrize("dt_h0, warns", [(1.9, False), (2.1, True)])
def test_euler_td_stability_limit(dt_h0, warns):
    # the TD's linear zone has the double pole −1/h0: Euler is stable iff dt/h0 < 2
    dt = 0.01
    scn = _quiet([{"structure": "LADRC", "td": {"kind": "han", "h0": dt / dt_h0},
                 "nlsef": {"omega_c": 1.0}, "eso": {"b0": 200.0}}], simulation={"dt": dt})
    assert (DiscretizationWarning in _categories(scn)) == warns


def test_warnings_are_issued_once_per_load_with_their_category():
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        tdeadrc.load_scenario("paper-4.1", ["controllers.ADRC-DI.eso.b0=3.5"])
    cats = [w.category for w in rec]
    assert cats == [ControlLawWarning]
    assert issubclass(ControlLawWarning, TdeadrcWarning) and \
        issubclass(TdeadrcWarning, UserWarning)


def test_cli_prints_a_warning_once_on_one_line(capsys):
    from tdeadrc.cli.main import _show_warning, main

    assert main(["show", "paper-4.1", "--set", "controllers.ADRC-DI.eso.b0=3.5"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("warning: ControlLawWarning: controllers[0]")
    show = _show_warning(set())
    for _ in range(3):
        show("same", DiscretizationWarning, "f.py", 1)
    assert capsys.readouterr().err == "warning: DiscretizationWarning: same\n"


def test_cli_unused_setting_exits_2_naming_the_key(capsys):
    from tdeadrc.cli.main import main

    assert main(["run", "paper-4.1", "--set", "controllers.ADRC-DI.tde.eta=0.5"]) == 2
    err = capsys.readouterr().err
    assert "controllers[0].tde: TDE settings given for structure ADRC-DI" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1  # one line
