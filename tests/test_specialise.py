"""Compile-time specialisation of the closed loop (sim.codegen.specialise, sim.loop.structure).

The specialised loop must compute the very same floats as the general one: it keeps the
same statements of the same blocks and only drops branches its fixed flags rule out.
"""

from __future__ import annotations

import ast
import math
import inspect
import textwrap

import numpy as np
import pytest

import tdeadrc
from tdeadrc.sim import loop
from tdeadrc.sim.build import compile_run
from tdeadrc.sim.codegen import specialise

# these tests check the level each run chooses itself (see tests/conftest.py)
pytestmark = pytest.mark.auto_loop_level

KIND_A = 1


def _sample(x: float, flag, kind):
    on = flag
    k = kind
    unused, scale = (0, 2.0)
    y = x
    if on and k == KIND_A:
        y = y * scale
    elif not on:
        y = -y
    else:
        y = y + 1.0
    z = y if k != KIND_A else y - 3.0
    return z


def _specialised(constants):
    node = ast.parse(textwrap.dedent(inspect.getsource(_sample))).body[0]
    out = specialise(node, constants, {"KIND_A": KIND_A})
    ns: dict = {}
    exec(compile(ast.Module([ast.fix_missing_locations(out)], []), "<t>", "exec"), ns)
    return out, ns["_sample"]


@pytest.mark.parametrize("flag", [True, False])
@pytest.mark.parametrize("kind", [0, 1])
def test_specialised_function_agrees_with_the_general_one(flag, kind):
    tree, fn = _specialised({"on": flag, "k": kind})
    text = ast.unparse(tree)
    assert " if " not in text and "elif" not in text and "\n    if" not in text
    for x in (-2.5, 0.0, 1.25):
        assert fn(x, None, None) == _sample(x, flag, kind)


def test_tuple_targets_can_be_fixed():
    _, fn = _specialised({"scale": 5.0, "on": True, "k": KIND_A})
    assert fn(2.0, None, None) == 2.0 * 5.0 - 3.0


def test_a_name_assigned_twice_cannot_be_fixed():
    with pytest.raises(TypeError, match="y"):
        _specialised({"y": 1.0})
    with pytest.raises(TypeError, match="nothere"):
        _specialised({"nothere": 1})


# slow: three or four loops of its own per case (general, structure, free state counts)
@pytest.mark.slow
@pytest.mark.parametrize("scenario, controller", [
    ("paper-4.4", "TDE-PESO-ADRC"),
    ("paper-4.4", "ADRC-DI"),
    ("plant-pendulum", "TDE-ADRC"),
])
def test_specialised_loop_equals_general_loop_bit_for_bit(scenario, controller):
    scn = tdeadrc.load_scenario(scenario)
    run = compile_run(scn, scn.controller(controller))
    general = loop.general_loop(run.kernel)
    full = loop.restructured(run.kernel, run.fp, run.ip, "structure")
    # the same structure with the state counts read at run time
    free = loop.loop_for(loop._ORIGIN[run.kernel][0],
                         loop.structure(run.fp, run.ip, "structure"))
    assert len({general, run.kernel, full, free}) == 4
    outs = []
    for kernel in (run.kernel, full, free, general):
        y = np.zeros(run.n_steps)
        rec = np.zeros((run.n_steps, loop.NREC))
        eff = np.zeros(loop.NEFF)
        done = kernel(*run.kernel_args(), y, rec, eff)
        outs.append((done, y, rec, eff))
    assert {o[0] for o in outs} == {run.n_steps}
    for other in outs[1:]:
        for a, b in zip(outs[0][1:], other[1:]):
            assert np.array_equal(a, b)


