"""Rewrites of the generated loops that only save compilation: the branch-free signum
(tdeadrc.sim.codegen.branchless_signs) gives the float of the signum it replaces for every
input, and a block called in a conditional expression is spliced like any other call
(tdeadrc.sim.codegen.splice_blocks), with the same values."""

from __future__ import annotations

import ast
import math
import textwrap

import numba
import numpy as np
import pytest

from tdeadrc.blocks.delay import ring_read
from tdeadrc.sim.codegen import branchless_signs, splice_blocks

# zeros of both signs, NaN, infinities, the smallest subnormal, ordinary values
VALUES = np.array([0.0, -0.0, math.nan, -math.nan, math.inf, -math.inf, 5e-324, -5e-324,
                   1e-300, -1e-300, 0.5, -0.5, 3.0, -7.25, 1e308, -1e308])


def _signum(x: float) -> float:
    """The signum of Han's formulas written out here: 1 above zero, -1 below it, and +0.0
    for a zero of either sign and for NaN (neither comparison holds)."""
    if x > 0:
        return 1.0
    if x < 0:
        return -1.0
    return 0.0


SPLICED = """
def f(x, y):
    t = x * y
    if t > 0.0:
        s = 1.0
    elif t < 0.0:
        s = -1.0
    else:
        s = 0.0
    return s
"""


def _rewrite(src: str) -> ast.FunctionDef:
    fn = ast.parse(textwrap.dedent(src)).body[0]
    return ast.fix_missing_locations(branchless_signs(fn))


def _compile(fn: ast.FunctionDef, jit: bool):
    ns: dict = {}
    exec(compile(ast.Module(body=[fn], type_ignores=[]), "<generated>", "exec"), ns)
    return numba.njit(ns["f"]) if jit else ns["f"]


def test_signum_becomes_one_statement_without_branch():
    fn = _rewrite(SPLICED)
    assert not any(isinstance(n, ast.If) for n in ast.walk(fn))
    assert ast.unparse(fn.body[1]) == "s = (t > 0.0) * 1.0 - (t < 0.0) * 1.0"


@pytest.mark.parametrize("jit", [False, True], ids=["python", "numba"])
def test_same_bits_as_the_signum_for_every_input(jit):
    f = _compile(_rewrite(SPLICED), jit)
    for x in VALUES:
        got = f(float(x), 1.0)
        want = _signum(float(x))
        # bit for bit: +0.0 is not -0.0
        assert np.float64(got).tobytes() == np.float64(want).tobytes(), (x, got, want)


@pytest.mark.parametrize("src", [
    # the else value is -0.0: not the signum's +0.0
    SPLICED.replace("s = 0.0", "s = -0.0"),
    # another variable in the second test
    SPLICED.replace("elif t < 0.0", "elif x < 0.0"),
    # other values
    SPLICED.replace("s = -1.0", "s = -2.0"),
    # two targets
    SPLICED.replace("        s = -1.0", "        r = -1.0"),
    # an integer zero in the test compares as the float does, but is left alone
    SPLICED.replace("if t > 0.0", "if t > 0"),
    # a statement besides the assignment
    SPLICED.replace("        s = 1.0", "        s = 1.0\n        y = 2.0"),
])
def test_anything_else_is_left_as_it_is(src):
    before = ast.unparse(ast.parse(textwrap.dedent(src)).body[0])
    assert ast.unparse(_rewrite(src)) == before


def test_generated_loop_keeps_no_signum_branch():
    """The shared loop of the paper's ADRC structures, as generated: every spliced signum
    is rewritten (none of the three-way branches is left)."""
    from tdeadrc.scenario.load import load_scenario
    from tdeadrc.sim.build import compile_run

    scn = load_scenario("paper-4.1")
    run = compile_run(scn, scn.controllers[0])
    src = ast.parse(open(run.kernel.py_func.__code__.co_filename).read())
    loop = next(n for n in src.body if isinstance(n, ast.FunctionDef))
    assert ast.unparse(branchless_signs(loop)) == ast.unparse(loop)
    assert ast.unparse(loop).count("* 1.0 - (") >= 20


def _conditional_read(buf, k, lag, direct, other):
    # the shape of the controller's ESO input: a value, or a ring buffer's sample
    x = other if direct else ring_read(buf, k, lag)
    return x


def _read(buf, k, lag):
    """A ring buffer's sample of step k - lag (zero before the start), written out here."""
    return 0.0 if k - lag < 0 else buf[(k - lag) % buf.shape[0]]


@pytest.mark.parametrize("jit", [False, True], ids=["python", "numba"])
def test_block_in_a_conditional_expression_is_spliced(jit):
    import inspect

    tree = ast.parse(textwrap.dedent(inspect.getsource(_conditional_read))).body[0]
    used = {"ring_read": ring_read}
    tree = ast.fix_missing_locations(splice_blocks(tree, used))
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)]
    assert not calls, ast.unparse(tree)
    assert any(isinstance(n, ast.If) for n in tree.body)
    tree.name = "f"
    f = _compile(tree, jit)
    buf = np.arange(8.0) * 1.5 - 3.0
    for k in range(12):
        for lag in (0, 1, 3, 5):
            for direct in (False, True):
                want = -7.0 if direct else _read(buf, k, lag)
                assert f(buf, k, lag, direct, -7.0) == want


def test_conditional_expression_without_a_block_is_left_alone():
    src = "def f(a, c):\n    t = a if c else abs(a)\n    return t\n"
    tree = ast.parse(src).body[0]
    assert ast.unparse(splice_blocks(tree, {})) == ast.unparse(ast.parse(src).body[0])
