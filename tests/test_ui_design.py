"""The tuner's model without a browser: knobs and their schema bounds, the design's
overrides, baselines from the FOPDT fit and the robustness band."""

from __future__ import annotations

import math

import pytest
from pydantic import ValidationError

import tdeadrc
from tdeadrc.scenario.config import ESO, NLSEF, ConfigError
from tdeadrc.ui import actions
from tdeadrc.ui.knobs import knobs, parse_number
from tdeadrc.ui.session import Design


def test_knob_bounds_are_the_schemas():
    scn = tdeadrc.load_scenario("paper-4.4")
    ks = {k.path: k for k in knobs(scn, "TDE-PESO-ADRC")}
    # pydantic itself is the reference: a value the knob refuses, the model refuses too
    for path, model, bad, good in (("eso.a2", ESO, [0.0, 1.0001, -1.0], [1.0, 0.3]),
                                   ("nlsef.c", NLSEF, [0.0, -0.1], [1e-9, 5.0])):
        k = ks[path]
        field = path.split(".")[1]
        for v in bad:
            assert k.check(v) is not None
            with pytest.raises(ValidationError):
                model(**{field: v})
        for v in good:
            assert k.check(v) is None
            model(**{field: v})
    assert ks["nlsef.c"].log and ks["eso.b0"].log is False  # b0 may be negative
    assert ks["nlsef.c"].start == pytest.approx(0.07645) and ks["nlsef.c"].end == \
        pytest.approx(7.645)
    assert ks["eso.a2"].end == 1.0  # clipped to the schema's bound
    assert "tde.eta" in ks and "espo.omega_e" in ks and "sample_time" in ks
    assert all(not k.path.endswith(("kind", "order", "enabled")) for k in ks.values())


def test_pid_structures_show_pid_and_smith_fields_only():
    scn = tdeadrc.load_scenario("fopdt-benchmark")
    paths = {k.path for k in knobs(scn, "SP-PI")}
    assert {"pid.kp", "pid.ki", "smith.gain_factor", "smith.delay_factor"} <= paths
    assert not any(p.startswith(("eso.", "nlsef.", "td.")) for p in paths)
    assert not any(p.startswith("smith.") for p in (k.path for k in knobs(scn, "SIMC-PI")))


@pytest.mark.parametrize("text", ["abc", "nan", "inf", "", "1e400"])
def test_text_that_is_no_finite_number_is_refused(text):
    with pytest.raises(ValueError):
        parse_number(text)


def test_overrides_are_the_cli_set_arguments():
    d = Design("plant-pendulum", "LADRC")
    values = d.with_value("nlsef.omega_c", 5.5)
    scn = d.try_values(values)
    assert d.overrides() == ["controllers.LADRC.nlsef.omega_c=5.5"]
    ref = tdeadrc.load_scenario("plant-pendulum", ["controllers.LADRC.nlsef.omega_c=5.5"])
    assert scn.controller("LADRC") == ref.controller("LADRC")
    assert "--set controllers.LADRC.nlsef.omega_c=5.5" in d.cli_line()
    # refused values leave the design as it was
    with pytest.raises(ConfigError):
        d.try_values(d.with_value("eso.b0", 0.0))
    assert d.overrides() == ["controllers.LADRC.nlsef.omega_c=5.5"]


def test_design_knobs_keep_the_bandwidth_ratio():
    d = Design("plant-pendulum", "LADRC")
    dk = actions.design_knobs(d.scenario(), "LADRC")
    assert (dk.speed, dk.ratio) == (4.0, 7.5)
    v = actions.apply_design_knob(d, "speed", 8.0)
    assert v["LADRC"] == {"nlsef.omega_c": 8.0, "eso.omega_o": 60.0}
    v = actions.apply_design_knob(d, "robustness", 5.0)
    assert v["LADRC"] == {"nlsef.omega_c": 4.0, "eso.omega_o": 20.0}
    assert actions.design_knobs(tdeadrc.load_scenario("paper-4.4"), "TDE-PESO-ADRC").speed \
        is None


def test_simc_baseline_is_the_closed_form_of_the_fit():
    # 1/(10 s + 1) e^{-2 s}: SIMC with τc = θ gives kp = T/(K (τc + θ)) = 2.5, ki = kp/T
    d = Design("fopdt")
    table, how = actions.baseline_controller(d, "SIMC PI")
    m = actions.fopdt_of(d)
    assert m.K == pytest.approx(1.0, rel=1e-3) and m.T == pytest.approx(10.0, rel=1e-2)
    assert m.theta == pytest.approx(2.0, abs=0.11)
    kp = m.T / (m.K * 2 * m.theta)
    assert table["pid"]["kp"] == pytest.approx(kp, rel=1e-12)
    assert table["pid"]["ki"] == pytest.approx(kp / min(m.T, 8 * m.theta), rel=1e-12)
    ev, _ = actions.baseline(d, "SIMC PI")
    assert ev.result.status == "converged"


def test_band_equals_single_runs_of_its_variants():
    d = Design("fopdt-benchmark", "LADRC-1")
    params, what = actions.band_params(d, 20.0, 10.0, 4)
    assert set(params) == {"plant.output_delay", "plant.num.0"} or \
        set(params) == {"plant.input_delay", "plant.num.0"}
    b = actions.band(d, 20.0, 10.0, 4)
    assert b.n == 4
    # the worst ITAE over the variants, against tdeadrc.simulate of each variant
    scn = d.scenario()
    itaes = []
    for i in range(4):
        sets = [f"{k}={v[i]!r}" for k, v in params.items()]
        r = tdeadrc.simulate(tdeadrc.load_scenario("fopdt-benchmark", sets), "LADRC-1")
        itaes.append(r.metrics["itae"])
    assert b.worst["itae"] == max(itaes)
    assert math.isfinite(b.lo.min()) and (b.lo <= b.hi).all()
    assert scn is not None


def test_notebook_tuner_is_a_panel_object_and_refuses_a_bad_scenario():
    pn = pytest.importorskip("panel")
    import tdeadrc.ui

    view = tdeadrc.ui.tuner("fopdt-benchmark", controller="SP-PI")
    assert isinstance(view, pn.viewable.Viewable)
    with pytest.raises(ConfigError, match="no-such-scenario"):
        tdeadrc.ui.tuner("no-such-scenario")
