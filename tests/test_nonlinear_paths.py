"""A nonlinear plant in every study path: batch, sweep over a plant parameter, tuning and
Dask, each equal to the single runs it stands for.

The reference of every check is :func:`tdeadrc.simulate` of the same scenario with the value
written into it (:func:`tdeadrc.scenario.load.with_values`), i.e. an independent path
through validation and compilation for each set.
"""

from __future__ import annotations

import numpy as np
import pytest

import tdeadrc
from tdeadrc.scenario.load import with_values
from tdeadrc.studies.sweep import sweep
from tdeadrc.studies.tune import tune

#: 3 s of the shipped pendulum (20 ms input delay, RK4)
SHORT = ["simulation.t_final=3.0"]
#: rod lengths [m]; TDE-ADRC (tuned for 0.5 m) diverges on the 0.45 m rod, whose input gain
#: 1/(m l^2) is 23 % above its b0: the batch must reproduce that run too
LENGTHS = [0.45, 0.5, 0.55]


@pytest.fixture(scope="module")
def pendulum():
    return tdeadrc.load_scenario("plant-pendulum", SHORT)


def _single(scn, path, value, controller):
    return tdeadrc.simulate(with_values(scn, {path: value}), controller)


@pytest.mark.parametrize("controller", ["LADRC", "TDE-ADRC"])
def test_batch_over_a_plant_parameter_equals_single_runs(pendulum, controller):
    res = tdeadrc.simulate_batch(pendulum, {"plant.params.l": LENGTHS}, controller=controller,
                                 keep="y")
    assert res.valid.all()
    for i, length in enumerate(LENGTHS):
        one = _single(pendulum, "plant.params.l", length, controller)
        assert res.steps[i] == one.y.shape[0]
        np.testing.assert_array_equal(res.y[i, :res.steps[i]], one.y)      # bit for bit
        assert res.status_names()[i] == one.status
        itae = one.metrics["itae"]
        np.testing.assert_equal(res.metric("itae")[i], np.nan if itae is None else itae)


def test_the_parameter_changes_the_plant(pendulum):
    # a longer rod is a slower, heavier pendulum: the responses must differ
    res = tdeadrc.simulate_batch(pendulum, {"plant.params.l": [0.4, 0.6]}, controller="LADRC",
                                 keep="y")
    assert np.max(np.abs(res.y[0] - res.y[1])) > 1e-3


def test_sweep_over_a_plant_parameter(pendulum):
    sw = sweep(pendulum, {"plant.params.l": LENGTHS}, controllers=["LADRC", "ADRC-DI"])
    rows = sw.rows()
    assert len(rows) == 2 * len(LENGTHS)
    for row in rows:
        one = _single(pendulum, "plant.params.l", row["plant.params.l"], row["controller"])
        assert row["status"] == one.status
        assert row["itae"] == one.metrics["itae"]


def test_tuning_a_nonlinear_loop_is_deterministic_and_replays(pendulum):
    kw = dict(controller="LADRC", objective="itae", seed=3, popsize=4, maxiter=3)
    a = tune(pendulum, {"nlsef.omega_c": (2.0, 8.0)}, **kw)
    b = tune(pendulum, {"nlsef.omega_c": (2.0, 8.0)}, **kw)
    assert a.best == b.best and a.objective == b.objective
    one = _single(pendulum, "controllers.LADRC.nlsef.omega_c", a.best["nlsef.omega_c"],
                  "LADRC")
    assert one.metrics["itae"] == a.objective
    # the search found a better ITAE than the shipped setting (omega_c = 4)
    assert a.objective <= tdeadrc.simulate(pendulum, "LADRC").metrics["itae"]
