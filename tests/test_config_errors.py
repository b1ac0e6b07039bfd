"""Bad configuration is refused with one line naming key, value and rule (never a traceback):
plant definitions, extreme numbers, booleans and strings where numbers belong, times outside
the run, models changed in place, and the Python API's own inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

import tdeadrc
from tdeadrc.cli.main import main
from tdeadrc.scenario.config import NLSEF, ConfigError, Simulation
from tdeadrc.sim.build import CompileError, compile_run


#: a controller that is complete on its own (b0 and bandwidth given)
_CTRL = {"structure": "ADRC-DI", "eso": {"b0": 2.0}, "nlsef": {"omega_c": 2.0}}


def _tf(num, den, **extra):
    return {"name": "tf", "plant": {"num": num, "den": den, **extra}, "controllers": [_CTRL]}


def _ss(A, B, C, **extra):
    return {"name": "ss", "plant": {"A": A, "B": B, "C": C, **extra}, "controllers": [_CTRL]}


def _error(source, overrides=()) -> str:
    with pytest.raises(ConfigError) as e:
        tdeadrc.load_scenario(source, overrides)
    return str(e.value)


# ---- H1: plant definitions ---------------------------------------------------------------

@pytest.mark.parametrize("data, line", [
    (_tf([], []), "plant.den = []: needs at least two coefficients"),
    (_tf([1.0], [2.0]), "plant.den = [2.0]: needs at least two coefficients"),
    (_tf([1.0, 1.0], [1.0, 1.0]), "plant.num = [1.0, 1.0]: degree 1 must be below the degree "
                                  "1 of den"),
    (_tf([1.0, 0.0, 0.0], [1.0, 2.0, 1.0]), "plant.num = [1.0, 0.0, 0.0]: degree 2 must be "
                                            "below the degree 2 of den"),
    (_tf([0.0, 0.0], [1.0, 1.0]), "plant.num = [0.0, 0.0]: must have a non-zero coefficient"),
    (_tf([], [1.0, 1.0]), "plant.num = []: must have a non-zero coefficient"),
    (_tf([1.0], [0.0, 1.0, 1.0]), "plant.den = [0.0, 1.0, 1.0]: the leading coefficient"),
    (_tf([1.0], [1.0, 1.0], D=0.5), "plant.D = 0.5: D belongs to a state-space model"),
    (_tf([1e300], [1e-300, 1.0]), "plant.num = [1e+300]: dividing by the leading coefficient"),
    (_ss([[1.0, 2.0], [1.0]], [1.0, 1.0], [1.0, 0.0]),
     "plant.A = [[1.0, 2.0], [1.0]]: must be square (2 rows of 2 numbers); row 1 has 1"),
    (_ss([], [], []), "plant.A = []: must have at least one row"),
    (_ss([[-1.0]], [1.0, 2.0], [1.0]), "plant.B = [1.0, 2.0]: must have 1 entries"),
    (_ss([[-1.0]], [1.0], []), "plant.C = []: must have 1 entries"),
    (_ss([[-1.0]], [1.0], [1.0], D=1.0), "plant.D = 1.0: must be 0"),
    ({"name": "x", "plant": {"num": [1.0], "den": [1.0, 1.0],
                             "switches": [{"t": 1.0, "A": [[-1.0]], "B": [1.0],
                                           "C": [1.0, 2.0]}]},
      "controllers": [_CTRL]},
     "plant.switches[0].C = [1.0, 2.0]: must have 1 entries"),
    ({"name": "x", "plant": {"num": [2.0], "den": [1.0, 3.0, 2.0]},
      "controllers": [{**_CTRL, "structure": "PESO-ADRC", "espo": {
        "model": {"num": [1.0, 0.0], "den": [1.0, 1.0]}}}]},
     "controllers[0].espo.model.num = [1.0, 0.0]: degree 1 must be below"),
])
def test_plant_definition_errors_name_key_value_rule(data, line):
    msg = _error(data)
    assert line in msg
    assert len(msg.splitlines()) == 2           # the head line and this one problem


def test_valid_transfer_function_is_realised_like_scipy():
    """Leading zeros of num are fine; the realisation is scipy's controllable form."""
    scn = tdeadrc.load_scenario(_tf([0.0, 0.0, 2.0], [1.0, 3.0, 2.0]))
    p = scn.plant.lti()
    A, B, C, _ = signal.tf2ss([2.0], [1.0, 3.0, 2.0])
    np.testing.assert_array_equal(p.A, A)
    np.testing.assert_array_equal(p.C, C[0])


