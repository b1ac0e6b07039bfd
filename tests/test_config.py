"""Scenario validation: bad values named with their key, several problems reported together,
structure/model consistency, delays on the grid, overrides by name and index, every shipped
scenario loads."""

import pytest

import tdeadrc
from tdeadrc.scenario.config import ConfigError
from tdeadrc.scenario.load import (
    apply_override,
    describe_shipped,
    parse_value,
    shipped_names,
)
from tdeadrc.sim.build import CompileError, compile_run


def _err(overrides, source="paper-4.1"):
    with pytest.raises(ConfigError) as e:
        tdeadrc.load_scenario(source, overrides)
    return str(e.value)


@pytest.mark.parametrize("override, expected", [
    ("hysteresis.gamma=0", "hysteresis.gamma = 0: Input should be greater than 0"),
    ("hysteresis.gamma=-1", "hysteresis.gamma = -1"),
    ("simulation.dt=0", "simulation.dt = 0: Input should be greater than 0"),
    ("simulation.dt=-0.001", "simulation.dt = -0.001"),
    ("plant.output_delay=-0.1", "plant.output_delay = -0.1: Input should be greater than or "
                                "equal to 0"),
    ("plant.output_delay=nan", "plant.output_delay = nan: Input should be a finite number"),
    ("controllers.TDE-ADRC.tde.eta=inf", "controllers[1].tde.eta = inf"),
    ("controllers.0.tde.foo=1", "controllers[0].tde.foo: unknown key"),
    ("simulaton.dt=0.001", "simulaton: unknown key"),
    ("controllers.0.structure=\"PIDX\"", "controllers[0].structure = 'PIDX'"),
])
def test_bad_values_are_named(override, expected):
    assert expected in _err([override])


def test_alpha_must_exceed_beta():
    msg = _err(["hysteresis.alpha=0.3", "hysteresis.beta=0.35"])
    assert "alpha = 0.3 must be greater than beta = 0.35" in msg


def test_several_problems_reported_together():
    msg = _err(["hysteresis.gamma=0", "simulation.dt=0"])
    assert "hysteresis.gamma" in msg and "simulation.dt" in msg


def test_structure_and_model_consistency():
    assert "controller names must be unique" in _err(["controllers.1.name=\"ADRC-DI\""])
    assert "either as A, B, C or as num, den" in _err(["plant.num=[1.0]", "plant.den=[1.0, 1.0]"])
    assert ("plant.switches[0].t = 50.0: is after the end of the run (simulation.t_final = "
            "40.0)") in _err(["plant.switches.0.t=50.0"], "paper-4.3")


def test_delay_not_on_grid_refused_before_running():
    scn = tdeadrc.load_scenario("paper-4.1", ["plant.output_delay=0.1005"])
    with pytest.raises(ValueError, match="plant.output_delay = 0.1005 s is not a whole number"):
        compile_run(scn, scn.controllers[0])
    scn = tdeadrc.load_scenario("paper-4.1", ["plant.output_delay=0.1005",
                                              "simulation.delay_rounding=\"round\""])
    with pytest.warns(UserWarning, match="rounded"):
        assert compile_run(scn, scn.controllers[0]).plant.n_out[0] in (100, 101)


def test_state_index_out_of_range():
    scn = tdeadrc.load_scenario("paper-4.4", ["disturbance.eq26.state_index=5"])
    with pytest.raises(CompileError, match="state_index = 5"):
        compile_run(scn, scn.controllers[0])


def test_overrides_by_name_index_and_types():
    scn = tdeadrc.load_scenario("paper-4.1", [
        "controllers.TDE-ADRC.tde.eta=0.01", "controllers.3.espo.omega_e=5",
        "hysteresis.enabled=true", "plant.B=[0.0, 3.0]"])
    assert scn.controller("TDE-ADRC").tde.eta == 0.01
    assert scn.controller("TDE-PESO-ADRC").espo.omega_e == 5.0
    assert scn.hysteresis.enabled and scn.plant.B == [0.0, 3.0]
    assert parse_value("abc") == "abc" and parse_value("[1, 2]") == [1, 2]
    with pytest.raises(ConfigError, match="no element 'PID'"):
        apply_override({"controllers": [{"structure": "ADRC-DI"}]}, "controllers.PID.x=1")
    with pytest.raises(ConfigError, match="expected key.path=value"):
        apply_override({}, "novalue")


def test_shipped_scenarios():
    names = shipped_names()
    for required in ("paper-4.1", "paper-4.2", "paper-4.3", "paper-4.4", "paper-4.6",
                     "paper-fig1"):
        assert required in names
    for name, desc in describe_shipped():
        assert desc, name
        tdeadrc.load_scenario(name)


def test_unknown_scenario_lists_the_shipped_ones():
    msg = _err([], "no-such-scenario")
    assert "not a shipped scenario" in msg and "paper-4.1" in msg