def test_structure_names_flags_not_numbers():
    scn = tdeadrc.load_scenario("paper-4.4")
    run = compile_run(scn, scn.controller("TDE-PESO-ADRC"))
    s = dict(loop.structure(run.fp, run.ip, "structure"))
    assert s["adrc"] is True and s["_controller_step_peso"] is True
    assert "_controller_step_nd" not in s          # a delay is a number, not structure
    fam = loop.structure(run.fp, run.ip, "family")
    assert fam == (("adrc", True), ("_controller_step_order", 2), ("_controller_step_zoh", False),
                   ("_controller_step_init_out", False), ("_controller_step_profile", False))
    assert set(fam) <= set(loop.structure(run.fp, run.ip, "structure"))
    fp = run.fp.copy()
    fp[loop.F_ETA] *= 2.0                           # other gains: the same structure
    assert loop.structure(fp, run.ip, "structure") == loop.structure(run.fp, run.ip,
                                                                     "structure")
    assert loop.restructured(run.kernel, fp, run.ip) is run.kernel
    with pytest.raises(ValueError, match="specialisation level = 'all'"):
        loop.structure(run.fp, run.ip, "all")


# ---- source-level splicing of the blocks (sim.codegen.splice_blocks) ----------------------

from tdeadrc.blocks.delay import ring_read, ring_write          # noqa: E402
from tdeadrc.blocks.han import fal_scaled, fhan, sign            # noqa: E402
from tdeadrc.blocks.hysteresis import duhem_step                 # noqa: E402
from tdeadrc.sim.codegen import splice                           # noqa: E402


def _blocks_template(e: float, a: float, x2: float, buf: np.ndarray, k: int, lag: int):
    # calls as statements, inside expressions, in an if test, with expression arguments,
    # one in a conditional expression that is assigned (spliced into an if statement) and
    # one in a conditional expression inside another expression (must stay a call)
    ring_write(buf, k, e)
    f = fal_scaled(e, a, 0.1, 0.1 ** (1.0 - a))
    g = 2.0 * fhan(e, x2, 10.0, 0.01) + sign(x2 - e) * fal_scaled(x2, 0.5, 0.2, 0.2 ** 0.5)
    if ring_read(buf, k, lag) > 0.0:
        g += 1.0
    h = duhem_step(0, e, x2, e + x2, 0.5, 1.0, 0.3)
    w = ring_read(buf, k, lag) if lag > 0 else -1.0
    w += 0.5 * (ring_read(buf, k, lag + 1) if lag > 1 else 0.0)
    return f, g, h, w


def _call_names(fn) -> set[str]:
    tree = ast.parse(inspect.getsource(fn.py_func))
    return {n.func.id for n in ast.walk(tree)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}


def test_blocks_are_spliced_at_source_level_and_compute_the_same_floats():
    """Every call of a block becomes its statements (multiple returns folded into one
    exit, nested calls hoisted, an assigned ``a if c else b`` turned into an ``if``),
    except the one under ``a if c else b`` inside another expression; the spliced
    function returns what the blocks called one by one (plain Python) return."""
    spliced = splice(_blocks_template, {}, "_blocks_spliced", "tdeadrc._jit:jit_nocache")
    names = _call_names(spliced)
    assert not names & {"fal_scaled", "fhan", "sign", "duhem_step", "ring_write"}
    src = inspect.getsource(spliced.py_func)
    assert src.count("ring_read(") == 1   # the conditional one inside an expression
    assert "if lag > 0:" in src           # the assigned one, spliced
    rng = np.random.default_rng(7)
    for _ in range(300):
        e, x2 = rng.normal(scale=rng.choice([0.05, 1.0, 30.0]), size=2)
        a = float(rng.choice([0.25, 0.5, 0.75, 1.0]))
        k, lag = int(rng.integers(0, 40)), int(rng.integers(0, 5))
        buf1 = rng.normal(size=8)
        buf2 = buf1.copy()
        got = spliced(e, a, x2, buf1, k, lag)
        want = _blocks_template(e, a, x2, buf2, k, lag)    # the blocks compiled one by one
        py = (fal_scaled.py_func(e, a, 0.1, 0.1 ** (1.0 - a)),)
        assert got == want and got[0] == py[0]
        assert np.array_equal(buf1, buf2)