def test_plant_errors_exit_2_with_one_line(capsys):
    rc = main(["run", "paper-4.1", "--set", "plant.D=1.0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    # one problem: the head and the problem share the line
    assert err == ["tdeadrc run: error: invalid scenario paper-4.1: plant.D = 1.0: must be 0: "
                   "only strictly proper plants (no direct feedthrough) are supported"]


# ---- M3: extreme but finite numbers --------------------------------------------------------

def test_huge_h1_is_a_valid_setting_with_ieee_gains():
    # IEEE arithmetic (NumPy's float64) as the reference: 1/h1² underflows to 0
    n = NLSEF(h1=1e200, c=0.7645)
    kp, kd = n.pd_gains()
    with np.errstate(over="ignore"):
        assert kp == float(np.float64(1.0) / np.float64(1e200) ** 2) == 0.0
    assert kd == 2.0 * 0.7645 / 1e200


@pytest.mark.parametrize("over, key", [
    ("controllers.TDE-ADRC.nlsef.h1=1e-200", "controllers[1].nlsef.h1 = 1e-200"),
    ("controllers.TDE-ADRC.nlsef.h1=1e-160", "controllers[1].nlsef.h1 = 1e-160"),
])
def test_tiny_h1_is_refused_not_a_zero_division(over, key):
    msg = _error("paper-4.1", [over])
    assert key in msg and "must be finite" in msg


@pytest.mark.parametrize("block, field", [("eso", "omega_o"), ("nlsef", "omega_c")])
def test_linear_gains_that_overflow_are_refused(block, field):
    ctrl = {"structure": "LADRC", "eso": {"b0": 2.0}, "nlsef": {"omega_c": 2.0}}
    ctrl[block] = {**ctrl[block], field: 1e200}
    msg = _error({"name": "x", "plant": {"num": [2.0], "den": [1.0, 3.0, 2.0]},
                  "controllers": [ctrl]})
    # the derived gain is named, with the given value it came from
    assert "controllers[0]." in msg and f"{block}.{field} = 1e+200" in msg
    assert "must be finite" in msg and len(msg.splitlines()) == 2


def test_extreme_values_reach_the_run_or_a_named_error():
    """No arithmetic exception from compiling: an unstable run or a CompileError."""
    cases = [["controllers.TDE-ADRC.nlsef.h1=1e200"], ["controllers.TDE-ADRC.nlsef.c=1e300"],
             ["controllers.TDE-ADRC.nlsef.r=1e-300"], ["controllers.TDE-ADRC.eso.b0=1e-300"],
             ["controllers.TDE-PESO-ADRC.espo.omega_e=1e200"],
             ["plant.A=[[-1e300, 1.0], [-2.0, 0.0]]"],
             ["disturbance.output=[{kind = \"step\", amplitude = 1e308, offset = 1e308}]"]]
    for over in cases:
        scn = tdeadrc.load_scenario("paper-4.1", over + ["simulation.t_final=0.2"])
        for c in scn.controllers:
            try:
                res = tdeadrc.simulate(scn, c.name, record=False)
            except CompileError as e:
                assert "\n" not in str(e)
            else:
                assert res.status in ("converged", "oscillating", "diverged")


@pytest.mark.parametrize("fast", [True, False])
def test_batch_marks_extreme_h1_per_set(fast):
    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=0.5"])
    res = tdeadrc.simulate_batch(scn, {"nlsef.h1": [1.0831, 1e200, 1e-200]},
                                 controller="TDE-ADRC", on_invalid="mark", fast=fast)
    assert res.valid.tolist() == [True, True, False]
    assert "h1" in res.errors[2] and "must be finite" in res.errors[2]


# ---- strict numbers ------------------------------------------------------------------------

@pytest.mark.parametrize("over, line", [
    ("simulation.dt=true", "simulation.dt = True: must be a number, not a boolean"),
    ("simulation.dt='0.001'", "simulation.dt = '0.001': must be a number, not a string"),
    ("hysteresis.state_index=false", "hysteresis.state_index = False: must be a number"),
    ("plant.B=[0.0, true]", "plant.B[1] = True: must be a number, not a boolean"),
    ("controllers.0.tde.eta=\"1e-3\"", "controllers[0].tde.eta = '1e-3': must be a number"),
    ("metrics.overshoot_windows={w = [0.0, true]}",
     "metrics.overshoot_windows.w[1] = True: must be a number"),
])
def test_booleans_and_strings_are_not_numbers(over, line):
    assert line in _error("paper-4.1", [over])


def test_integers_are_numbers():
    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.dt=1", "simulation.t_final=20",
                                              "plant.output_delay=0", "hysteresis.gamma=1",
                                              "controllers.0.eso.design_delay=0"])
    assert scn.simulation.dt == 1.0 and isinstance(scn.simulation.dt, float)
    assert tdeadrc.load_scenario("paper-4.1", ["hysteresis.enabled=true"]).hysteresis.enabled


