"""Plant expressions: the safe parser, exact Jacobians and the generated numba source.

Reference values come from hand-written numpy formulas of four plants (pendulum, motor with
Coulomb friction, Torricelli tank, maglev), closed-form Jacobians and central finite
differences; precedence is checked against Python's own grammar via ``ast`` (no eval).
"""

from __future__ import annotations

import ast
import builtins
import contextlib
import math
import operator
import pickle

import numba
import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from tdeadrc.plants.expressions import (MAX_DEPTH, MAX_LENGTH, ExpressionError,
                                        PlantExpressions, parse_expression)

PEND_NAMES = ["theta", "omega", "u", "t", "g", "l", "m", "b"]

PENDULUM = dict(states=["theta", "omega"], params={"g": 9.81, "l": 0.8, "m": 1.3, "b": 0.2},
                f=["omega", "-g/l*sin(theta) - b/(m*l^2)*omega + u/(m*l^2)"], y="theta")
MOTOR = dict(states=["theta", "omega"],
             params={"J": 0.02, "b": 0.05, "Fc": 0.3, "k": 20.0, "K": 1.5},
             f=["omega", "(K*u - b*omega - Fc*tanh(k*omega))/J"], y="theta")
TANK = dict(states=["h"], params={"A": 0.5, "a": 0.01, "g": 9.81, "kp": 0.02},
            f=["(kp*max(u, 0) - a*sqrt(2*g*max(h, 0)))/A"], y="h")
MAGLEV = dict(states=["z", "v", "i"],
              params={"m": 0.05, "g": 9.81, "k": 1e-4, "R": 2.0, "L": 0.1},
              f=["v", "g - k/m*i^2/z^2", "(u - R*i)/L"], y="z")


def pendulum_ref(x, u, p):
    th, w = x
    g, l, m, b = p
    return np.array([w, -g / l * np.sin(th) - b / (m * l**2) * w + u / (m * l**2)])


def motor_ref(x, u, p):
    th, w = x
    J, b, Fc, k, K = p
    return np.array([w, (K * u - b * w - Fc * np.tanh(k * w)) / J])


def tank_ref(x, u, p):
    (h,) = x
    A, a, g, kp = p
    return np.array([(kp * max(u, 0.0) - a * np.sqrt(2 * g * max(h, 0.0))) / A])


def maglev_ref(x, u, p):
    z, v, i = x
    m, g, k, R, L = p
    return np.array([v, g - k / m * i**2 / z**2, (u - R * i) / L])


def pendulum_jac(x, u, p):
    th, w = x
    g, l, m, b = p
    A = np.array([[0.0, 1.0], [-g / l * np.cos(th), -b / (m * l**2)]])
    return A, np.array([0.0, 1 / (m * l**2)]), np.array([1.0, 0.0]), 0.0


def motor_jac(x, u, p):
    th, w = x
    J, b, Fc, k, K = p
    A = np.array([[0.0, 1.0], [0.0, (-b - Fc * k * (1 - np.tanh(k * w)**2)) / J]])
    return A, np.array([0.0, K / J]), np.array([1.0, 0.0]), 0.0


def tank_jac(x, u, p):      # valid for h > 0, u > 0
    (h,) = x
    A_, a, g, kp = p
    return (np.array([[-a * np.sqrt(2 * g) / (2 * A_ * np.sqrt(h))]]), np.array([kp / A_]),
            np.array([1.0]), 0.0)


def maglev_jac(x, u, p):
    z, v, i = x
    m, g, k, R, L = p
    A = np.array([[0.0, 1.0, 0.0],
                  [2 * k * i**2 / (m * z**3), 0.0, -2 * k * i / (m * z**2)],
                  [0.0, 0.0, -R / L]])
    return A, np.array([0.0, 0.0, 1 / L]), np.array([1.0, 0.0, 0.0]), 0.0


MODELS = {
    "pendulum": (PENDULUM, pendulum_ref, pendulum_jac, [0.7, -1.1], 0.4),
    "motor": (MOTOR, motor_ref, motor_jac, [0.2, 0.03], 0.8),
    "tank": (TANK, tank_ref, tank_jac, [0.37], 0.9),
    "maglev": (MAGLEV, maglev_ref, maglev_jac, [0.012, 0.05, 0.8], 3.0),
}
RNG_POINTS = 5


def points(x0, u0, seed):
    """A few operating points near (x0, u0), staying in each model's smooth region."""
    rng = np.random.default_rng(seed)
    x0 = np.asarray(x0, float)
    for _ in range(RNG_POINTS):
        yield (x0 * (1 + 0.3 * rng.uniform(-1, 1, x0.size)),
               u0 * (1 + 0.3 * rng.uniform(-1, 1)))


@pytest.fixture(scope="module", params=list(MODELS))
def model(request):
    spec, ref, jac, x0, u0 = MODELS[request.param]
    plant = PlantExpressions(**spec)
    return request.param, plant, ref, jac, x0, u0


