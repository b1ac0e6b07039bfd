"""Compile-time specialisation of the closed loop (sim.codegen.specialise, sim.loop.structure).

The specialised loop must compute the very same floats as the general one: it keeps the
same statements of the same blocks and only drops branches its fixed flags rule out.
"""

from __future__ import annotations

import ast
import inspect
import textwrap

import numpy as np
import pytest

import tdeadrc
from tdeadrc.sim import loop
from tdeadrc.sim.build import compile_run
from tdeadrc.sim.codegen import specialise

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


@pytest.mark.parametrize("scenario, controller", [
    ("paper-4.4", "TDE-PESO-ADRC"),
    ("paper-4.4", "ADRC-DI"),
    ("plant-pendulum", "TDE-ADRC"),
])
def test_specialised_loop_equals_general_loop_bit_for_bit(scenario, controller):
    scn = tdeadrc.load_scenario(scenario)
    run = compile_run(scn, scn.controller(controller))
    general = loop.general_loop(run.kernel)
    full = loop.loop_for(loop._PLANT_OF[run.kernel],
                         loop.structure(run.fp, run.ip, "structure"))
    assert len({general, run.kernel, full}) == 3
    outs = []
    for kernel in (run.kernel, full, general):
        y = np.zeros(run.n_steps)
        rec = np.zeros((run.n_steps, loop.NREC))
        eff = np.zeros(loop.NEFF)
        done = kernel(*run.kernel_args(), y, rec, eff)
        outs.append((done, y, rec, eff))
    assert outs[0][0] == outs[1][0] == outs[2][0] == run.n_steps
    for other in outs[1:]:
        for a, b in zip(outs[0][1:], other[1:]):
            assert np.array_equal(a, b)


def test_structure_names_flags_not_numbers():
    scn = tdeadrc.load_scenario("paper-4.4")
    run = compile_run(scn, scn.controller("TDE-PESO-ADRC"))
    s = dict(loop.structure(run.fp, run.ip, "structure"))
    assert s["adrc"] is True and s["_controller_step_peso"] is True
    assert "_controller_step_nd" not in s          # a delay is a number, not structure
    assert loop.structure(run.fp, run.ip, "family") == (("adrc", True),)
    fp = run.fp.copy()
    fp[loop.F_ETA] *= 2.0                           # other gains: the same structure
    assert loop.structure(fp, run.ip, "structure") == loop.structure(run.fp, run.ip,
                                                                     "structure")
    assert loop.restructured(run.kernel, fp, run.ip) is run.kernel
    with pytest.raises(ValueError, match="specialisation level = 'all'"):
        loop.structure(run.fp, run.ip, "all")