def test_single_exit_moves_the_rest_into_the_branches():
    from tdeadrc.sim.codegen import _single_exit

    src = textwrap.dedent('''
    def f(x):
        if x > 1:
            if x > 3:
                return 3
            x = x * 2
        elif x < -1:
            return -1
        y = x + 1
        return y
    ''')
    fn = ast.parse(src).body[0]
    body = _single_exit(fn.body, [ast.Name(id="r", ctx=ast.Store())])
    assert not any(isinstance(n, ast.Return) for s in body for n in ast.walk(s))
    ns: dict = {}
    code = "def g(x):\n" + textwrap.indent(ast.unparse(ast.fix_missing_locations(
        ast.Module(body, []))), "    ") + "\n    return r\n"
    exec(code, ns)
    exec(src, ns)
    for x in (-5, -1, 0, 1, 2, 3, 4):
        assert ns["g"](x) == ns["f"](x)


def test_a_spliced_module_is_found_again_by_what_it_is_made_from():
    """The generated module is keyed by its inputs: the same inputs find it without
    splicing; other constants or another template make another module."""
    from tdeadrc._jit import find_generated
    from tdeadrc.sim.codegen import _splice_key

    f1 = splice(_blocks_template, {}, "_blocks_keyed", "tdeadrc._jit:jit_nocache")
    key = _splice_key(_blocks_template, {}, "_blocks_keyed", "tdeadrc._jit:jit_nocache", None)
    mod = find_generated("_blocks_keyed", key)
    assert mod is not None and mod._blocks_keyed is f1
    assert _splice_key(_blocks_template, {}, "_blocks_keyed", "tdeadrc._jit:jit_nocache",
                       {"f": 1.0}) != key
    assert _splice_key(_sample, {}, "_blocks_keyed", "tdeadrc._jit:jit_nocache", None) != key
    assert find_generated("_blocks_keyed", "0" * 16) is None


@pytest.mark.slow
def test_a_large_batch_of_one_structure_runs_the_fully_specialised_loop(monkeypatch):
    """Past loop.STRUCTURE_STEPS steps in all, a batch of one structure takes the loop
    with every flag fixed, and gives what the family loop of single runs gives."""
    from tdeadrc.scenario.fields import resolve_field
    from tdeadrc.sim.batch import prepare, run_prepared

    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=2.0"])
    ctrl = scn.controller("TDE-PESO-ADRC")
    etas = np.array([[0.05], [0.1], [0.2]])
    refs = [resolve_field(scn, ctrl, "eta")]
    small, _, _ = prepare(scn, ctrl, refs, etas, "raise")
    monkeypatch.setattr(loop, "STRUCTURE_STEPS", 3 * 2001)
    big, _, _ = prepare(scn, ctrl, refs, etas, "raise")
    run = compile_run(scn, ctrl)
    full = loop.restructured(run.kernel, run.fp, run.ip, "structure")
    assert small.kernel is run.kernel and big.kernel is full
    done_s, met_s, st_s, y_s, _ = run_prepared(small, "y")
    done_b, met_b, st_b, y_b, _ = run_prepared(big, "y")
    assert np.array_equal(y_s, y_b) and np.array_equal(met_s, met_b, equal_nan=True)
    assert np.array_equal(done_s, done_b) and np.array_equal(st_s, st_b)


# ---- state counts fixed at compile time (sim.codegen.fix_shapes) --------------------------

def _shaped_template(a, b):
    n = a.shape[0]
    c = np.zeros(n)
    acc = 0.0
    for i in range(a.shape[0]):
        c[i] = a[i] * b[i, i]
        acc += c[i]
    return acc + c.shape[0] + b.shape[1]


def test_fixed_shapes_become_constants_and_are_checked_on_entry():
    import inspect

    fn = splice(_shaped_template, {}, "_shaped_fixed", "tdeadrc._jit:jit_nocache",
                shapes={"a": (3,), "b": (3, None), "c": (3,)})
    text = inspect.getsource(fn.py_func)
    assert "a.shape[0]" not in text.split("raise")[1]    # only the entry check reads it
    assert "b.shape[1]" in text and "c.shape" not in text
    a = np.array([1.0, 2.0, 3.0])
    b = np.arange(12.0).reshape(3, 4)
    # by hand: sum a_i b_ii + len(c) + columns of b
    assert fn(a, b) == 1.0 * 0.0 + 2.0 * 5.0 + 3.0 * 10.0 + 3 + 4
    with pytest.raises(ValueError, match="array lengths differ"):
        fn(np.ones(2), np.ones((2, 2)))
    with pytest.raises(ValueError, match="array lengths differ"):
        fn(np.ones(3), np.ones((2, 4)))