# ---- times within the run --------------------------------------------------------------------

@pytest.mark.parametrize("source, over, line", [
    ("paper-4.1", "reference.t_start=25.0", "reference.t_start = 25.0: is after the end of the "
                                            "run (simulation.t_final = 20.0)"),
    ("paper-4.3", "plant.delay_schedule.0.t=41.0", "plant.delay_schedule[0].t = 41.0: is after"),
    ("paper-4.3", "metrics.overshoot_windows.overshoot_20_22=[41.0, 42.0]",
     "metrics.overshoot_windows.overshoot_20_22[0] = 41.0: is after"),
    ("paper-4.1", "metrics.settling_from=21.0", "metrics.settling_from = 21.0: is after"),
    ("paper-4.1", "disturbance.input=[{kind = \"step\", t_start = 30.0}]",
     "disturbance.input[0].t_start = 30.0: is after"),
    ("paper-4.1", "disturbance.output=[{kind = \"sine\", t_start = 2.0, t_end = 1.0}]",
     "disturbance.output[0].t_end = 1.0: must be after t_start = 2.0"),
    ("paper-4.1", "disturbance.output=[{kind = \"sine\", t_start = 2.0, t_end = 2.0}]",
     "disturbance.output[0].t_end = 2.0: must be after t_start = 2.0"),
])
def test_times_outside_the_run_are_refused(source, over, line):
    assert line in _error(source, [over])


def test_times_at_the_end_of_the_run_are_accepted():
    scn = tdeadrc.load_scenario("paper-4.1", ["reference.t_start=20.0",
                                              "metrics.overshoot_windows={w = [5.0, 30.0]}"])
    assert scn.reference.t_start == 20.0


# ---- the Python API ------------------------------------------------------------------------

def test_models_changed_in_place_are_validated():
    scn = tdeadrc.load_scenario("paper-4.3")
    with pytest.raises(ConfigError, match="dt = -1: Input should be greater than 0"):
        scn.simulation.dt = -1
    with pytest.raises(ConfigError, match="must be a number, not a boolean"):
        scn.controller("TDE-ADRC").tde.eta = True
    assert scn.simulation.dt == 0.001                      # the refused value is not kept
    # valid on its own, but the scenario's switch at 20 s is now after the end of the run
    scn.simulation.t_final = 10.0
    with pytest.raises(ConfigError, match=r"plant.switches\[0\].t = 20.0: is after the end"):
        compile_run(scn, scn.controllers[0])


def test_simulate_accepts_a_mapping_and_refuses_other_things():
    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=1.0"])
    a = tdeadrc.simulate(scn, "TDE-ADRC")
    b = tdeadrc.simulate(scn.model_dump(), "TDE-ADRC")
    np.testing.assert_array_equal(a.y, b.y)
    with pytest.raises(ConfigError, match="plant.D = 2.0"):
        tdeadrc.simulate({**scn.model_dump(), "plant": {**scn.model_dump()["plant"], "D": 2.0}}, "TDE-ADRC")
    with pytest.raises(ConfigError, match="expected a Scenario"):
        tdeadrc.simulate(42)
    with pytest.raises(ConfigError, match="open-loop hysteresis experiment"):
        tdeadrc.simulate("paper-fig1")
    with pytest.raises(ConfigError, match="has 4 controllers"):
        tdeadrc.simulate(scn)