@pytest.fixture(scope="module")
def compiled(model):
    """f compiled with numba for every model, all six functions for the maglev (numba
    compiles take ~0.2 s each; the plain-Python functions run the same source)."""
    name, plant, *_ = model
    funcs = plant.functions(jacobians=True)
    njit_names = ("f", "h", "dfdx", "dfdu", "dhdx", "dhdu") if name == "maglev" else ("f",)
    jit = numba.njit(error_model="numpy")                 # as the simulation kernel does
    return {k: jit(v) if k in njit_names else v for k, v in funcs.items()}


# ---------------------------------------------------------------------------------------
# The four plants: values, Jacobians, generated code
# ---------------------------------------------------------------------------------------

def test_generated_f_h_match_numpy(model, compiled):
    name, plant, ref, _, x0, u0 = model
    p = plant.param_values
    assert isinstance(compiled["f"], numba.core.registry.CPUDispatcher)
    out = np.empty(plant.order)
    for x, u in points(x0, u0, 1):
        compiled["f"](0.5, x, u, p, out)
        np.testing.assert_allclose(out, ref(x, u, p), rtol=1e-13, atol=1e-13)
        assert compiled["h"](0.5, x, u, p) == x[0]
        dx, y = plant.evaluate(0.5, x, u)             # sympy substitution, no printer
        np.testing.assert_allclose(dx, out, rtol=1e-12, atol=1e-12)
        assert y == pytest.approx(x[0])


