"""Batch simulation: equal, bit for bit, to running each parameter set alone."""

from __future__ import annotations

import numpy as np
import pytest

import tdeadrc
from tdeadrc.scenario.config import ConfigError, Scenario
from tdeadrc.scenario.fields import ALIASES, resolve_field
from tdeadrc.scenario.load import load_scenario, shipped_names, with_values
from tdeadrc.sim import loop
from tdeadrc.sim.batch import FAST_FIELDS, kernel_inputs, simulate_batch
from tdeadrc.sim.batchprep import _fast_block, _plant_field
from tdeadrc.sim.build import compile_run


def _single(scn: Scenario, ctrl: str, assignments: dict, record: bool = False):
    """The reference: the scenario with the fields set, validated and run on its own."""
    c = scn.controller(ctrl)
    paths = {}
    for name, v in assignments.items():
        ref = resolve_field(scn, c, name)
        path = ref.path
        if ref.controller_block is not None:
            path = f"controllers.{ctrl}.{path}"
        paths[path] = v
    return tdeadrc.simulate(with_values(scn, paths), ctrl, record=record)


def _assert_same(batch, i, ref):
    assert batch.status_names()[i] == ref.status
    assert bool(batch.converged[i]) == ref.converged
    assert batch.metrics_dict(i) == ref.metrics
    done = batch.steps[i]
    assert done == ref.y.shape[0]
    if ref.diverged_at is None:
        assert np.isnan(batch.diverged_at[i])
    else:
        assert batch.diverged_at[i] == ref.diverged_at
    if batch.y is not None:
        assert np.array_equal(batch.y[i, :done], ref.y)


# Section 4.4 conditions: hysteresis, Eq. 26 disturbance, plant switch at 20 s
CASES = {
    "ADRC-DI": {"c": [0.7645, 0.9, 0.7645, 0.7645], "g0": [0.3097, 0.3, -3.0, 0.3097],
                "tau_s": [0.1, 0.1, 0.1, 0.12]},
    "PESO-ADRC": {"h1": [1.0831, 1.2, 1.0831], "omega_e": [4.0, 3.0, 4.0],
                  "g0": [0.3097, 0.3097, -3.0]},
    "TDE-ADRC": {"eta": [0.001, 0.01, 2.0, 0.001], "L": [0.001, 0.002, 0.001, 0.003],
                 "hysteresis.gamma": [0.1, 0.1, 0.1, 0.2]},
    "TDE-PESO-ADRC": {"eta": [0.001, 0.05, 2.0], "b0": [3.1303, 3.0, 3.1303],
                      "tau_s": [0.1, 0.11, 0.1],
                      "disturbance.eq26.square_amplitude": [0.2, 0.3, 0.2]},
}


@pytest.mark.parametrize("ctrl", list(CASES))
def test_batch_equals_single_runs(paper_scenario, ctrl):
    scn = paper_scenario("paper-4.4")
    params = CASES[ctrl]
    res = simulate_batch(scn, params, controller=ctrl, keep="y")
    n = len(next(iter(params.values())))
    assert len(res) == n and res.valid.all()
    for i in range(n):
        ref = _single(scn, ctrl, {k: v[i] for k, v in params.items()})
        _assert_same(res, i, ref)
    if ctrl in ("ADRC-DI", "TDE-ADRC", "TDE-PESO-ADRC"):
        # each of these cases holds one diverging set: a result, not an exception
        bad = res.steps < res.n_steps
        assert bad.any() and all(res.status_names()[i] == "diverged"
                                 for i in np.flatnonzero(bad))
        assert np.isnan(res.metrics[bad]).all()
        assert (res.steps[bad] < res.n_steps).all()


def test_linear_adrc_batch_equals_single_runs():
    # the bandwidths set the other gains: varying them re-derives those (slow path)
    scn = load_scenario({"name": "ladrc", "hysteresis": {"enabled": True}, "plant": PAPER_PLANT,
                         "controllers": [{"structure": "TDE-LADRC",
                                          "nlsef": {"omega_c": 2.0},
                                          "eso": {"omega_o": 20.0, "b0": 3.0},
                                          "tde": {"eta": 0.01, "L": 0.002}}]})
    params = {"omega_o": [20.0, 30.0], "omega_c": [2.0, 3.0], "eta": [0.01, 0.02]}
    res = simulate_batch(scn, params, keep="y")
    for i in range(2):
        _assert_same(res, i, _single(scn, "TDE-LADRC", {k: v[i] for k, v in params.items()}))
    assert not np.array_equal(res.y[0], res.y[1])