def _reassigned_template(a):
    a = a + 1.0
    return a.shape[0]


def test_shape_of_a_reassigned_array_cannot_be_fixed():
    with pytest.raises(TypeError, match="cannot fix the shape of a"):
        splice(_reassigned_template, {}, "_reassigned_fixed", "tdeadrc._jit:jit_nocache",
               shapes={"a": (2,)})


def test_loop_for_the_state_counts_refuses_other_counts():
    from tdeadrc.studies.runner import only_controllers

    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=0.5"])
    peso = compile_run(scn, scn.controller("TDE-PESO-ADRC"))
    alone = only_controllers(scn, ["TDE-ADRC"])
    plain = compile_run(alone, alone.controller("TDE-ADRC"))
    assert loop.dims(peso.x0, peso.predictor.Phi) == (2, 3)
    assert loop.dims(plain.x0, plain.predictor.Phi) == (2, 1)   # the inert placeholder
    assert plain.loop_states == 0 and plain.kernel_args()[9].shape == (1, 1)
    assert peso.kernel is not plain.kernel
    y = np.zeros(plain.n_steps)
    with pytest.raises(ValueError, match="array lengths differ"):
        peso.kernel(*plain.kernel_args(), y, np.zeros((0, loop.NREC)), np.zeros(loop.NEFF))


def test_the_paper_runs_share_one_loop():
    """Every ADRC run of reproduce's scenarios runs one compiled loop: a controller
    without a predictor is given inert zeros of its family's predictor size."""
    from tdeadrc.paper.warmup import REPRODUCE_SCENARIOS

    kernels, own = set(), set()
    for name in REPRODUCE_SCENARIOS[1:] + ("study-tde-sensitivity", "study-delay-robustness"):
        scn = tdeadrc.load_scenario(name)
        for c in scn.controllers:
            run = compile_run(scn, c)
            kernels.add(run.kernel)
            own.add(loop.dims(run.x0, run.predictor.Phi))
            args = run.kernel_args()
            assert args[9].shape == (3, 3)     # the loop's predictor size, for every run
            if not c.uses_predictor:
                assert run.loop_states == 3 and run.predictor.Phi.shape == (1, 1)
                assert all(not a.any() for a in args[9:14])
    assert len(kernels) == 1 and own == {(2, 1), (2, 3)}


# slow: compiles the loop of a structure alone
@pytest.mark.slow
def test_a_run_given_inert_predictor_zeros_is_bit_identical():
    """A controller without a predictor (or Smith model) beside one that has one runs its
    family's loop with zero predictor arrays of that size: the same numbers, bit for bit,
    as the loop of its structure alone with its own 1-state placeholder."""
    from tdeadrc.studies.runner import only_controllers

    controller = "ADRC-DI"
    scn = tdeadrc.load_scenario("paper-4.4", ["simulation.t_final=25.0"])
    alone_scn = only_controllers(scn, [controller])
    shared, alone = (compile_run(s, s.controller(controller)) for s in (scn, alone_scn))
    assert (shared.loop_states, alone.loop_states) == (3, 0)
    assert shared.kernel is not alone.kernel
    a = tdeadrc.simulate(scn, controller)
    b = tdeadrc.simulate(alone_scn, controller)
    assert a.status == b.status
    for k in a.signals:
        assert np.array_equal(a.signals[k], b.signals[k]), k
    assert a.metrics == b.metrics


def test_common_loop_reads_at_run_time_only_what_differs():
    s = (("adrc", True), ("_controller_step_order", 2), ("_controller_step_zoh", False),
         ("_controller_step_init_out", False), ("_controller_step_profile", False))
    a, b = loop.loop_for(None, s, (2, 3)), loop.loop_for(None, s, (2, 1))
    assert loop.common_loop({a}) is a
    assert loop.common_loop({a, b}) is loop.loop_for(None, s)
    other = loop.loop_for(None, s[:1] + (("_controller_step_order", 1),) + s[2:], (2, 3))
    assert loop.common_loop({a, other}) is loop.run_loop
    assert loop.loop_for(None, None, (2, 3)) is loop.run_loop    # no structure, no dims