def test_jacobians_match_closed_form(model, compiled):
    name, plant, ref, jac, x0, u0 = model
    p = plant.param_values
    n = plant.order
    A, B, C = np.empty((n, n)), np.empty(n), np.empty(n)
    for x, u in points(x0, u0, 2):
        compiled["dfdx"](0.0, x, u, p, A)
        compiled["dfdu"](0.0, x, u, p, B)
        compiled["dhdx"](0.0, x, u, p, C)
        D = compiled["dhdu"](0.0, x, u, p)
        A_ref, B_ref, C_ref, D_ref = jac(x, u, p)
        np.testing.assert_allclose(A, A_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(B, B_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(C, C_ref, rtol=1e-12, atol=1e-12)
        assert D == D_ref


def test_jacobians_match_finite_differences(model, compiled):
    name, plant, ref, _, x0, u0 = model
    p = plant.param_values
    n = plant.order
    f = compiled["f"]
    A, B = np.empty((n, n)), np.empty(n)
    fp, fm = np.empty(n), np.empty(n)
    for x, u in points(x0, u0, 3):
        compiled["dfdx"](0.0, x, u, p, A)
        compiled["dfdu"](0.0, x, u, p, B)
        for j in range(n):
            h = 1e-6 * max(abs(x[j]), 1e-3)
            e = np.zeros(n)
            e[j] = h
            f(0.0, x + e, u, p, fp)
            f(0.0, x - e, u, p, fm)
            np.testing.assert_allclose(A[:, j], (fp - fm) / (2 * h), rtol=1e-6,
                                       atol=1e-6 * np.abs(A).max())
        h = 1e-6 * max(abs(u), 1e-3)
        f(0.0, x, u + h, p, fp)
        f(0.0, x, u - h, p, fm)
        np.testing.assert_allclose(B, (fp - fm) / (2 * h), rtol=1e-6, atol=1e-9)


def test_sympy_jacobians_are_exact():
    plant = PlantExpressions(**PENDULUM)
    th, w = plant.state_symbols
    g, l, m, b = plant.param_symbols
    J = plant.jacobians()
    assert sp.simplify(J.A[1, 0] - (-g / l * sp.cos(th))) == 0
    assert sp.simplify(J.A[1, 1] + b / (m * l**2)) == 0
    assert J.A[0, :] == sp.Matrix([[0, 1]])
    assert sp.simplify(J.B[1, 0] - 1 / (m * l**2)) == 0
    assert J.C == sp.Matrix([[1, 0]]) and J.D == sp.Matrix([[0]])
    assert J.A.shape == (2, 2) and J.B.shape == (2, 1) and J.C.shape == (1, 2)
    maglev = PlantExpressions(**MAGLEV)
    z, v, i = maglev.state_symbols
    m_, g_, k, R, L = maglev.param_symbols
    assert sp.simplify(maglev.jacobians().A[1, 0] - 2 * k * i**2 / (m_ * z**3)) == 0


def test_output_with_feedthrough_and_prefix():
    plant = PlantExpressions(["x"], {"c": 2.0}, ["-x + u"], "c*x + 3*u + t")
    src = plant.python_source("plant_", jacobians=True)
    assert "def plant_f(t, x, u, p, out):" in src and "def plant_dhdu(t, x, u, p):" in src
    fn = plant.functions("plant_", jacobians=True)
    x = np.array([1.5])
    assert fn["h"](0.25, x, 2.0, plant.param_values) == pytest.approx(2 * 1.5 + 6 + 0.25)
    assert fn["dhdu"](0.0, x, 2.0, plant.param_values) == 3.0
    with pytest.raises(ValueError, match="not an identifier"):
        plant.python_source("bad prefix; import os")


def test_cse_gives_the_same_values():
    plant = PlantExpressions(**PENDULUM)
    plain = plant.functions(jacobians=True)
    hoisted = plant.functions(jacobians=True, cse=True)
    x, p = np.array([0.3, 0.9]), plant.param_values
    a, b = np.empty((2, 2)), np.empty((2, 2))
    plain["dfdx"](0.0, x, 0.1, p, a)
    hoisted["dfdx"](0.0, x, 0.1, p, b)
    np.testing.assert_array_equal(a, b)


def test_scalar_source_matches_reference():
    # the scalar form (unrolled RK4 of the closed loop) against the closed-form reference
    # of the pendulum and against sympy's own substitution
    plant = PlantExpressions(**PENDULUM)
    ns: dict = {"math": math}
    exec(compile(plant.scalar_source("q_"), "<scalar>", "exec"), ns)  # noqa: S102
    jit = numba.njit(error_model="numpy")
    fs, hs = jit(ns["q_fs"]), jit(ns["q_hs"])
    p = plant.param_values
    for x, u in points([0.7, -1.1], 0.4, 3):
        dx = fs(0.5, *x, u, *p)
        assert isinstance(dx, tuple) and len(dx) == plant.order
        np.testing.assert_allclose(dx, pendulum_ref(x, u, p), rtol=1e-13, atol=1e-13)
        ref_dx, ref_y = plant.evaluate(0.5, x, u)
        np.testing.assert_allclose(dx, ref_dx, rtol=1e-12, atol=1e-12)
        assert hs(0.5, *x, u, *p) == pytest.approx(ref_y)


# ---------------------------------------------------------------------------------------
# Non-smooth functions and conditionals in generated code (numba and plain Python)
# ---------------------------------------------------------------------------------------

NONSMOOTH = PlantExpressions(
    ["x", "v"], {"c": 0.5},
    ["sign(v) + abs(x) + clip(x, -1, 1) + where(v > 0, v^2, -c*v) + min(x, v, c) + max(x, v)",
     "atan2(v, x) + hypot(x, v) + log10(c + x^2) + pow(c, v) + exp(-x) * cosh(v) + pi"],
    "where(x >= v, x, where(x == 0, 7, v))")


def nonsmooth_ref(x, v, c):
    return np.array([
        np.sign(v) + abs(x) + np.clip(x, -1, 1) + (v**2 if v > 0 else -c * v)
        + min(x, v, c) + max(x, v),
        math.atan2(v, x) + math.hypot(x, v) + math.log10(c + x**2) + c**v
        + math.exp(-x) * math.cosh(v) + math.pi])


@pytest.mark.parametrize("jit", [False, True])
def test_nonsmooth_functions(jit):
    fn = NONSMOOTH.functions(njit=jit)
    p = NONSMOOTH.param_values
    out = np.empty(2)
    for x, v in [(0.3, -0.2), (-2.0, 1.5), (0.0, 0.0), (1.2, 0.0), (0.0, -3.0)]:
        fn["f"](0.0, np.array([x, v]), 0.0, p, out)
        np.testing.assert_allclose(out, nonsmooth_ref(x, v, 0.5), rtol=1e-14)
        y = fn["h"](0.0, np.array([x, v]), 0.0, p)
        assert y == (x if x >= v else (7 if x == 0 else v))


def test_nonsmooth_derivatives_are_almost_everywhere():
    plant = PlantExpressions(["x"], {}, ["abs(x) + max(x, 1) + sign(x)*x"], "clip(x, -1, 1)")
    J = plant.jacobians()
    assert J.A[0, 0].has(sp.DiracDelta)               # sympy keeps the exact derivative
    fn = plant.functions(jacobians=True, njit=True)      # Heaviside and sign under numba
    A, C = np.empty((1, 1)), np.empty(1)
    for x, dfdx, dhdx in [(-2.0, -1 + 0 - 1, 0.0), (0.5, 1 + 0 + 1, 1.0),
                          (3.0, 1 + 1 + 1, 0.0), (1.0, 1 + 0.5 + 1, 0.5)]:
        fn["dfdx"](0.0, np.array([x]), 0.0, np.zeros(0), A)
        fn["dhdx"](0.0, np.array([x]), 0.0, np.zeros(0), C)
        assert A[0, 0] == dfdx and C[0] == dhdx


def test_fractional_powers_stay_real():
    plant = PlantExpressions(["x"], {"c": 1.5}, ["x^c + x^(1/3) + x^0.5 + x^-2"], "x")
    src = plant.python_source()
    assert "math.pow(x[0], p[0])" in src and "math.pow(x[0], (1/3))" in src
    assert "math.pow(x[0], 0.5)" in src and "x[0]**(-2)" in src
    py = plant.functions()
    out = np.empty(1)
    py["f"](0.0, np.array([8.0]), 0.0, plant.param_values, out)
    assert out[0] == pytest.approx(8**1.5 + 2 + 8**0.5 + 1 / 64)
    with pytest.raises(ValueError):                    # never a complex number
        py["f"](0.0, np.array([-8.0]), 0.0, plant.param_values, out)


def test_derivatives_that_are_not_real_are_refused():
    with pytest.raises(ExpressionError, match="positive"):
        p("pow(-1, x)")
    with pytest.raises(ExpressionError, match="positive"):
        p("0^x")
    assert p("2^x") == 2**X
    plant = PlantExpressions(["x"], {}, ["where(x > 1, -1.5, x)^x"], "x")
    with pytest.raises(ExpressionError, match=r"^plant.f\[0\] = .*derivative \(A\[0, 0\]\)"):
        plant.jacobians()


def test_generated_source_uses_only_whitelisted_constructs():
    allowed_names = {"t", "x", "u", "p", "out", "math", "min", "max", "abs", "float"}
    allowed_nodes = (ast.Module, ast.Import, ast.alias, ast.FunctionDef, ast.arguments,
                     ast.arg, ast.Assign, ast.Return, ast.Subscript, ast.Tuple, ast.Name,
                     ast.Load, ast.Store, ast.Constant, ast.BinOp, ast.UnaryOp, ast.Call,
                     ast.Attribute, ast.IfExp, ast.Compare, ast.BoolOp, ast.operator,
                     ast.unaryop, ast.cmpop, ast.boolop)
    for plant in [PlantExpressions(**spec) for spec, *_ in MODELS.values()] + [NONSMOOTH]:
        for cse in (False, True):
            tree = ast.parse(plant.python_source(jacobians=True, cse=cse))
            for node in ast.walk(tree):
                assert isinstance(node, allowed_nodes), ast.dump(node)
                if isinstance(node, ast.Name):
                    assert node.id in allowed_names or node.id.startswith("_c"), node.id
                if isinstance(node, ast.Attribute):
                    assert isinstance(node.value, ast.Name) and node.value.id == "math"
                if isinstance(node, ast.Constant):
                    assert type(node.value) in (int, float, bool)
                if isinstance(node, ast.Import):
                    assert [a.name for a in node.names] == ["math"]
            # state and parameter names never appear in the code, only x[i] and p[j]
            names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
            assert not names & (set(plant.states) | set(plant.params)) - allowed_names


# ---------------------------------------------------------------------------------------
# Grammar
# ---------------------------------------------------------------------------------------

X = sp.Symbol("x", real=True)
Y = sp.Symbol("y", real=True)


def p(text):
    return parse_expression(text, ["x", "y", "u", "t"], "k")


@pytest.mark.parametrize("text, expected", [
    ("-x^2", -(X**2)), ("-x**2", -(X**2)), ("2^3^2", sp.Integer(512)), ("x^-2", X**-2),
    ("x^-y^2", X**(-(Y**2))), ("-2^2", sp.Integer(-4)), ("1/2/4", sp.Rational(1, 8)),
    ("8/2*4", sp.Integer(16)), ("2 - 3 - 4", sp.Integer(-5)), ("2*-3", sp.Integer(-6)),
    ("2 - -3", sp.Integer(5)), ("--x", X), ("+x", X), ("x*y^2", X * Y**2),
    ("(x + y)^2", (X + Y)**2), ("2^-1", sp.Rational(1, 2)), ("x/y/2", X / Y / 2),
    ("1e3", sp.Float(1000.0)), ("2.5E-3", sp.Float(0.0025)), (".5", sp.Float(0.5)),
    ("5.", sp.Float(5.0)), ("1E+2", sp.Float(100.0)), ("12345678901234567890",
                                                       sp.Float(12345678901234567890.0)),
    ("pi", sp.pi), ("2*pi*x", 2 * sp.pi * X), ("where(x > 0, x, -x)",
                                                 sp.Piecewise((X, X > 0), (-X, True))),
    ("where(x != y, 1, 0)", sp.Piecewise((1, sp.Ne(X, Y)), (0, True))),
    ("clip(x, -1, 1)", sp.Min(sp.Max(X, -1), 1)), ("min(x, y, 3)", sp.Min(X, Y, 3)),
    ("pow(x, 3)", X**3), ("log10(x)", sp.log(X) / sp.log(10)), ("hypot(x, y)",
                                                               sp.sqrt(X**2 + Y**2)),
    ("abs(x) + sign(y)", sp.Abs(X) + sp.sign(Y)), (" x\t+\n1 ", X + 1),
    ("exp(1)", sp.E), ("atan2(y, x)", sp.atan2(Y, X)),
])
def test_grammar(text, expected):
    assert p(text) == expected


def _ast_value(node, scale=None):
    """Float value of a Python expression tree of numbers and arithmetic (no eval).

    ``scale``, a list, collects the largest magnitude met on the way (for tolerances).
    """
    ops = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
           ast.Div: operator.truediv, ast.Pow: math.pow}
    if isinstance(node, ast.Expression):
        v = _ast_value(node.body, scale)
    elif isinstance(node, ast.Constant):
        v = float(node.value)
    elif isinstance(node, ast.UnaryOp):
        v = _ast_value(node.operand, scale)
        v = -v if isinstance(node.op, ast.USub) else v
    else:
        v = ops[type(node.op)](_ast_value(node.left, scale), _ast_value(node.right, scale))
    if scale is not None:
        scale.append(abs(v))
    return v


def test_precedence_agrees_with_python_on_samples():
    for text in ["-2**2", "2**-1**2", "2**3**2", "-3*-2**-1", "8/2/2*3", "1-2-3*4/5**2",
                 "-+-2**2**0.5", "7-+-3**2*2"]:
        assert float(p(text.replace("**", "^"))) == pytest.approx(
            _ast_value(ast.parse(text, mode="eval")), rel=1e-12)


# ---------------------------------------------------------------------------------------
# Refusals: hostile or broken input
# ---------------------------------------------------------------------------------------

HOSTILE = [
    # (expression, offending token or None, column)
    ("__import__('os').system('ls')", "__import__", 1),
    ("x.__class__", ".", 2),
    ("().__class__", ")", 2),
    ("lambda: 0", ":", 7),
    ("'abc'", "'", 1),
    ('"abc"', '"', 1),
    ("[1]", "[", 1),
    ("{1: 2}", "{", 1),
    ("1 if 1 else 2", "if", 3),
    ("u;1", ";", 2),
    ("exec", "exec", 1),
    ("eval(u)", "eval", 1),
    ("getattr(u, 'real')", "getattr", 1),
    ("u.real", ".", 2),
    ("__builtins__", "__builtins__", 1),
    ("_", "_", 1),
    ("x[0]", "[", 2),
    ("x @ y", "@", 3),
    ("x = 1", "=", 3),
    ("x := 1", ":", 3),
    ("x and y", "and", 3),
    ("not x", "not", 1),
    ("x % 2", "%", 3),
    ("x // 2", "/", 4),
    ("`x`", "`", 1),
    ("\\x", "\\", 1),
    ("θ + 1", "θ", 1),
    ("x + ω", "ω", 5),
    ("１ + x", "１", 1),
    ("x\x00", "\x00", 2),
    ("sin()", "sin", 1),
    ("atan2(u)", "atan2", 1),
    ("max(u)", "max", 1),
    ("sin(u, u)", "sin", 1),
    ("where(u, 1)", "where", 1),
    ("where(u, 1, 2)", "where", 1),
    ("where(u < 1 < 2, 1, 2)", "<", 13),
    ("sin(u < 1)", "<", 7),
    ("u < 1", "<", 3),
    ("u <", "<", 3),
    ("u +", None, 4),
    ("", None, None),
    ("   ", None, None),
    ("(u", None, 3),
    ("u)", ")", 2),
    ("3 4", "4", 3),
    ("2u", "2u", 1),
    ("1.2.3", "1.2.3", 1),
    ("1e", "1e", 1),
    ("sin", "sin", 1),
    ("u(2)", "u", 1),
    ("pi(2)", "pi", 1),
    ("foo(u)", "foo", 1),
    ("x,y", ",", 2),
    ("1/0", "/", 2),
    ("u/(u - u)", "/", 2),
    ("log(0)", "log", 1),
    ("sqrt(-1)", "sqrt", 1),
    ("asin(2)", "asin", 1),
    ("exp(1000)", "exp", 1),
    ("tan(pi/2)", "tan", 1),
    ("(-8)^(1/3)", "^", 5),
    ("0^-1", "^", 2),
    ("10^400", "^", 3),
    ("2^2^2^2^2^2^2", "^", 6),
    ("(2*u)^(10^15)", "^", 6),
    ("(9007199254740991*u)^1000", "^", 21),
    ("1e400", "1e400", 1),
    ("1e200*1e200*u", "*", 12),
    ("clip(u, 1, -1)", "clip", 1),
    ("(" * (MAX_DEPTH + 1) + "u" + ")" * (MAX_DEPTH + 1), "(", MAX_DEPTH + 1),
    ("(" * 4000 + "u" + ")" * 4000, "(", MAX_DEPTH + 1),
    ("sin(" * (MAX_DEPTH + 1) + "u" + ")" * (MAX_DEPTH + 1), "(", 4 * MAX_DEPTH + 4),
    ("u" + "^u" * (MAX_DEPTH + 1), "^", 2 * MAX_DEPTH + 2),
    ("u" * (MAX_LENGTH + 1), None, MAX_LENGTH + 1),
    ("u+" * 500_000 + "u", None, MAX_LENGTH + 1),
    ("x" * 10**6, None, MAX_LENGTH + 1),
]


@contextlib.contextmanager
def refusing_eval():
    """Make every road to eval/exec/sympify-of-text fail loudly inside the block."""
    import sympy.parsing.sympy_parser as sympy_parser

    def refuse(*args, **kwargs):
        raise AssertionError("eval/exec/parse_expr reached")
    saved = (builtins.eval, builtins.exec, sympy_parser.parse_expr, sympy_parser.eval_expr)
    builtins.eval = builtins.exec = sympy_parser.parse_expr = sympy_parser.eval_expr = refuse
    try:
        yield
    finally:
        builtins.eval, builtins.exec, sympy_parser.parse_expr, sympy_parser.eval_expr = saved


def test_refusing_eval_works():
    with refusing_eval(), pytest.raises(AssertionError, match="reached"):
        sp.sympify("1 + 1")


@pytest.mark.parametrize("text, token, column", HOSTILE,
                         ids=[repr(h[0][:30]) for h in HOSTILE])
def test_hostile_input_is_refused(text, token, column):
    with refusing_eval(), pytest.raises(ExpressionError) as info:
        parse_expression(text, ["x", "y", "u", "t"], "plant.f[1]")
    err = info.value
    msg = str(err)
    assert "\n" not in msg and len(msg) < 400
    assert msg.startswith('plant.f[1] = "')
    shown = text if len(text) <= 80 else text[:77] + "..."
    if shown.isprintable() and '"' not in shown and "\\" not in shown:
        assert msg.startswith(f'plant.f[1] = "{shown}": ')
    if len(text) > 80:
        assert '..."' in msg
    assert err.key == "plant.f[1]" and err.expression == text
    assert err.column == column
    assert err.token == token
    if token is None:
        assert column is None or msg.endswith(f" at column {column}") \
            or f" at column {column} (" in msg
    else:
        assert (f"{token!r} at column {column}" in msg
                or f"at {token!r}, column {column}" in msg
                or (f"{token!r}" in msg and f" at column {column}" in msg))


def test_messages_escape_quotes_and_control_characters():
    for text, shown in [('x\x00', '"x\\x00"'), ('"u"', '"\\"u\\""'),
                        ("u\n+ foo", '"u\\n+ foo"'), ("\\u", '"\\\\u"')]:
        with pytest.raises(ExpressionError) as info:
            p(text)
        assert str(info.value).startswith(f"k = {shown}: "), str(info.value)
        assert "\n" not in str(info.value)


def test_example_message():
    with pytest.raises(ExpressionError) as info:
        PlantExpressions(["theta", "omega"], {"g": 9.81, "l": 1.0, "m": 1.0, "b": 0.1},
                         ["omega", "omega + foo"], "theta")
    assert str(info.value) == ('plant.f[1] = "omega + foo": unknown name \'foo\' at column 9 '
                               '(allowed: theta, omega, u, t, g, l, m, b, pi)')


def test_limits_are_inclusive():
    assert p("(" * MAX_DEPTH + "u" + ")" * MAX_DEPTH) == sp.Symbol("u", real=True)
    assert p("u+" * ((MAX_LENGTH - 1) // 2) + "u") == (MAX_LENGTH + 1) // 2 * sp.Symbol(
        "u", real=True)
    deep = PlantExpressions(["x"], {}, ["sin(" * 20 + "x*u" + ")" * 20], "x")
    assert deep.functions(jacobians=True)["dfdu"] is not None   # no RecursionError


def test_error_pickles():
    with pytest.raises(ExpressionError) as info:
        p("u + foo")
    again = pickle.loads(pickle.dumps(info.value))
    assert str(again) == str(info.value) and again.column == 5 and again.token == "foo"


def test_allowed_names_are_checked():
    for bad in (["sin"], ["pi"], ["x y"], ["_x"], ["x", "x"], ["lambda"], [3]):
        with pytest.raises(ExpressionError, match="^k: "):
            parse_expression("1", bad, "k")
    with pytest.raises(ExpressionError, match="expected an expression string, got int"):
        parse_expression(3, ["x"], "k")


@pytest.mark.parametrize("kwargs, message", [
    (dict(states=[]), "plant.states: at least one state is needed"),
    (dict(states="x"), "plant.states: expected a list of state names, got str"),
    (dict(states=["x", "x"]), "plant.states[1]: duplicate state name 'x'"),
    (dict(states=["u"]), "plant.states[0]: 'u' is reserved (the input)"),
    (dict(states=["t"]), "plant.states[0]: 't' is reserved (time)"),
    (dict(states=["sin"]), "plant.states[0]: 'sin' is reserved (a function)"),
    (dict(states=["pi"]), "plant.states[0]: 'pi' is reserved (a constant)"),
    (dict(states=["lambda"]), "plant.states[0]: 'lambda' is reserved (a Python keyword)"),
    (dict(states=["2x"]), "plant.states[0]: '2x' is not a name"),
    (dict(states=["__x"]), "plant.states[0]: '__x' is not a name"),
    (dict(states=["θ"]), "plant.states[0]: 'θ' is not a name"),
    (dict(states=[""]), "plant.states[0]: '' is not a name"),
    (dict(states=[1]), "plant.states[0]: names must be strings, got int"),
    (dict(params={"x": 1.0}), "plant.params.x: 'x' is both a state and a parameter"),
    (dict(params={"u": 1.0}), "plant.params: 'u' is reserved (the input)"),
    (dict(params={"g": "9.81"}), "plant.params.g: expected a number, got str"),
    (dict(params={"g": True}), "plant.params.g: expected a number, got bool"),
    (dict(params={"g": math.inf}), "plant.params.g: value inf is not finite"),
    (dict(params=[1.0]), "plant.params: expected a table of parameter values, got list"),
    (dict(f=["v"]), "plant.f: expected 2 expressions (one per state: x, v), got 1"),
    (dict(f=["v", "u", "x"]), "plant.f: expected 2 expressions (one per state: x, v), got 3"),
    (dict(f="v"), "plant.f: expected a list of expressions, got str"),
    (dict(f=["v", 1.0]), "plant.f[1]: expected an expression string, got float"),
    (dict(f=["v", "-x + zz"]), 'plant.f[1] = "-x + zz": unknown name \'zz\' at column 6'),
    (dict(y="x +"), 'plant.y = "x +": unexpected end of expression at column 4'),
    (dict(y="u < x"), 'plant.y = "u < x": comparison \'<\' is allowed only'),
])
def test_plant_validation(kwargs, message):
    spec = dict(states=["x", "v"], params={"k": 2.0}, f=["v", "-k*x + u"], y="x")
    if "states" in kwargs and "f" not in kwargs and isinstance(kwargs["states"], list) \
            and len(kwargs["states"]) == 1:
        spec["f"] = ["u"]
    spec.update(kwargs)
    with pytest.raises(ExpressionError) as info:
        PlantExpressions(**spec)
    msg = str(info.value)
    assert msg.startswith(message), msg
    assert "\n" not in msg


# ---------------------------------------------------------------------------------------
# Property tests
# ---------------------------------------------------------------------------------------

FUZZ = settings(max_examples=100, deadline=None)
TOKENS = ["x", "y", "u", "t", "pi", "e", "foo", "0", "1", "2", "0.5", "1e3", "1e308", "-",
          "+", "*", "/", "^", "**", "(", ")", ",", "<", ">=", "==", "!=", "sin", "log",
          "sqrt", "asin", "atan2", "min", "max", "clip", "where", "sign", "abs", "pow",
          "hypot", "exp", "tan", "9007199254740991", ".", "_", "__class__", "'", "[", "]"]


def _parse_or_refuse(text):
    try:
        with refusing_eval():
            expr = p(text)
    except ExpressionError as err:
        assert "\n" not in str(err) and str(err).startswith("k")
        return None
    assert isinstance(expr, sp.Expr)
    return expr


@FUZZ
@given(st.text(max_size=80))
def test_fuzz_any_text(text):
    _parse_or_refuse(text)


@FUZZ
@given(st.lists(st.sampled_from(TOKENS), max_size=25).map(" ".join))
def test_fuzz_token_soup(text):
    expr = _parse_or_refuse(text)
    if expr is not None:       # whatever parses also prints to valid code
        plant = PlantExpressions(["x", "y"], {}, [text, "x"], "y")
        try:
            source = plant.python_source(jacobians=True)
        except ExpressionError as err:   # e.g. the derivative of 0^x
            assert "derivative" in str(err)
            return
        ast.parse(source)


_INT = st.integers(1, 9).map(str)


@st.composite
def arithmetic(draw, depth=0):
    """Flat arithmetic over small integers with signs and all binary operators."""
    def operand():
        signs = draw(st.lists(st.sampled_from(["-", "+"]), max_size=2))
        return "".join(signs) + draw(_INT)
    parts = [operand()]
    for _ in range(draw(st.integers(0, 5))):
        parts += [draw(st.sampled_from(["+", "-", "*", "/", "**"])), operand()]
    return " ".join(parts)


@settings(max_examples=60, deadline=None)
@given(arithmetic())
def test_precedence_agrees_with_python(text):
    scale = []
    try:
        ref = _ast_value(ast.parse(text, mode="eval"), scale)
    except (OverflowError, ValueError, ZeroDivisionError):
        return
    if not math.isfinite(ref) or abs(ref) > 1e300:
        return
    try:
        ours = float(p(text.replace("**", "^")))
    except ExpressionError as err:          # refused only for out-of-range numbers
        assert any(s in str(err) for s in ("too large", "not finite", "double-precision"))
        return
    assert ours == pytest.approx(ref, rel=1e-9, abs=1e-12 * max(scale))


_LEAVES = st.sampled_from([("x", lambda x, y: x), ("y", lambda x, y: y),
                           ("2", lambda x, y: 2.0), ("0.5", lambda x, y: 0.5),
                           ("-1.5", lambda x, y: -1.5), ("-3", lambda x, y: -3.0)])


def _unary(name, fn):
    return lambda c: (f"{name}({c[0]})", lambda x, y, g=c[1]: fn(g(x, y)))


def _binary(fmt, fn):
    return lambda c: (fmt.format(c[0][0], c[1][0]),
                      lambda x, y, a=c[0][1], b=c[1][1]: fn(a(x, y), b(x, y)))


def _extend(children):
    pair = st.tuples(children, children)
    return st.one_of(
        children.map(_unary("sin", math.sin)), children.map(_unary("tanh", math.tanh)),
        children.map(_unary("atan", math.atan)), children.map(_unary("abs", abs)),
        children.map(lambda c: (f"-({c[0]})", lambda x, y, g=c[1]: -g(x, y))),
        pair.map(_binary("({}) + ({})", operator.add)),
        pair.map(_binary("({}) - ({})", operator.sub)),
        pair.map(_binary("({}) * ({})", operator.mul)),
        pair.map(_binary("({}) / (1 + ({})^2)", lambda a, b: a / (1 + b * b))),
        pair.map(_binary("max({}, {})", max)), pair.map(_binary("min({}, {})", min)),
        pair.map(_binary("where({0} > {1}, {0}, -({1}))", lambda a, b: a if a > b else -b)),
        children.map(lambda c: (f"({c[0]})^2", lambda x, y, g=c[1]: g(x, y) ** 2)),
    )


@settings(max_examples=60, deadline=None)
@given(st.recursive(_LEAVES, _extend, max_leaves=12),
       st.floats(-3, 3), st.floats(-3, 3))
def test_generated_code_matches_direct_evaluation(tree, xv, yv):
    text, ref = tree
    plant = PlantExpressions(["x", "y"], {}, [text, "y"], "x")
    out = np.empty(2)
    plant.functions()["f"](0.0, np.array([xv, yv]), 0.0, np.zeros(0), out)
    assert out[0] == pytest.approx(ref(xv, yv), rel=1e-9, abs=1e-9)


# ---------------------------------------------------------------------------------------
# Evaluation order: what is fixed during a step (parameters, the held input) comes first
# ---------------------------------------------------------------------------------------

def _chain(node, ops):
    """Operands of a left-nested chain of ``ops`` (``a*b/c`` -> [a, b, c])."""
    if isinstance(node, ast.BinOp) and isinstance(node.op, ops):
        return _chain(node.left, ops) + [node.right]
    return [node]


def _mentions(node, *arrays: str, names: tuple[str, ...] = ()) -> bool:
    return any((isinstance(n, ast.Subscript) and isinstance(n.value, ast.Name)
                and n.value.id in arrays) or (isinstance(n, ast.Name) and n.id in names)
               for n in ast.walk(node))


def _varies(node) -> bool:
    # a state x[i] or the time t appears in the sub-tree
    return _mentions(node, "x", names=("t",))


def _fixed(node) -> bool:
    # a parameter or the input, and nothing that varies during a step
    return _mentions(node, "p", names=("u",)) and not _varies(node)


ORDER_CASES = [PlantExpressions(**spec) for spec, *_ in MODELS.values()] + [
    NONSMOOTH,
    PlantExpressions(["x", "v"], {"a": 1.5, "k": 2.0},
                     ["v*a - x/k*(x + a) + 3*u*x - a^2/x - a/(x*v) + a/sqrt(x^2 + 1)",
                      "-x - 2*v*u/a + where(x > a, a*x, -x/a) + exp(-a*x)*u*3/k + t*a"],
                     "x*a/k"),
]


@pytest.mark.parametrize("plant", ORDER_CASES, ids=lambda p: ",".join(p.f_text)[:30])
def test_fixed_factors_and_terms_come_first(plant):
    # In every product and every sum of the generated code, no operand free of the state
    # and of t follows one that depends on them: left-to-right evaluation then completes
    # the parameter/input part before the state arrives, and the compiler can share it
    # between the RK4 stages.
    tree = ast.parse(plant.python_source(jacobians=True))
    chains = 0
    for node in ast.walk(tree):
        for ops in ((ast.Mult, ast.Div), (ast.Add, ast.Sub)):
            if isinstance(node, ast.BinOp) and isinstance(node.op, ops):
                operands = _chain(node, ops)
                # numeric constants may stand anywhere (sympy's own order)
                flags = [_varies(o) for o in operands if _varies(o) or _fixed(o)]
                chains += any(flags) and not all(flags)
                assert flags == sorted(flags), ast.unparse(node)
    assert chains > 0


def test_pendulum_divisions_leave_the_state_chain():
    # -g/l*sin(theta) - b/(m*l^2)*omega + u/(m*l^2): every division is by and of parameters
    # (and u) alone, so none of them waits for the state
    plant = PlantExpressions(**PENDULUM)
    line = plant.python_source().splitlines()[7]
    assert line == "    out[1] = u/(p[1]**2*p[2]) - p[3]/(p[1]**2*p[2])*x[1] - p[0]/p[1]*math.sin(x[0])"
    divisions = [n for n in ast.walk(ast.parse(line.strip()))
                 if isinstance(n, ast.BinOp) and isinstance(n.op, ast.Div)]
    assert len(divisions) == 3 and not any(_varies(d) for d in divisions)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from(["a", "b", "x", "y", "u", "t", "2", "0.5"]), min_size=2,
                max_size=6),
       st.lists(st.sampled_from(["*", "/", "+", "-"]), min_size=5, max_size=5),
       st.sampled_from(["", "sin", "exp"]))
def test_reordered_source_keeps_the_value(names, ops, fn):
    # a random formula of fixed and varying names: the printed (reordered) code and an
    # independent evaluation of the formula as written agree to rounding
    text = names[0]
    for op, name in zip(ops, names[1:]):
        text = f"{text} {op} {name}"
    if fn:
        text = f"{fn}({text}) * a - {text}"
    plant = PlantExpressions(["x", "y"], {"a": 1.7, "b": -0.3}, [text, "x"], "y")
    fn_f = plant.functions()["f"]
    env = {"a": 1.7, "b": -0.3, "x": 0.8, "y": -1.3, "u": 0.45, "t": 0.9,
           "sin": math.sin, "exp": math.exp}
    out = np.empty(2)
    fn_f(0.9, np.array([0.8, -1.3]), 0.45, plant.param_values, out)
    # the test's own formula, evaluated by Python in the order it is written
    want = eval(compile(text, "<formula>", "eval"), {"__builtins__": {}}, env)  # noqa: S307
    assert out[0] == pytest.approx(want, rel=1e-12, abs=1e-12)