def test_keep_all_matches_recorded_channels(paper_scenario):
    scn = paper_scenario("paper-4.2")
    res = simulate_batch(scn, {"eta": [0.001, 0.3]}, controller="TDE-PESO-ADRC", keep="all")
    for i, eta in enumerate([0.001, 0.3]):
        ref = _single(scn, "TDE-PESO-ADRC", {"eta": eta}, record=True)
        for k, ch in enumerate(loop.CHANNELS):
            assert np.array_equal(res.signals[i, :, k], ref.signals[ch]), ch
        assert np.array_equal(res.t(), ref.t)


def test_sets_with_different_array_shapes(paper_scenario):
    # a delay change apart from the model switch adds a plant segment (3 instead of 2)
    scn = paper_scenario("paper-4.4")
    params = {"plant.delay_schedule.0.t": [20.0, 25.0, 20.0], "c": [0.7645, 0.7645, 0.8]}
    res = simulate_batch(scn, params, controller="TDE-ADRC", keep="y")
    for i in range(3):
        _assert_same(res, i, _single(scn, "TDE-ADRC", {k: v[i] for k, v in params.items()}))
    assert res.metrics_dict(0) != res.metrics_dict(1)


# values that each fast field may take in the test (valid for the scenario below)
FAST_VALUES = {
    "td.r0": 80.0, "td.h0": 0.08, "nlsef.c": 0.8, "nlsef.h1": 1.1, "nlsef.r": 40.0,
    "nlsef.kp": 0.9, "nlsef.kd": 1.3, "eso.beta01": 110.0,
    "eso.beta02": 310.0, "eso.beta03": 900.0, "eso.a2": 0.6, "eso.a3": 0.3, "eso.delta": 0.02,
    "eso.b0": 3.0, "eso.design_delay": 0.09, "law.g0": 0.31,
    "law.b0dc": 1.02, "tde.eta": 0.002, "tde.L": 0.003, "saturation.u_min": -5.0,
    "saturation.u_max": 5.0, "saturation.rate_max": 400.0, "hysteresis.gamma": 0.12, "hysteresis.alpha": 1.2,
    "hysteresis.beta": 0.3, "disturbance.eq26.exp_cos_gain": 0.25,
    "disturbance.eq26.control_gain": 0.05, "simulation.divergence_bound": 500.0,
    "pid.kp": 2.0, "pid.ki": 1.5, "pid.kd": 0.2, "pid.tf": 0.02, "pid.b": 0.8, "pid.c": 0.5,
    "pid.tt": 0.4,
    "simulation.divergence_factor": 50.0,
    # third-order ESO and the fal NLSEF (controller "O3")
    "nlsef.kdd": 2.5, "nlsef.alpha1": 0.7, "nlsef.alpha2": 1.4, "nlsef.alpha3": 1.3,
    "nlsef.delta": 0.12, "eso.beta04": 500.0, "eso.a4": 0.15,
}

PAPER_PLANT = {"A": [[-3.0, 1.0], [-2.0, 0.0]], "B": [0.0, 2.0], "C": [1.0, 0.0],
               "output_delay": 0.1}


def _fast_scenario(espo_kind: str = "model") -> Scenario:
    # every value given: nothing is derived, so every fast field takes the fast path
    return load_scenario({
        "name": "fast", "simulation": {"t_final": 5.0}, "plant": PAPER_PLANT,
        "hysteresis": {"enabled": True},
        "disturbance": {"eq26": {"enabled": True}},
        "controllers": [
            {"structure": "TDE-PESO-ADRC", "saturation": {"enabled": True, "u_min": -8,
                                                          "u_max": 8},
             "td": {"kind": "han", "r0": 100.0, "h0": 0.1},
             "nlsef": {"c": 0.7645, "h1": 1.0831, "r": 56.035},
             "eso": {"beta01": 100.0, "beta02": 300.0, "beta03": 1000.0, "a2": 0.5, "a3": 0.25,
                     "delta": 0.01, "b0": 3.1303, "design_delay": 0.1},
             "law": {"kind": "paper", "g0": 0.3097, "b0dc": 1.0314},
             "espo": {"kind": espo_kind, "omega_e": 4.0}, "tde": {"eta": 0.001, "L": 0.001}},
            {"structure": "TDE-LADRC", "saturation": {"enabled": True},
             "nlsef": {"kp": 4.0, "kd": 4.0},
             "eso": {"beta01": 60.0, "beta02": 1200.0, "beta03": 8000.0, "b0": 3.0,
                     "design_delay": 0.1},
             "tde": {"eta": 0.001, "L": 0.001}},
            {"structure": "FSP-PID", "saturation": {"enabled": True, "u_min": -8, "u_max": 8},
             "pid": {"kp": 2.0, "ki": 1.0, "kd": 0.1, "tf": 0.01},
             "smith": {"filter_tf": 0.05, "gain_factor": 1.1}},
            {"structure": "TDE-ADRC", "name": "O3", "tde": {"eta": 0.001, "L": 0.001},
             "nlsef": {"kind": "fal", "kp": 1.0, "kd": 3.0, "kdd": 3.0, "alpha1": 0.75,
                       "alpha2": 1.5, "alpha3": 1.5, "delta": 0.1},
             "eso": {"order": 3, "beta01": 40.0, "beta02": 600.0, "beta03": 4000.0,
                     "beta04": 10000.0, "a2": 0.5, "a3": 0.25, "a4": 0.125, "delta": 0.01,
                     "b0": 3.0, "design_delay": 0.1}}]})


