"""The tuner's optimiser settings, band variants and legend, without a browser.

References: the ``tdeadrc tune`` CLI's own error line, the shipped scenario files read with
``tomllib``, and Bokeh's legend model.
"""

from __future__ import annotations

import io
import tomllib
from contextlib import redirect_stderr
from pathlib import Path

import numpy as np
import pytest

import tdeadrc
from tdeadrc.scenario.config import ConfigError
from tdeadrc.ui import actions, tuning
from tdeadrc.ui.session import Design

SHIPPED = Path(tdeadrc.__file__).parent / "scenario" / "shipped"


@pytest.mark.parametrize("bad", ["overshot <= 10", "gain_margin_db => 6", "itae",
                                 "delay_margin >= inf"])
def test_a_refused_constraint_has_the_cli_message(bad, tmp_path):
    d = Design("dc-motor", "LADRC")
    with pytest.raises(ConfigError) as e:
        tuning.parse_require(d, f"gain_margin_db >= 6\n\n{bad}\n")
    from tdeadrc.cli.main import main

    err = io.StringIO()
    with redirect_stderr(err):
        code = main(["tune", "dc-motor", "--controller", "LADRC", "--param",
                     "nlsef.omega_c=5:20", "--require", "gain_margin_db >= 6", "--require",
                     bad, "--quiet", "--out", str(tmp_path)])
    assert code == 2
    assert err.getvalue().strip() == f"tdeadrc tune: error: {' '.join(str(e.value).split())}"


def test_constraints_are_one_per_line_with_the_margin_aliases():
    d = Design("dc-motor", "LADRC")
    assert tuning.parse_require(d, "  delay_margin_s >= 0.01\n\nphase_margin_deg > 30\n") \
        == ["delay_margin_s >= 0.01", "phase_margin_deg > 30"]
    assert tuning.parse_require(d, "") == []


@pytest.mark.parametrize("field, value", [("generations", 0), ("population", 2.5),
                                          ("seed", -1)])
def test_optimiser_settings_are_checked_before_any_run(field, value):
    d = Design("dc-motor", "LADRC")
    kw = {"generations": 1, "popsize": 2, "seed": 0}
    kw[{"population": "popsize"}.get(field, field)] = value
    with pytest.raises(actions.ActionError, match=f"optimiser {field} = "):
        tuning.optimise(d, kw["generations"], lambda p: None, [], kw["popsize"], kw["seed"])


def test_tune_line_is_the_search_of_the_page():
    d = Design("dc-motor", "LADRC")
    d.try_values(d.with_value("nlsef.omega_c", 15.0))
    line = tuning.tune_cli_line(d, ["gain_margin_db >= 6"], 2, 5, 0)
    # ωc = 15 and ωo = 5 ωc, each within a factor 3 (the recipe's derived observer)
    assert line == ("tdeadrc tune dc-motor --controller LADRC --set "
                    "controllers.LADRC.nlsef.omega_c=15.0 --param nlsef.omega_c=5.0:45.0 "
                    "--param eso.omega_o=25.0:225.0 --popsize 5 --maxiter 2 --seed 0 "
                    "--require 'gain_margin_db >= 6'")


def test_the_scenario_variant_grid_is_its_sweep_of_a_plant_field():
    d = Design("paper-4.6", "TDE-PESO-ADRC")
    spec = tomllib.loads((SHIPPED / "paper-4.6.toml").read_text())["sweep"]
    srcs = actions.band_sources(d)
    assert srcs[0] == actions.BAND_RANGES and len(srcs) == 2
    params, _ = actions.band_params(d, 0, 0, 2, srcs[1])
    # this controller has its own list; the others the scenario's
    assert params == {"plant.output_delay": spec["per_controller"]["TDE-PESO-ADRC"]}
    other = Design("paper-4.6", d.names[0])
    assert actions.band_params(other, 0, 0, 2, actions.band_sources(other)[1])[0] == \
        {"plant.output_delay": spec["values"]}
    # a sweep of a controller gain is no plant variant: not offered
    assert actions.band_sources(Design("study-tde-sensitivity")) == [actions.BAND_RANGES]
    assert actions.band_sources(Design("dc-motor")) == [actions.BAND_RANGES]
    with pytest.raises(actions.ActionError, match="must be one of"):
        actions.band_params(Design("dc-motor"), 0, 0, 2, "scenario grid: x (3 values)")


def test_a_nonlinear_band_scales_the_plant_gain_factor():
    d = Design("plant-pendulum", "LADRC")
    scn, params, what = actions.band_variants(d, 10.0, 30.0, 9)
    assert scn.disturbance.eq26.enabled and not d.scenario().disturbance.eq26.enabled
    # the factor k enters as the Eq. 26 control gain k - 1 (its other terms zero)
    eq = scn.disturbance.eq26
    assert eq.exp_cos_gain == 0.0 and eq.square_amplitude == 0.0
    k = np.array(params["disturbance.eq26.control_gain"]) + 1.0
    d_ = np.array(params["plant.input_delay"])
    assert np.allclose(sorted(set(np.round(k, 12))), [0.7, 1.0, 1.3])
    assert np.allclose(sorted(set(np.round(d_, 12))), [0.018, 0.02, 0.022])
    assert len(k) == 9 and len({(a, b) for a, b in zip(d_, np.round(k, 12))}) == 9
    assert "plant-gain factor × 0.7…1.3" in what


@pytest.mark.slow  # compiles loops of its own
def test_ghost_entries_enter_the_legend_with_their_data():
    pytest.importorskip("bokeh")
    from tdeadrc.ui.plots import TimePlots

    d = Design("dc-motor", "LADRC")
    scn = d.scenario()
    ev = d.evaluate(scn)
    plots = TimePlots(d.names)

    def shown(fig):
        return {i.label.value for i in fig.legend[0].items if i.visible}

    assert shown(plots.y) == set()        # nothing drawn yet
    plots.show(ev, None, None, {"LADRC": ev})
    assert shown(plots.y) == {"r", "y (this design)"}
    assert "previous u_sat" not in shown(plots.u) and "baseline u_sat" not in shown(plots.u)
    others = {n: d.evaluate(scn, n) for n in d.names}
    plots.show(ev, ev, None, others)
    assert shown(plots.y) == {"r", "y (this design)", "previous design", "ADRC-DI",
                              "TDE-ADRC"}
    assert "previous u_sat" in shown(plots.u)
    plots.show_band(ev.result.t, ev.result.signals["y"] - 0.1, ev.result.signals["y"])
    assert "band over variants" in shown(plots.y)
    plots.show_band(None, None, None)
    plots.show(ev, None, None, others)
    assert "band over variants" not in shown(plots.y) and "previous design" not in \
        shown(plots.y)
