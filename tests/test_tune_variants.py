"""Robust tuning over plant variants: the controller is the nominal design on every variant.

dc-motor's controllers derive ``eso.design_delay`` from the plant's delay.  A variant of
the plant's delay must not hand the controller that variant's true delay.  The tuned
objective against single runs with the design delay held is checked in
tests/test_tune_design.py (test_variants_aggregate_worst_and_mean); here, what is held.
"""

from __future__ import annotations

import pytest

from tdeadrc.scenario.load import load_scenario
from tdeadrc.studies.evaluate import Problem
from tdeadrc.studies.nominal import following_values, follows_text, held_values

CTRL = "LADRC"
DELAYS = (0.03, 0.012)


@pytest.fixture(scope="module")
def motor():
    return load_scenario("dc-motor")


def test_held_values_name_what_follows_the_plant(motor):
    c = motor.controller(CTRL)
    assert c.eso.design_delay == motor.plant.input_delay + motor.plant.output_delay
    assert held_values(c, ["plant.input_delay"]) == {"eso.design_delay": c.eso.design_delay}
    assert held_values(c, ["plant.num.0"]) == {}
    # the controller's own fields are not the plant varying
    assert held_values(c, [f"controllers.{CTRL}.eso.b0"]) == {}
    assert following_values(c, ["plant.output_delay"]) == {
        "eso.design_delay": "plant.input_delay + plant.output_delay"}


def test_problem_holds_the_design_delay_on_each_variant(motor):
    nominal = motor.controller(CTRL).eso.design_delay
    pb = Problem(motor, CTRL, ["omega_c", "b0"],
                 [{"plant.input_delay": d} for d in DELAYS], "worst", None)
    for s, d, held in zip(pb.scenarios[1:], DELAYS, pb.held[1:]):
        assert s.plant.input_delay == d
        assert s.controller(CTRL).eso.design_delay == nominal
        assert held == {"eso.design_delay": nominal}
    # set by the user, the variant's own value stands
    pb = Problem(motor, CTRL, ["omega_c", "b0"],
                 [{"plant.input_delay": 0.03, f"controllers.{CTRL}.eso.design_delay": 0.01}],
                 "worst", None)
    assert pb.scenarios[1].controller(CTRL).eso.design_delay == 0.01 and pb.held[1] == {}


def test_sweep_of_the_plant_delay_follows_and_says_so(motor, tmp_path):
    # a sweep point is the scenario with the field set: the design delay is derived again
    # (each single run of that scenario is the reference), and the output says so
    import json

    import numpy as np

    import tdeadrc
    from tdeadrc.scenario.load import with_values
    from tdeadrc.studies.sweep import sweep, write_outputs

    res = sweep(motor, {"plant.input_delay": list(DELAYS)}, controllers=[CTRL])
    assert res.follows == {CTRL: {"eso.design_delay": "plant.input_delay + plant.output_delay"}}
    assert "derived again at every grid point" in follows_text(res.follows)
    b = res.batches[CTRL]
    for i, d in enumerate(DELAYS):
        one = tdeadrc.simulate(with_values(motor, {"plant.input_delay": d}), CTRL, record=False)
        assert one.scenario.controller(CTRL).eso.design_delay == d
        assert b.metrics_dict(i) == one.metrics
    held = sweep(motor, {"plant.input_delay": list(DELAYS), "eso.design_delay": [0.02]},
                 controllers=[CTRL])
    assert held.follows == {}
    assert not np.array_equal(held.batches[CTRL].metrics, b.metrics, equal_nan=True)
    write_outputs(res, tmp_path, metrics=())
    data = json.loads((tmp_path / "sweep.json").read_text())
    assert data["derived_follow"] == res.follows


def test_band_from_the_scenario_grid_holds_the_design_delay(motor):
    # the tuner's band over the scenario's own [sweep] grid of the plant's delay is a
    # robustness band too: each variant against tdeadrc.simulate with the design delay held
    import tdeadrc
    from tdeadrc.scenario.load import with_values
    from tdeadrc.ui import actions
    from tdeadrc.ui.session import Design

    raw = {**motor.given(), "sweep": {"path": "plant.input_delay", "values": list(DELAYS)}}
    d = Design(raw, CTRL)
    nominal = motor.controller(CTRL).eso.design_delay
    source = actions.band_sources(d)[1]
    _, params, _ = actions.band_variants(d, 0.0, 0.0, 2, source)
    assert params == {"plant.input_delay": list(DELAYS),
                      "eso.design_delay": [nominal] * len(DELAYS)}
    b = actions.band(d, 0.0, 0.0, 2, source)
    itaes = [tdeadrc.simulate(with_values(motor, {
        "plant.input_delay": v, f"controllers.{CTRL}.eso.design_delay": nominal}),
        CTRL, record=False).metrics["itae"] for v in DELAYS]
    assert b.worst["itae"] == max(itaes)