def test_every_fast_field_is_checked():
    assert set(FAST_VALUES) == set(FAST_FIELDS)


def _in_force(scn, ctrl, name) -> bool:
    try:
        resolve_field(scn, scn.controller(ctrl), name)
    except ConfigError:
        return False
    return True


def test_fast_path_covers_every_fast_field():
    scn = _fast_scenario()
    tested = set()
    for ctrl in ("TDE-PESO-ADRC", "TDE-LADRC", "FSP-PID", "O3"):
        c = scn.controller(ctrl)
        for name in FAST_VALUES:
            if _in_force(scn, ctrl, name):
                assert _fast_block(resolve_field(scn, c, name), c) is not None, (ctrl, name)
                tested.add(name)
    assert tested == set(FAST_FIELDS)


@pytest.mark.slow
@pytest.mark.parametrize("ctrl", ["TDE-PESO-ADRC", "TDE-LADRC", "FSP-PID", "O3"])
def test_fast_path_equals_slow_path(ctrl):
    scn = _fast_scenario()
    for name, v in FAST_VALUES.items():
        if not _in_force(scn, ctrl, name):
            continue
        params = {name: [v, v + 0.001 if name in ("eso.design_delay", "tde.L") else v * 1.05]}
        if name in ("nlsef.kp", "nlsef.kd"):      # a linear law needs both or neither
            params = {"nlsef.kp": [0.9, 1.0], "nlsef.kd": [1.3, 1.4]}
        fast = kernel_inputs(scn, ctrl, params, fast=True)
        slow = kernel_inputs(scn, ctrl, params, fast=False)
        for a, b in zip(fast, slow):
            for x, y in zip(a, b):
                assert x.dtype == y.dtype and np.array_equal(x, y), name
        rf = simulate_batch(scn, params, controller=ctrl, fast=True)
        rs = simulate_batch(scn, params, controller=ctrl, fast=False)
        assert np.array_equal(rf.metrics, rs.metrics, equal_nan=True), name
        assert np.array_equal(rf.steps, rs.steps), name
    # the fast path really patches: the vectors differ from the base run
    probe, slot = ("pid.kp", loop.F_PKP) if ctrl == "FSP-PID" else ("tde.eta", loop.F_ETA)
    base = compile_run(scn, scn.controller(ctrl))
    moved = kernel_inputs(scn, ctrl, {probe: [0.5]})[0][0]
    assert moved[slot] == 0.5 and base.fp[slot] != 0.5


def test_derived_values_follow_their_sources_in_a_batch():
    # a derived design delay follows the plant delay; the fast path must not patch what a
    # derived value depends on (eso.delta sets the nonlinear ESO's gains from omega_o)
    scn = load_scenario({"name": "derived", "simulation": {"t_final": 5.0},
                         "plant": {**PAPER_PLANT, "output_delay": 0.05},
                         "controllers": [{"structure": "ADRC-DI", "nlsef": {"omega_c": 2.0},
                                          "eso": {"b0": 2.0}}]})
    ctrl = scn.controllers[0]
    assert _fast_block(resolve_field(scn, ctrl, "eso.delta"), ctrl) is None
    params = {"eso.delta": [0.01, 0.02], "tau_s": [0.05, 0.08]}
    res = simulate_batch(scn, params, keep="y")
    for i in range(2):
        one = _single(scn, "ADRC-DI", {k: v[i] for k, v in params.items()})
        _assert_same(res, i, one)
        c = one.scenario.controllers[0]
        assert c.eso.design_delay == params["tau_s"][i]
        assert c.eso.beta02 == pytest.approx(3 * 10.0**2 * params["eso.delta"][i] ** 0.5)