def test_a_single_override_string_is_one_assignment():
    scn = tdeadrc.load_scenario("paper-4.1", "simulation.t_final=3.0")
    assert scn.simulation.t_final == 3.0
    with pytest.raises(ConfigError, match="is not a 'key.path=value' string"):
        tdeadrc.load_scenario("paper-4.1", [3.0])


@pytest.mark.parametrize("params, msg", [
    ({"c": [[0.5, 0.6], [0.7, 0.8]]}, r"params\['c'\]: expected one value per set .* shape "
                                      r"\(2, 2\)"),
    ({"c": ["a", "b"]}, r"params\['c'\] = 'a': must be a number"),
    ({"c": [0.5, True]}, r"params\['c'\] = True: must be a number"),
    ({"c": [[0.5], [0.6, 0.7]]}, r"params\['c'\]: rows of different lengths"),
])
def test_batch_parameter_tables_are_checked(params, msg):
    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=0.2"])
    with pytest.raises(ConfigError, match=msg):
        tdeadrc.simulate_batch(scn, params, controller="TDE-ADRC")


@pytest.mark.parametrize("params, msg", [
    ({"c": (0.1, 1.0, 2.0)}, "parameter c: bounds (0.1, 1.0, 2.0) must be a pair (low, high), "
                             "not 3 numbers"),
    ({"c": 0.5}, "parameter c: bounds 0.5 must be a pair"),
    ({"c": "0.1:1"}, "parameter c: bounds '0.1:1' must be a pair"),
    ({"c": ("a", 1.0)}, "parameter c: bound 'a' is not a number"),
    ({"c": (0.1, math.nan)}, "parameter c: bounds [0.1, nan] must be finite"),
    ([("c", 0.1)], "parameter ('c', 0.1): expected"),
])
def test_tune_bounds_must_be_pairs_of_numbers(params, msg):
    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=0.2"])
    with pytest.raises(ConfigError) as e:
        tdeadrc.tune(scn, params, controller="TDE-ADRC", maxiter=1)
    assert msg in str(e.value)


def test_tune_objective_weights_must_be_numbers():
    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=0.2"])
    for objective, msg in [({"itae": "x"}, "weight of itae = 'x' is not a number"),
                           ("..*itae", "unexpected character '.' at column 1"),
                           (3, "expected an index name")]:
        with pytest.raises(ConfigError, match=msg):
            tdeadrc.tune(scn, {"c": (0.1, 1.0)}, controller="TDE-ADRC", objective=objective,
                         maxiter=1)


def test_simulation_grid_rules_on_assignment():
    sim = Simulation()
    with pytest.raises(ConfigError, match="must be at least dt"):
        sim.t_final = 1e-4


# ---- one problem, one line -------------------------------------------------------------------

def test_odd_keys_are_quoted_so_each_problem_stays_on_one_line():
    msg = _error({"name": "x", "controllers": [{"structure": "ADRC-DI"}],
                  "plant": {"a\nb": 1.0, "c d": 2.0},
                  "metrics": {"overshoot_windows": {"w\r": [5.0, 1.0]}}})
    lines = msg.splitlines()
    assert '  plant."a\\nb": unknown key (value 1.0)' in lines
    assert '  plant."c d": unknown key (value 2.0)' in lines
    assert any('overshoot_windows."w\\r" = [5.0, 1.0]: t0 must be < t1' in ln for ln in lines)


def test_a_set_value_cannot_define_further_keys():
    from tdeadrc.scenario.load import parse_value

    assert parse_value("0.5") == 0.5 and parse_value("[1, 2]") == [1, 2]
    assert parse_value("1\nsimulation = 3") == "1\nsimulation = 3"     # text, not TOML
    with pytest.raises(ConfigError, match=r"plant.output_delay = '1\\nx = 2': must be a "
                                          r"number, not a string"):
        tdeadrc.load_scenario("paper-4.1", ["plant.output_delay=1\nx = 2"])