def test_tf_plant_same_as_state_space():
    ref = tdeadrc.load_scenario("paper-4.1")
    paper_adrc = ref.given()["controllers"][0]     # the paper's ADRC-DI as its file spells it
    scn = tdeadrc.load_scenario({
        "name": "tf", "plant": {"num": [2.0], "den": [1.0, 3.0, 2.0], "output_delay": 0.1},
        "controllers": [paper_adrc]})
    a = tdeadrc.simulate(scn).metrics["itae"]
    b = tdeadrc.simulate(ref, "ADRC-DI").metrics["itae"]
    assert a == pytest.approx(b, rel=1e-6)  # a different realisation of the same plant


def _with_toml(extra: str, tmp_path):
    """paper-4.1 with ``extra`` TOML text appended: the outside reference for --set."""
    from tdeadrc.scenario.load import _shipped_text

    f = tmp_path / "s.toml"
    f.write_text(_shipped_text("paper-4.1") + "\n" + extra)
    return tdeadrc.load_scenario(f)


def test_set_appends_to_a_list(tmp_path):
    step = '{kind="step", amplitude=0.1, t_start=5.0}'
    ref = _with_toml('[[disturbance.input]]\nkind = "step"\namplitude = 0.1\nt_start = 5.0\n',
                     tmp_path)
    # the whole table at once, and field by field through the element just appended
    one = tdeadrc.load_scenario("paper-4.1", [f"disturbance.input.+={step}"])
    two = tdeadrc.load_scenario("paper-4.1", [
        "disturbance.input.+.kind=step", "disturbance.input.-1.amplitude=0.1",
        "disturbance.input.-1.t_start=5.0"])
    assert ref.disturbance.input[0].amplitude == 0.1 and len(ref.disturbance.input) == 1
    assert one.disturbance == ref.disturbance and two.disturbance == ref.disturbance
    # appending again adds a second entry after the first
    ref2 = _with_toml('[[disturbance.output]]\nkind = "step"\namplitude = 0.1\nt_start = 5.0\n'
                      '[[disturbance.output]]\nkind = "sine"\namplitude = 0.2\n', tmp_path)
    both = tdeadrc.load_scenario("paper-4.1", [
        f"disturbance.output.+={step}", "disturbance.output.+.kind=sine",
        "disturbance.output.-1.amplitude=0.2"])
    assert both.disturbance == ref2.disturbance
    # a controller added to the scenario's list
    extra = tdeadrc.load_scenario("paper-4.1", [
        'controllers.+={structure="LADRC", name="L", eso={b0=2.0}, nlsef={omega_c=5.0}}'])
    ref3 = _with_toml('[[controllers]]\nstructure = "LADRC"\nname = "L"\n'
                      'eso = { b0 = 2.0 }\nnlsef = { omega_c = 5.0 }\n', tmp_path)
    assert [c.name for c in extra.controllers][-2:] == ["TDE-PESO-ADRC", "L"]
    assert extra.controllers == ref3.controllers


def test_set_append_needs_a_list():
    with pytest.raises(ConfigError, match=r"'\+' appends to a list.*'simulation'"):
        tdeadrc.load_scenario("paper-4.1", ["simulation.+=1"])
    with pytest.raises(ConfigError, match=r"'\+' appends to a list.*'simulation'"):
        tdeadrc.load_scenario("paper-4.1", ["simulation.+.dt=1"])


def test_load_scenario_from_a_scenario_with_overrides():
    scn = tdeadrc.load_scenario("paper-4.1")
    before = scn.model_dump()
    ov = ["plant.output_delay=0.12", "controllers.TDE-ADRC.tde.eta=0.01"]
    new = tdeadrc.load_scenario(scn, ov)
    # the same as the file loaded with the same overrides, defaults derived again
    assert new == tdeadrc.load_scenario("paper-4.1", ov)
    assert new.plant.output_delay == 0.12 and new.controller("TDE-ADRC").tde.eta == 0.01
    assert new is not scn and scn.model_dump() == before   # the given one is not changed
    assert tdeadrc.load_scenario(scn) is scn
    loop = tdeadrc.load_scenario("paper-fig1")
    assert tdeadrc.load_scenario(loop, ["hysteresis.gamma=0.5"]).hysteresis.gamma == 0.5
    with pytest.raises(ConfigError, match="plant.output_delay"):
        tdeadrc.load_scenario(scn, ["plant.output_delay=-1"])


def test_one_override_string_is_one_override():
    one = tdeadrc.load_scenario("paper-4.1", "plant.output_delay=0.12")
    assert one.plant.output_delay == 0.12
    assert one == tdeadrc.load_scenario("paper-4.1", ["plant.output_delay=0.12"])
    with pytest.raises(ConfigError, match="not a 'key.path=value' string"):
        tdeadrc.load_scenario("paper-4.1", [("plant.output_delay", 0.12)])