def test_mixed_fast_and_slow_fields_and_model_free_b0():
    # eso.b0 shapes the model-free predictor's matrices: it must not be patched
    scn = _fast_scenario("model_free")
    params = {"eso.b0": [3.1303, 2.5], "tau_s": [0.1, 0.12], "eta": [0.001, 0.003]}
    fast = kernel_inputs(scn, "TDE-PESO-ADRC", params, fast=True)
    slow = kernel_inputs(scn, "TDE-PESO-ADRC", params, fast=False)
    for a, b in zip(fast, slow):
        for x, y in zip(a, b):
            assert np.array_equal(x, y)
    res = simulate_batch(scn, params, controller="TDE-PESO-ADRC", keep="y")
    for i in range(2):
        _assert_same(res, i, _single(scn, "TDE-PESO-ADRC",
                                     {k: v[i] for k, v in params.items()}))


def test_bad_fields_and_values_are_refused(paper_scenario):
    scn = paper_scenario("paper-4.1")
    with pytest.raises(ConfigError, match="nlsef.cc"):
        simulate_batch(scn, {"nlsef.cc": [1.0]}, controller="ADRC-DI")
    with pytest.raises(ConfigError, match="unknown field"):
        simulate_batch(scn, {"speed": [1.0]}, controller="ADRC-DI")
    with pytest.raises(ConfigError, match="not a numeric field"):
        simulate_batch(scn, {"tde.kind": [1.0]}, controller="TDE-ADRC")
    with pytest.raises(ConfigError, match=r"parameter set 1 \(c=-1.0\).*nlsef.c = -1.0"):
        simulate_batch(scn, {"c": [0.7, -1.0]}, controller="ADRC-DI")
    with pytest.raises(ConfigError, match="tde.L = 0.0015"):
        simulate_batch(scn, {"L": [0.0015]}, controller="TDE-ADRC")
    with pytest.raises(ConfigError, match="alpha"):
        simulate_batch(scn, {"alpha": [0.2]}, controller="ADRC-DI")
    with pytest.raises(ConfigError, match="different lengths"):
        simulate_batch(scn, {"c": [0.7, 0.8], "h1": [1.0]}, controller="ADRC-DI")


def test_invalid_sets_can_be_marked(paper_scenario):
    scn = paper_scenario("paper-4.1")
    res = simulate_batch(scn, {"c": [0.7645, -1.0, 0.8], "tau_s": [0.1, 0.1, 0.1005]},
                         controller="ADRC-DI", on_invalid="mark")
    assert res.valid.tolist() == [True, False, False]
    assert set(res.errors) == {1, 2} and "nlsef.c" in res.errors[1]
    assert "plant.output_delay" in res.errors[2]
    assert res.metrics_dict(0) == _single(scn, "ADRC-DI", {"c": 0.7645}).metrics
    assert np.isnan(res.metrics[1:]).all() and not res.converged[1:].any()
    assert res.status_names()[1:] == ["invalid", "invalid"]


def test_aliases_point_at_numeric_fields(paper_scenario):
    scn = paper_scenario("paper-4.1")
    ctrl = scn.controller("TDE-PESO-ADRC")
    # the paper gives gains, not bandwidths: omega_c and omega_o are not in force there
    bandwidth = {"omega_c", "omega_o"}
    for alias, path in ALIASES.items():
        if alias in bandwidth:
            with pytest.raises(ConfigError, match="not used by controller"):
                resolve_field(scn, ctrl, alias)
        else:
            assert resolve_field(scn, ctrl, alias).path == path
    user = load_scenario({"name": "u", "plant": PAPER_PLANT, "controllers": [
        {"structure": "LADRC", "nlsef": {"omega_c": 2.0}, "eso": {"b0": 2.0}}]})
    for alias in bandwidth:
        assert resolve_field(user, user.controllers[0], alias).path == ALIASES[alias]
    with pytest.raises(ConfigError, match="'eta'.*not used by controller 'LADRC'"):
        resolve_field(user, user.controllers[0], "eta")