@pytest.mark.parametrize("scenario, controller", [
    ("paper-4.4", "TDE-PESO-ADRC"), ("paper-4.1", "ADRC-DI"), ("fopdt-benchmark", "SP-PI"),
    ("motor-position", "TDE-LADRC"),
])
def test_structure_memo_key_covers_what_the_flags_read(scenario, controller):
    """structure() is remembered by ip and the finiteness of the rate limit: no other
    entry of fp may change a flag."""
    scn = tdeadrc.load_scenario(scenario)
    run = compile_run(scn, scn.controller(controller))
    rng = np.random.default_rng(7)
    for level in loop.SPECIALISE_LEVELS:
        ref = loop._structure(run.fp, run.ip, level)
        assert loop.structure(run.fp, run.ip, level) == ref
        for _ in range(200):
            fp = run.fp.copy()
            j = rng.integers(loop.NF, size=rng.integers(1, loop.NF))
            fp[j] = rng.choice([0.0, -1.0, 1e-300, 3.7, 1e300, np.inf, -np.inf, np.nan],
                               size=j.shape)
            with np.errstate(all="ignore"):    # the settings' arithmetic on inf, nan
                fresh = loop._structure(fp, run.ip, level)
                assert loop.structure(fp, run.ip, level) == fresh


# ---- which level a run gets (sim.build.specialisation) -------------------------------------

def test_a_controller_alone_in_its_family_gets_its_structures_loop():
    """The only ADRC (or PID) controller of a scenario runs the loop with every flag
    fixed; beside others of its family it runs their shared family loop.  The numbers
    are the same either way, bit for bit."""
    from tdeadrc.studies.runner import only_controllers

    scn = tdeadrc.load_scenario("paper-4.4")
    ctrl = scn.controller("TDE-PESO-ADRC")
    shared = compile_run(scn, ctrl)
    alone_scn = only_controllers(scn, ["TDE-PESO-ADRC"])
    alone = compile_run(alone_scn, ctrl)
    assert (shared.level, alone.level) == ("family", "structure")
    assert alone.kernel is loop.restructured(shared.kernel, shared.fp, shared.ip, "structure")
    assert shared.kernel is loop.restructured(alone.kernel, alone.fp, alone.ip, "family")
    a = tdeadrc.simulate(scn, "TDE-PESO-ADRC")
    b = tdeadrc.simulate(alone_scn, "TDE-PESO-ADRC")
    assert a.status == b.status == "converged"
    assert a.signals.keys() == b.signals.keys()
    for k in a.signals:
        assert np.array_equal(a.signals[k], b.signals[k]), k
    assert a.metrics == b.metrics
    # the family is what counts: one PID beside ADRC controllers is alone in its own
    mixed = tdeadrc.load_scenario("fopdt-benchmark")
    levels = {c.name: compile_run(mixed, c).level for c in mixed.controllers}
    assert levels == {"SIMC-PI": "family", "SP-PI": "family", "LADRC-1": "family",
                      "TDE-LADRC": "family"}
    pid_only = only_controllers(mixed, ["SP-PI", "LADRC-1"])
    assert {c.name: compile_run(pid_only, c).level for c in pid_only.controllers} == {
        "SP-PI": "structure", "LADRC-1": "structure"}