@pytest.mark.parametrize("name", [n for n in shipped_names() if n != "paper-fig1"])
def test_raw_round_trip_compiles_identically(name):
    # the slow path re-validates the dumped scenario: it must be the scenario itself
    scn = load_scenario(name)
    again = tdeadrc.scenario.config.validate_scenario(scn.model_dump())
    for c, c2 in zip(scn.controllers, again.controllers):
        a, b = compile_run(scn, c), compile_run(again, c2)
        for x, y in zip(a.kernel_args(), b.kernel_args()):
            assert np.array_equal(x, y)
        assert np.array_equal(a.metric_settings, b.metric_settings)
        assert np.array_equal(a.status_settings, b.status_settings)


def test_fast_fields_follow_a_changed_step(paper_scenario):
    # dt is a slow field; the fast field L must be converted with each set's own step
    scn = paper_scenario("paper-4.1")
    params = {"simulation.dt": [0.001, 0.0005], "L": [0.002, 0.002]}
    res = simulate_batch(scn, params, controller="TDE-ADRC")
    for i in range(2):
        _assert_same(res, i, _single(scn, "TDE-ADRC", {k: v[i] for k, v in params.items()}))
    assert res.steps.tolist() == [20001, 40001] and res.n_steps is None
    with pytest.raises(ConfigError, match="one run length"):
        simulate_batch(scn, params, controller="TDE-ADRC", keep="y")


def test_slow_path_sets_fields_of_tables_the_scenario_leaves_out(paper_scenario):
    # paper-4.1 has no [hysteresis] table: the slow path must create it (as --set does)
    scn = paper_scenario("paper-4.1")
    params = {"hysteresis.gamma": [0.1, 0.2], "c": [0.7645, 0.8]}
    for fast in (True, False):
        res = simulate_batch(scn, params, controller="ADRC-DI", fast=fast)
        for i in range(2):
            _assert_same(res, i, _single(scn, "ADRC-DI", {k: v[i] for k, v in params.items()}))


def test_windowed_metric_indices_batch_equals_single_run():
    # ITAE/IAE/ISE over a named window reach batch results under the same names and values
    scn = with_values(load_scenario("paper-4.4"),
                      {"metrics.windows": {"after_load": [20.0, 40.0], "start": [0.0, 3.0]}})
    params = {"tau_s": [0.1, 0.11]}
    res = simulate_batch(scn, params, controller="TDE-ADRC", keep="y")
    for n in ("itae_after_load", "iae_after_load", "ise_after_load", "itae_start"):
        assert n in res.metric_names
    for i in range(2):
        ref = _single(scn, "TDE-ADRC", {"tau_s": params["tau_s"][i]})
        _assert_same(res, i, ref)
        assert ref.metrics["itae_after_load"] > 0.0


@pytest.mark.parametrize("bad_set", [0, 3])
def test_an_error_in_any_batch_thread_reaches_the_caller(monkeypatch, bad_set):
    """Whichever thread fails, the batch raises its error.

    The failure is tied to a set, not to a thread: which thread takes which set is up to
    the scheduler (under load one thread can take every set before the other starts), but
    every set is run by one of the batch's threads."""
    import threading

    from tdeadrc.sim import batch

    real = batch._run_set
    where: list[str] = []

    def failing(*args):
        if args[3] == bad_set:
            where.append(threading.current_thread().name)
            raise RuntimeError("set failed")
        return real(*args)

    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=1.0"])
    monkeypatch.setattr(batch, "_run_set", failing)
    monkeypatch.setattr(batch.numba.config, "NUMBA_NUM_THREADS", 2)   # even on one core
    with pytest.raises(RuntimeError, match="set failed"):
        tdeadrc.simulate_batch(scn, {"c": [0.5, 0.6, 0.7, 0.8]}, controller="ADRC-DI",
                               threads=2)
    assert len(where) == 1 and where[0].startswith("tdeadrc-batch-")


# ---- the plant path: delays and gain coefficients of the plant (a robustness band) -------

def _assert_paths_agree(scn, ctrl, params):
    """Plant path == slow path (kernel inputs, results), and each set == its single run."""
    fast = kernel_inputs(scn, ctrl, params, fast=True)
    slow = kernel_inputs(scn, ctrl, params, fast=False)
    for a, b in zip(fast, slow):
        for x, y in zip(a, b):
            assert x.dtype == y.dtype and np.array_equal(x, y), params
    res = simulate_batch(scn, params, controller=ctrl, keep="y")
    rs = simulate_batch(scn, params, controller=ctrl, keep="y", fast=False)
    assert np.array_equal(res.metrics, rs.metrics, equal_nan=True)
    assert np.array_equal(res.y, rs.y, equal_nan=True)
    n = len(next(iter(params.values())))
    for i in range(n):
        _assert_same(res, i, _single(scn, ctrl, {k: v[i] for k, v in params.items()}))
    return res


def _count_validations(monkeypatch):
    from tdeadrc.sim import batchprep

    calls = []
    real = batchprep.validate_scenario

    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(batchprep, "validate_scenario", counted)
    return calls


@pytest.mark.parametrize("ctrl", ["TDE-PESO-ADRC", "FSP-PID"])
def test_plant_path_equals_slow_path_state_space(ctrl, monkeypatch):
    # the model-based ESPO and the Smith predictor's internal model are built from the
    # plant: they follow its gain in both paths alike
    scn = _fast_scenario()
    params = {"plant.output_delay": [0.1, 0.08, 0.12, 0.1],
              "plant.B.1": [2.0, 1.6, 2.4, 2.4], "plant.C.0": [1.0, 1.0, 0.9, 1.1],
              "plant.input_delay": [0.0, 0.01, 0.0, 0.02]}
    c = scn.controller(ctrl)
    for name in params:
        assert _plant_field(resolve_field(scn, c, name), c, set(params)), name
    calls = _count_validations(monkeypatch)
    kernel_inputs(scn, ctrl, params)
    assert not calls            # nothing of the scenario but the plant is validated again
    res = _assert_paths_agree(scn, ctrl, params)
    assert res.valid.all() and len({tuple(r) for r in res.metrics}) == 4


def test_plant_path_transfer_function_and_held_design_delay():
    # dc-motor: the default eso.design_delay follows the plant's delay.  Set by the batch
    # (held at its nominal value, as the tuner's band holds it), the delay takes the plant
    # path; not set, it takes the slow path and the design delay follows each set
    scn = load_scenario("dc-motor")
    c = scn.controller("TDE-ADRC")
    nominal = c.eso.design_delay
    assert "eso.design_delay" in c.derived()
    held = {"plant.input_delay": [0.02, 0.016, 0.024], "plant.num.0": [10.0, 8.0, 12.0],
            "eso.design_delay": [nominal] * 3}
    ref = resolve_field(scn, c, "plant.input_delay")
    assert _plant_field(ref, c, set(held))
    assert not _plant_field(ref, c, {"plant.input_delay", "plant.num.0"})
    assert _plant_field(resolve_field(scn, c, "plant.num.0"), c, {"plant.num.0"})
    _assert_paths_agree(scn, "TDE-ADRC", held)
    follows = {"plant.input_delay": [0.016, 0.024], "plant.num.0": [8.0, 12.0]}
    res = _assert_paths_agree(scn, "TDE-ADRC", follows)
    # the slow path re-derived the design delay: not the held run's numbers
    hold2 = simulate_batch(scn, {**follows, "eso.design_delay": [nominal] * 2},
                           controller="TDE-ADRC")
    assert not np.array_equal(res.metrics, hold2.metrics, equal_nan=True)


def test_plant_path_nonlinear_plant_delay():
    scn = load_scenario("plant-pendulum")
    params = {"plant.input_delay": [0.016, 0.02, 0.024],
              "disturbance.eq26.control_gain": [0.0, -0.1, 0.1]}
    c = scn.controller("LADRC")
    assert _plant_field(resolve_field(scn, c, "plant.input_delay"), c, set(params))
    _assert_paths_agree(scn, "LADRC", params)


@pytest.mark.parametrize("field,value,says", [
    ("plant.output_delay", -0.1, "plant.output_delay = -0.1"),
    ("plant.output_delay", 100.0, "a delay of 100.0 s is longer than the run"),
    ("plant.B.1", float("inf"), "plant.B[1] = inf"),
    ("plant.input_delay", 0.0123, "plant.input_delay = 0.0123 s is not a whole number"),
])
def test_plant_path_refuses_bad_values_before_running(field, value, says):
    # refused while preparing (kernel_inputs runs nothing), naming the set, field and value,
    # in both paths alike
    scn = _fast_scenario()
    params = {field: [0.0 if "input" in field else 2.0 if "B" in field else 0.1, value]}
    for fast in (True, False):
        with pytest.raises(ConfigError, match=f"parameter set 1 \\({field}=") as e:
            kernel_inputs(scn, "TDE-PESO-ADRC", params, fast=fast)
        assert says in str(e.value)
    marked = simulate_batch(scn, params, controller="TDE-PESO-ADRC", on_invalid="mark")
    assert marked.valid.tolist() == [True, False]
    assert says in marked.errors[1]