def test_the_loop_level_set_in_the_environment_applies_to_every_run(monkeypatch, capsys):
    """TDEADRC_LOOP_LEVEL imposes one level: a controller alone in its family then runs the
    family loop (what the rest of the suite does), a shared one its structure's, and the
    numbers stay the same bit for bit; a value it does not know is refused naming it."""
    from tdeadrc.cli.main import main as cli
    from tdeadrc.scenario.config import ConfigError
    from tdeadrc.studies.runner import only_controllers

    scn = tdeadrc.load_scenario("paper-4.4")
    alone_scn = only_controllers(scn, ["TDE-PESO-ADRC"])
    ctrl = scn.controller("TDE-PESO-ADRC")
    auto = compile_run(alone_scn, ctrl)
    ref = tdeadrc.simulate(alone_scn, "TDE-PESO-ADRC")
    monkeypatch.setenv("TDEADRC_LOOP_LEVEL", "family")
    forced = compile_run(alone_scn, ctrl)
    assert (auto.level, forced.level) == ("structure", "family")
    assert forced.kernel is compile_run(scn, ctrl).kernel
    got = tdeadrc.simulate(alone_scn, "TDE-PESO-ADRC")
    assert got.status == ref.status == "converged"
    for k in ref.signals:
        assert np.array_equal(got.signals[k], ref.signals[k]), k
    assert got.metrics == ref.metrics
    monkeypatch.setenv("TDEADRC_LOOP_LEVEL", "Structure")
    assert compile_run(scn, ctrl).level == "structure"
    monkeypatch.setenv("TDEADRC_LOOP_LEVEL", "auto")
    assert compile_run(scn, ctrl).level == "family"
    monkeypatch.setenv("TDEADRC_LOOP_LEVEL", "fast")
    with pytest.raises(ConfigError, match="TDEADRC_LOOP_LEVEL = 'fast': must be one of "
                                          "family, structure or auto"):
        compile_run(scn, ctrl)
    assert cli(["run", "paper-4.4", "--controller", "TDE-PESO-ADRC"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["tdeadrc run: error: TDEADRC_LOOP_LEVEL = 'fast': must be one of "
                   "family, structure or auto"]


def test_common_loop_of_structures_within_one_family_is_the_family_loop():
    s = dict(loop.structure(*_settings("paper-4.4", "TDE-PESO-ADRC"), "structure"))
    other = {**s, "_controller_step_peso": False}
    fam = tuple((k, v) for k, v in s.items()
                if k == "adrc" or k.split("_controller_step_")[-1] in loop.FAMILY_FLAGS)
    a = loop.loop_for(None, tuple(s.items()), (2, 3))
    b = loop.loop_for(None, tuple(other.items()), (2, 1))
    assert loop.common_loop({a, b}) is loop.loop_for(None, fam)
    assert fam == loop.structure(*_settings("paper-4.4", "TDE-PESO-ADRC"), "family")
    # a family flag differs: nothing narrower than the general loop runs both
    c = loop.loop_for(None, tuple({**s, "_controller_step_order": 3}.items()), (2, 3))
    assert loop.common_loop({a, c}) is loop.run_loop


def _settings(scenario: str, controller: str):
    scn = tdeadrc.load_scenario(scenario)
    run = compile_run(scn, scn.controller(controller))
    return run.fp, run.ip


# slow: compiles the loop of a structure alone
@pytest.mark.slow
def test_a_batch_takes_the_level_of_its_scenarios_runs():
    """The sets of a one-controller scenario run its structure's loop, also when the fast
    path turns a flag on (a finite rate limit where the base run has none), and give what
    single runs give; beside other controllers of the family, the family loop."""
    from tdeadrc.scenario.fields import resolve_field
    from tdeadrc.sim.batch import prepare, run_prepared
    from tdeadrc.studies.runner import only_controllers

    full = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=2.0"])
    ctrl = full.controller("TDE-ADRC")
    rates = np.array([[20.0], [50.0]])
    for scn, level in ((only_controllers(full, ["TDE-ADRC"]), "structure"), (full, "family")):
        prep, _, _ = prepare(scn, ctrl, [resolve_field(scn, ctrl, "saturation.rate_max")],
                             rates, "raise")
        _, _, _, y, _ = run_prepared(prep, "y")
        for i, rate in enumerate(rates[:, 0]):
            raw = scn.model_dump()
            for c in raw["controllers"]:
                c["saturation"]["rate_max"] = float(rate)
            one_scn = tdeadrc.load_scenario(raw)
            one = compile_run(one_scn, one_scn.controller("TDE-ADRC"))
            assert one.level == level and prep.kernel is one.kernel
            assert np.array_equal(y[i], tdeadrc.simulate(one_scn, "TDE-ADRC", False).y)
