"""Nonlinear plants written as text expressions: a safe parser, exact Jacobians, numba source.

A scenario file may describe a plant as

.. code-block:: toml

    [plant]
    states = ["theta", "omega"]
    params = { g = 9.81, l = 1.0, m = 1.0, b = 0.1 }
    f = ["omega", "-g/l*sin(theta) - b/(m*l^2)*omega + u/(m*l^2)"]
    y = "theta"

meaning ``dx/dt = f(t, x, u, p)`` and ``y = h(t, x, u, p)``.  This module turns such text into

* validated sympy expressions (:func:`parse_expression`, :class:`PlantExpressions`),
* exact Jacobians ``A = df/dx``, ``B = df/du``, ``C = dh/dx``, ``D = dh/du``
  (:meth:`PlantExpressions.jacobians`),
* Python source text of functions that use only scalar arithmetic and the ``math`` module,
  so that ``numba.njit`` compiles them (:meth:`PlantExpressions.python_source`).

The module is long because the grammar, the parser that enforces it, the code printer and
the checks between them must agree token for token; splitting them would spread one
safety argument over several files.

Safety
------
User text never reaches ``eval``/``exec``, nor ``sympy.sympify``/``parse_expr`` (both call
``eval``).  A hand-written tokenizer and recursive-descent parser accept only the grammar
below and build sympy objects directly; anything else raises :class:`ExpressionError`, a
one-line message naming the key, the expression (cut to 80 characters) and the offending
token with its 1-based column.  The generated source is printed from the sympy tree, so it
contains only numbers, ``x[i]``, ``p[j]``, ``u``, ``t``, ``math.*`` calls, ``min``/``max``/
``abs``/``float`` and operators; no user text appears in the code (the validated state and
parameter names appear only in a header comment).

Grammar
-------
::

    expression := sum
    sum        := product { ("+" | "-") product }
    product    := unary { ("*" | "/") unary }
    unary      := { "+" | "-" } power
    power      := primary [ ("^" | "**") unary ]
    primary    := number | name | "(" sum ")" | function "(" sum { "," sum } ")"
                | "where" "(" condition "," sum "," sum ")"
    condition  := sum ("<" | "<=" | ">" | ">=" | "==" | "!=") sum

* Numbers: ``2``, ``0.5``, ``.5``, ``5.``, ``1e-3``, ``2.5E+4`` (ASCII digits only).  Integer
  literals of up to 15 digits stay exact integers; others become double-precision floats.
  A literal that overflows the double range is refused.
* Power binds tighter than a unary minus on its left and is right-associative:
  ``-x^2 = -(x^2)``, ``2^3^2 = 2^9``; its exponent may carry a sign: ``x^-2``.  ``**`` is a
  synonym of ``^``.  ``*`` and ``/`` are left-associative: ``a/b/c = (a/b)/c``.
* Names: the declared names only (for a plant: the states, ``u``, ``t`` and the parameters),
  plus the constant ``pi``.  There is no constant ``e``: write ``exp(1)``; ``e`` is free to
  be a parameter name.  Names are ASCII: a letter, then letters, digits or underscores.
* Functions: ``sin cos tan asin acos atan sinh cosh tanh exp log log10 sqrt abs sign``
  (one argument), ``atan2(y, x)``, ``hypot(a, b)``, ``pow(a, b)``, ``min``/``max`` (two or
  more), ``clip(x, lo, hi) = min(max(x, lo), hi)`` and ``where(condition, a, b)``
  (``a`` where the comparison holds, else ``b``).  ``log`` is the natural logarithm.
  Comparisons are allowed only as the condition of ``where`` and cannot be chained.
* Limits: 10,000 characters, nesting (parentheses, calls, powers) 100 levels deep.
* Constant sub-expressions are checked while parsing: ``1/0``, ``log(0)``, ``sqrt(-1)``,
  ``asin(2)``, ``exp(1000)``, ``10^400`` and the like are refused, as is anything sympy
  reduces to a complex, infinite or undefined value (``(-x^2)^0.5``), and a constant base
  that is not positive raised to a variable power (``(-1)^x``, ``0^x``).  Expressions that
  are merely undefined for some inputs (``sqrt(-x^2 - 1)``) are accepted: the generated
  code then gives NaN under numba (a ``ValueError`` in plain Python), as ``math`` does.

Generated code
--------------
``python_source()`` returns functions over float arrays ``x`` (states in declared order)
and ``p`` (parameters in declared order)::

    def f(t, x, u, p, out):     # out[i] = dx_i/dt
    def h(t, x, u, p):          # returns y
    def dfdx(t, x, u, p, out):  # out[i, j] = df_i/dx_j        (with jacobians=True)
    def dfdu(t, x, u, p, out):  # out[i] = df_i/du
    def dhdx(t, x, u, p, out):  # out[j] = dh/dx_j
    def dhdu(t, x, u, p):       # returns dh/du

:meth:`PlantExpressions.functions` runs that source (it is printed from the parsed tree, never
copied from user text) and, on request, compiles it with ``numba.njit(error_model="numpy")``
like the simulation kernel.  ``sign(v)`` prints as ``(0.0 if v == 0 else math.copysign(1.0, v))``, a power with an
exponent other than an integer or +-1/2 as ``math.pow`` (real-valued), ``where`` as nested
conditional expressions, ``min``/``max`` as the builtins, ``clip`` as ``min(max(...))``.  The
Jacobians of non-smooth functions are almost-everywhere derivatives: ``d|x|/dx = sign(x)``,
``d max(a, b)/da = Heaviside(a - b)`` (printed with value 1/2 at the tie), and the Dirac
deltas of ``d sign(x)/dx`` print as ``0.0``; the sympy matrices of :meth:`jacobians` keep them.
"""

from __future__ import annotations

import keyword
import math
import re
from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Mapping, Sequence

import numpy as np
import sympy as sp
from sympy.printing.precedence import PRECEDENCE, precedence
from sympy.printing.pycode import PythonCodePrinter

from ..errors import InputError

__all__ = ["ExpressionError", "Jacobians", "PlantExpressions", "parse_expression",
           "FUNCTIONS", "CONSTANTS", "RESERVED_NAMES", "MAX_LENGTH", "MAX_DEPTH"]

MAX_LENGTH = 10_000
"""Longest accepted expression, in characters."""
MAX_DEPTH = 100
"""Deepest accepted nesting of parentheses, function calls and powers."""
_MAX_BITS = 1 << 16       # largest exact rational sympy may build while folding a power
_SHOWN = 80               # expression characters quoted in an error message


# --------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------

class ExpressionError(InputError):
    """An expression or a plant declaration was refused.

    The message is one line: ``key = "expression": reason at column N (hint)``, with the
    offending token quoted in the reason, or as ``at '/', column N`` when the reason does not
    name it.  The parts are also attributes: ``key``, ``expression``, ``reason``,
    ``column`` (1-based, or None) and ``token`` (the offending text, or None).
    """

    key: str = ""
    expression: str | None = None
    reason: str = ""
    column: int | None = None
    token: str | None = None


def _quote(text: str) -> str:
    """``text`` in double quotes on one line, cut to ``_SHOWN`` characters."""
    if len(text) > _SHOWN:
        text = text[:_SHOWN - 3] + "..."
    out = []
    for c in text:
        if c in '"\\':
            out.append("\\" + c)
        elif c.isprintable():
            out.append(c)
        elif c in "\n\t\r":
            out.append({"\n": "\\n", "\t": "\\t", "\r": "\\r"}[c])
        else:
            o = ord(c)
            out.append(f"\\x{o:02x}" if o < 0x100 else
                       f"\\u{o:04x}" if o < 0x10000 else f"\\U{o:08x}")
    return '"' + "".join(out) + '"'


def _show_token(token: str) -> str:
    return repr(token if len(token) <= 40 else token[:37] + "...")


def _error(key: str, reason: str, expression: str | None = None, column: int | None = None,
           hint: str = "", token: str | None = None) -> ExpressionError:
    msg = key
    if expression is not None:
        msg += " = " + _quote(expression)
    msg += ": " + reason
    if column is not None:
        msg += f" at column {column}"
    if hint:
        msg += f" ({hint})"
    err = ExpressionError(msg)
    err.key, err.expression, err.reason = key, expression, reason
    err.column, err.token = column, token
    return err


# --------------------------------------------------------------------------------------
# Language tables
# --------------------------------------------------------------------------------------

def _sign_value(v: float) -> float:
    return float((v > 0) - (v < 0))


def _clip_value(v: float, lo: float, hi: float) -> float:
    return min(max(v, lo), hi)


@dataclass(frozen=True)
class _Function:
    min_args: int
    max_args: int | None              # None: no upper limit
    build: Callable[..., sp.Expr]     # sympy constructor
    value: Callable[..., float] | None  # float evaluation of constant arguments


_FUNCTIONS: dict[str, _Function] = {
    "sin": _Function(1, 1, sp.sin, math.sin),
    "cos": _Function(1, 1, sp.cos, math.cos),
    "tan": _Function(1, 1, sp.tan, math.tan),
    "asin": _Function(1, 1, sp.asin, math.asin),
    "acos": _Function(1, 1, sp.acos, math.acos),
    "atan": _Function(1, 1, sp.atan, math.atan),
    "atan2": _Function(2, 2, sp.atan2, math.atan2),
    "sinh": _Function(1, 1, sp.sinh, math.sinh),
    "cosh": _Function(1, 1, sp.cosh, math.cosh),
    "tanh": _Function(1, 1, sp.tanh, math.tanh),
    "exp": _Function(1, 1, sp.exp, math.exp),
    "log": _Function(1, 1, sp.log, math.log),
    "log10": _Function(1, 1, lambda a: sp.log(a, 10), math.log10),
    "sqrt": _Function(1, 1, sp.sqrt, math.sqrt),
    "abs": _Function(1, 1, sp.Abs, abs),
    "sign": _Function(1, 1, sp.sign, _sign_value),
    "min": _Function(2, None, sp.Min, min),
    "max": _Function(2, None, sp.Max, max),
    "hypot": _Function(2, 2, lambda a, b: sp.sqrt(a**2 + b**2), math.hypot),
    "pow": _Function(2, 2, None, None),        # shares the checks of "^"
    "clip": _Function(3, 3, lambda v, lo, hi: sp.Min(sp.Max(v, lo), hi), _clip_value),
    "where": _Function(3, 3, None, None),      # condition, then value, else value
}

FUNCTIONS: tuple[str, ...] = tuple(sorted(_FUNCTIONS))
"""Names of the functions the expression language knows."""
CONSTANTS: dict[str, sp.Expr] = {"pi": sp.pi}
"""Named constants (only ``pi``)."""
RESERVED_NAMES: frozenset[str] = frozenset(
    {"u", "t"} | set(FUNCTIONS) | set(CONSTANTS) | set(keyword.kwlist)
    | set(keyword.softkwlist))
"""Names that cannot be states or parameters: the input, time, functions, constants and
Python keywords."""

_NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]*", re.ASCII)
_MAX_NAME = 64

_TOKEN_RE = re.compile(r"""
    (?P<num>(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?)
  | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<op>\*\*|<=|>=|==|!=|[-+*/^<>(),])
""", re.VERBOSE | re.ASCII)
_SPACE = " \t\r\n"
_COMPARISONS = {"<": sp.Lt, "<=": sp.Le, ">": sp.Gt, ">=": sp.Ge, "==": sp.Eq, "!=": sp.Ne}
_COMPARE_VALUES = {"<": lambda a, b: a < b, "<=": lambda a, b: a <= b,
                   ">": lambda a, b: a > b, ">=": lambda a, b: a >= b,
                   "==": lambda a, b: a == b, "!=": lambda a, b: a != b}
_BAD_ATOMS = (sp.S.ImaginaryUnit, sp.S.ComplexInfinity, sp.S.NaN, sp.S.Infinity,
              sp.S.NegativeInfinity)
_SYMPY_FAILURES = (TypeError, ValueError, ArithmeticError, AttributeError, RecursionError,
                   NotImplementedError)


def _check_name(name, *, allow_input: bool = False) -> str | None:
    """Why ``name`` cannot be a declared name (None if it can)."""
    if not isinstance(name, str):
        return f"names must be strings, got {type(name).__name__}"
    if not _NAME_RE.fullmatch(name):
        return (f"{_show_token(name)} is not a name (an ASCII letter, then letters, digits "
                "or underscores)")
    if len(name) > _MAX_NAME:
        return f"name {_show_token(name)} is longer than {_MAX_NAME} characters"
    if name in ("u", "t"):
        if allow_input:
            return None
        return f"{name!r} is reserved ({'the input' if name == 'u' else 'time'})"
    if name in _FUNCTIONS:
        return f"{name!r} is reserved (a function)"
    if name in CONSTANTS:
        return f"{name!r} is reserved (a constant)"
    if name in RESERVED_NAMES:
        return f"{name!r} is reserved (a Python keyword)"
    return None


def _finite_double(number: sp.Number) -> bool:
    try:
        return math.isfinite(float(number))
    except (OverflowError, TypeError, ValueError):
        return False


def _symbol(name: str) -> sp.Symbol:
    return sp.Symbol(name, real=True)


# --------------------------------------------------------------------------------------
# Tokenizer and parser
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Token:
    kind: str      # "num", "name", "op" or "end"
    text: str
    pos: int       # 0-based index into the expression

    @property
    def column(self) -> int:
        return self.pos + 1

    def describe(self) -> str:
        if self.kind == "end":
            return "end of expression"
        kind = {"num": "number", "name": "name", "op": "operator"}[self.kind]
        if self.text in "(),":
            kind = {"(": "parenthesis", ")": "parenthesis", ",": "comma"}[self.text]
        return f"{kind} {_show_token(self.text)}"


class _Node:
    """A parsed sub-expression: the sympy object and, when it is constant, its float value."""

    __slots__ = ("expr", "value", "relational")

    def __init__(self, expr, value: float | bool | None = None, relational: bool = False):
        self.expr = expr
        self.value = value
        self.relational = relational


class _Parser:
    def __init__(self, text: str, names: Mapping[str, sp.Symbol], key: str):
        self.text = text
        self.names = names
        self.key = key
        self.pos = 0
        self.depth = 0
        self.tok = self._next_token()

    # -- errors ----------------------------------------------------------------------
    def fail(self, reason: str, tok: _Token | None = None, hint: str = "",
             column: int | None = None) -> ExpressionError:
        if tok is not None and column is None:
            column = tok.column
        token = None if tok is None or tok.kind == "end" else tok.text
        if token is not None and _show_token(token) not in reason:
            err = _error(self.key, f"{reason} at {_show_token(token)}, column {column}",
                         self.text, None, hint, token)
            err.reason, err.column = reason, column
            return err
        return _error(self.key, reason, self.text, column, hint, token)

    def _allowed(self) -> str:
        return "allowed: " + ", ".join([*self.names, *CONSTANTS])

    # -- tokens ----------------------------------------------------------------------
    def _next_token(self) -> _Token:
        text, pos = self.text, self.pos
        while pos < len(text) and text[pos] in _SPACE:
            pos += 1
        if pos == len(text):
            self.pos = pos
            return _Token("end", "", pos)
        m = _TOKEN_RE.match(text, pos)
        if m is None:
            c = text[pos]
            hint = ""
            if c == "=":
                hint = "did you mean '=='?"
            elif c == "!":
                hint = "did you mean '!='?"
            elif not c.isascii():
                hint = "names must be ASCII letters, digits and underscores"
            raise _error(self.key, f"unexpected character {_show_token(c)}", text, pos + 1,
                         hint, c)
        kind = m.lastgroup
        end = m.end()
        if kind == "num" and end < len(text) and (text[end].isalnum() or text[end] in "_."):
            stop = end
            while stop < len(text) and (text[stop].isalnum() or text[stop] in "_."):
                stop += 1
            bad = text[pos:stop]
            raise _error(self.key, f"malformed number {_show_token(bad)}", text, pos + 1,
                         "write '*' for a product" if text[end].isalpha() else "", bad)
        self.pos = end
        return _Token(kind, m.group(), pos)

    def advance(self) -> _Token:
        tok = self.tok
        self.tok = self._next_token()
        return tok

    def at_op(self, *ops: str) -> bool:
        return self.tok.kind == "op" and self.tok.text in ops

    def expect(self, op: str, what: str) -> _Token:
        if not self.at_op(op):
            raise self.fail(f"expected {what}, found {self.tok.describe()}", self.tok)
        return self.advance()

    def enter(self, tok: _Token) -> None:
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise self.fail(f"nesting deeper than {MAX_DEPTH} levels", tok)

    # -- sympy construction with checks ----------------------------------------------
    def build(self, tok: _Token, fn, *args):
        try:
            return fn(*args)
        except ExpressionError:
            raise
        except _SYMPY_FAILURES as exc:
            raise self.fail(f"cannot evaluate {tok.describe()} "
                            f"({type(exc).__name__})", tok) from None

    def check_value(self, value, tok: _Token, what: str):
        if value is None or isinstance(value, bool):
            return value
        if isinstance(value, complex):
            raise self.fail(f"{what} is not a real number", tok)
        if not math.isfinite(value):
            raise self.fail(f"{what} is not finite", tok)
        return value

    def check_expr(self, expr, tok: _Token, what: str):
        if expr.has(*_BAD_ATOMS):
            raise self.fail(f"{what} is not a real, finite value", tok)
        return expr

    def check_constants(self, expr, tok: _Token, what: str):
        for number in expr.atoms(sp.Number):
            if not _finite_double(number):
                raise self.fail(f"{what} builds a numeric constant outside the "
                                "double-precision range", tok)
        return expr

    def number_value(self, expr, value, tok: _Token, what: str):
        """Float value of a constant result: sympy's own if it folded to a number."""
        if getattr(expr, "is_Number", False):
            try:
                value = float(expr)
            except (OverflowError, TypeError, ValueError):
                raise self.fail(f"{what} is outside the double-precision range", tok) from None
        return self.check_value(value, tok, what)

    # -- grammar ---------------------------------------------------------------------
    def parse(self) -> sp.Expr:
        node = self.additive()
        self.no_comparison()
        if self.tok.kind != "end":
            raise self.fail(f"unexpected {self.tok.describe()}", self.tok,
                            "expected an operator" if self.tok.kind in ("num", "name")
                            else "")
        return node.expr

    def no_comparison(self) -> None:
        if self.tok.kind == "op" and self.tok.text in _COMPARISONS:
            raise self.fail(f"comparison {self.tok.text!r} is allowed only as the condition "
                            "of where(condition, a, b)", self.tok)

    def condition(self) -> _Node:
        lhs = self.additive()
        if not (self.tok.kind == "op" and self.tok.text in _COMPARISONS):
            return lhs
        op = self.advance()
        rhs = self.additive()
        if self.tok.kind == "op" and self.tok.text in _COMPARISONS:
            raise self.fail("comparisons cannot be chained", self.tok,
                            "nest where(...) instead")
        rel = self.build(op, _COMPARISONS[op.text], lhs.expr, rhs.expr)
        value = None
        if lhs.value is not None and rhs.value is not None:
            value = _COMPARE_VALUES[op.text](lhs.value, rhs.value)
        return _Node(rel, value, relational=True)

    def additive(self) -> _Node:
        terms = [self.product()]
        ops: list[_Token] = []
        while self.at_op("+", "-"):
            ops.append(self.advance())
            term = self.product()
            if ops[-1].text == "-":
                term = _Node(self.build(ops[-1], lambda e: -e, term.expr),
                             None if term.value is None else -term.value)
            terms.append(term)
        if len(terms) == 1:
            return terms[0]
        value = None
        if all(t.value is not None for t in terms):
            value = 0.0
            for t in terms:
                value += t.value
        tok = ops[-1]
        expr = self.build(tok, lambda *a: sp.Add(*a), *(t.expr for t in terms))
        return _Node(expr, self.number_value(expr, value, tok, "the sum"))

    def product(self) -> _Node:
        factors = [self.unary()]
        value = factors[0].value
        last = None
        divided = False
        while self.at_op("*", "/"):
            op = self.advance()
            last = op
            factor = self.unary()
            if op.text == "/":
                divided = True
                if factor.expr == 0 or factor.value == 0.0:
                    raise self.fail("division by zero", op)
                fvalue = None if factor.value is None else 1.0 / factor.value
                factor = _Node(self.build(op, lambda e: sp.Pow(e, -1), factor.expr), fvalue)
            factors.append(factor)
            if value is not None and factor.value is not None:
                value = value * factor.value
            else:
                value = None
        if len(factors) == 1:
            return factors[0]
        expr = self.build(last, lambda *a: sp.Mul(*a), *(f.expr for f in factors))
        if divided:
            self.check_expr(expr, last, "the quotient")
        self.check_constants(expr, last, "the product")
        return _Node(expr, self.number_value(expr, value, last, "the product"))

    def unary(self) -> _Node:
        negative = False
        signs: list[_Token] = []
        while self.at_op("+", "-"):
            tok = self.advance()
            signs.append(tok)
            if tok.text == "-":
                negative = not negative
        node = self.power()
        if negative:
            tok = signs[-1]
            node = _Node(self.build(tok, lambda e: -e, node.expr),
                         None if node.value is None else -node.value)
        return node

    def power(self) -> _Node:
        base = self.primary()
        if self.at_op("^", "**"):
            op = self.advance()
            self.enter(op)
            exponent = self.unary()
            self.depth -= 1
            return self.make_power(base, exponent, op)
        return base

    def make_power(self, base: _Node, exponent: _Node, op: _Token) -> _Node:
        if base.relational or exponent.relational:
            raise self.fail("a comparison cannot be an operand", op)
        value = None
        if base.value is not None and exponent.value is not None:
            try:
                value = math.pow(base.value, exponent.value)
            except (ValueError, ZeroDivisionError):
                raise self.fail("the power is not a real number "
                                "(zero to a negative power, or a negative number to a "
                                "fractional power)", op) from None
            except OverflowError:
                raise self.fail("the power is not finite", op) from None
        if base.value is not None and exponent.value is None and base.value <= 0:
            raise self.fail("a constant base raised to a variable power must be positive "
                            "(the power is not real, nor is its derivative)", op)
        e = exponent.expr
        if getattr(e, "is_Integer", False) and abs(int(e)) > 1:
            bits = max((max(int(r.p).bit_length(), int(r.q).bit_length())
                        for r in base.expr.atoms(sp.Rational)), default=0)
            if bits * abs(int(e)) > _MAX_BITS:
                raise self.fail("the power builds a numeric constant that is too large", op)
        expr = self.build(op, sp.Pow, base.expr, e)
        self.check_expr(expr, op, "the power")
        self.check_constants(expr, op, "the power")
        return _Node(expr, self.number_value(expr, value, op, "the power"))

    def primary(self) -> _Node:
        tok = self.tok
        if tok.kind == "num":
            self.advance()
            return self.number(tok)
        if tok.kind == "name":
            return self.name_or_call()
        if self.at_op("("):
            self.advance()
            self.enter(tok)
            node = self.additive()
            self.no_comparison()
            self.expect(")", "')' to close the parenthesis at column " + str(tok.column))
            self.depth -= 1
            return node
        if tok.kind == "end":
            raise self.fail("unexpected end of expression", tok, "expected a number, a name "
                            "or '('")
        raise self.fail(f"expected a number, a name or '(', found {tok.describe()}", tok)

    def number(self, tok: _Token) -> _Node:
        text = tok.text
        if text.isdigit() and len(text) <= 15:
            n = int(text)
            return _Node(sp.Integer(n), float(n))
        value = float(text)
        if not math.isfinite(value):
            raise self.fail(f"number {_show_token(text)} is outside the double-precision "
                            "range", tok)
        return _Node(sp.Float(value), value)

    def name_or_call(self) -> _Node:
        tok = self.advance()
        name = tok.text
        called = self.at_op("(")
        if name in self.names:
            if called:
                raise self.fail(f"{name!r} is not a function", tok,
                                "write '*' for a product")
            return _Node(self.names[name])
        if name in CONSTANTS:
            if called:
                raise self.fail(f"{name!r} is not a function", tok,
                                "write '*' for a product")
            return _Node(CONSTANTS[name], float(CONSTANTS[name]))
        if name in _FUNCTIONS:
            if not called:
                raise self.fail(f"function {name!r} must be called with parentheses", tok)
            return self.call(tok)
        if called:
            raise self.fail(f"unknown function {name!r}", tok,
                            "functions: " + ", ".join(FUNCTIONS))
        raise self.fail(f"unknown name {name!r}", tok, self._allowed())

    def call(self, tok: _Token) -> _Node:
        name = tok.text
        fn = _FUNCTIONS[name]
        paren = self.advance()
        self.enter(paren)
        args: list[_Node] = []
        if not self.at_op(")"):
            while True:
                if name == "where" and not args:
                    args.append(self.condition())
                else:
                    args.append(self.additive())
                    self.no_comparison()
                if not self.at_op(","):
                    break
                self.advance()
        self.expect(")", f"',' or ')' in the call of {name!r} at column {tok.column}")
        self.depth -= 1
        n = len(args)
        if n < fn.min_args or (fn.max_args is not None and n > fn.max_args):
            if fn.max_args is None:
                wanted = f"{fn.min_args} or more arguments"
            elif fn.min_args == fn.max_args:
                wanted = f"{fn.min_args} argument{'s' if fn.min_args != 1 else ''}"
            else:
                wanted = f"{fn.min_args} to {fn.max_args} arguments"
            raise self.fail(f"function {name!r} takes {wanted} but {n} "
                            f"{'was' if n == 1 else 'were'} given", tok)
        if name == "where":
            return self.where(tok, *args)
        for arg in args:
            if arg.relational:
                raise self.fail(f"a comparison cannot be an argument of {name!r}", tok)
        if name == "pow":
            return self.make_power(args[0], args[1], tok)
        values = [a.value for a in args]
        if name == "clip" and None not in values[1:] and values[1] > values[2]:
            raise self.fail("clip(x, lo, hi) needs lo <= hi", tok)
        value = None
        if all(v is not None for v in values):
            try:
                value = fn.value(*values)
            except (ValueError, ZeroDivisionError):
                raise self.fail(f"the argument of {name!r} is outside its real domain",
                                tok) from None
            except OverflowError:
                raise self.fail(f"{name}(...) is not finite", tok) from None
        expr = self.build(tok, fn.build, *(a.expr for a in args))
        self.check_expr(expr, tok, f"{name}(...)")
        return _Node(expr, self.number_value(expr, value, tok, f"{name}(...)"))

    def where(self, tok: _Token, cond: _Node, a: _Node, b: _Node) -> _Node:
        if not cond.relational:
            raise self.fail("the condition of where(condition, a, b) must be a comparison "
                            "such as x > 0", tok)
        if a.relational or b.relational:
            raise self.fail("the values of where(condition, a, b) cannot be comparisons", tok)
        value = None
        if cond.value is not None:
            value = a.value if cond.value else b.value
        elif a.value is not None and a.value == b.value:
            value = a.value
        expr = self.build(tok, lambda c, x, y: sp.Piecewise((x, c), (y, True)),
                          cond.expr, a.expr, b.expr)
        self.check_expr(expr, tok, "where(...)")
        return _Node(expr, self.number_value(expr, value, tok, "where(...)"))


def _parse(text, names: Mapping[str, sp.Symbol], key: str) -> sp.Expr:
    if not isinstance(text, str):
        raise _error(key, f"expected an expression string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise _error(key, f"expression is {len(text)} characters long (limit {MAX_LENGTH})",
                     text, MAX_LENGTH + 1)
    if not text.strip(_SPACE):
        raise _error(key, "empty expression", text)
    parser = _Parser(text, names, key)
    expr = parser.parse()
    if not isinstance(expr, sp.Expr) or expr.is_Relational:
        raise _error(key, "the expression is not a number", text)
    for number in expr.atoms(sp.Number):
        if not _finite_double(number):
            raise _error(key, "a numeric constant is outside the double-precision range",
                         text)
    if expr.has(*_BAD_ATOMS):
        raise _error(key, "the expression is not a real, finite value", text)
    return expr


def parse_expression(text: str, names: Sequence[str], key: str) -> sp.Expr:
    """Parse one expression of the whitelisted grammar into a sympy expression.

    Parameters
    ----------
    text : str
        The expression, e.g. ``"-g/l*sin(theta) + u/(m*l^2)"``.
    names : sequence of str
        Every name the expression may use, e.g. ``["theta", "omega", "u", "t", "g", "l"]``.
        ``u`` and ``t`` may appear here; functions, ``pi`` and Python keywords may not.
    key : str
        Where the expression comes from (``"plant.f[1]"``); it heads every error message.

    Returns
    -------
    sympy.Expr
        Built from real symbols ``sympy.Symbol(name, real=True)``.

    Raises
    ------
    ExpressionError
        For anything outside the grammar (see the module docstring): unknown names or
        functions, wrong numbers of arguments, syntax errors, constant sub-expressions that
        are not real and finite, input longer than :data:`MAX_LENGTH` or nested deeper than
        :data:`MAX_DEPTH`.  The message is one line naming ``key``, the expression and the
        offending token with its column.
    """
    symbols: dict[str, sp.Symbol] = {}
    for name in names:
        why = _check_name(name, allow_input=True)
        if why is not None:
            raise _error(key, "invalid allowed name: " + why)
        if name in symbols:
            raise _error(key, f"duplicate allowed name {name!r}")
        symbols[name] = _symbol(name)
    return _parse(text, symbols, key)


# --------------------------------------------------------------------------------------
# Code printer
# --------------------------------------------------------------------------------------

def _float_literal(v: float) -> str:
    if math.isnan(v):
        return "math.nan"
    if math.isinf(v):
        return "math.inf" if v > 0 else "(-math.inf)"
    return repr(v)          # sympy's printer parenthesizes negative numbers where needed


class _NumbaPrinter(PythonCodePrinter):
    """sympy's Python printer, restricted to what numba compiles, with exact literals.

    ``invariant`` names the symbols that stay fixed while the plant is integrated over one
    step (the parameters and the held input ``u``).  Products and sums are printed with
    their invariant part first: ``-g*sin(theta)/l`` as ``-g/l*math.sin(theta)`` and
    ``a*x + u/m`` as ``u/m + a*x``.  Python, and numba after it, evaluate ``*``, ``/``,
    ``+`` and ``-`` left to right and never reassociate floating point, so this order
    decides what depends on the state: here the divisions by parameters are computed once
    per step (the compiler shares them between the four RK4 stages) instead of on every
    stage's chain from the state to its derivative.  Both orders are equally exact (one
    rounding per operation); the results differ from sympy's own order in the last bits.
    """

    def __init__(self, symbols: Mapping[sp.Symbol, str], invariant=()):
        super().__init__({"fully_qualified_modules": True, "strict": True})
        self._names = dict(symbols)
        self._invariant = frozenset(invariant)

    def _fixed(self, expr) -> bool:
        return expr.free_symbols <= self._invariant

    def _print_Mul(self, expr):
        fixed = [a for a in expr.args if self._fixed(a)]
        varying = [a for a in expr.args if not self._fixed(a)]
        if not varying or not any(a.free_symbols for a in fixed):
            return super()._print_Mul(expr)
        k, v = sp.Mul(*fixed), sp.Mul(*varying)
        sign = ""
        if k.could_extract_minus_sign():
            sign, k = "-", -k
        # "k*v" with k printed at product precedence: left to right, k is complete first
        level = PRECEDENCE["Mul"]
        head = self.parenthesize(k, level, strict=True)
        factors = v.args if v.is_Mul else (v,)
        if all(a.is_Pow and a.exp.is_Rational and a.exp.is_negative for a in factors):
            # a pure denominator: k/(d) as sympy writes a quotient, not k*1/(d)
            d = sp.Mul(*(sp.Pow(a.base, -a.exp) for a in factors))
            return f"{sign}{head}/{self.parenthesize(d, level)}"
        return f"{sign}{head}*{self.parenthesize(v, level, strict=True)}"

    def _print_Add(self, expr, order=None):
        terms = self._as_ordered_terms(expr, order=order)
        terms = ([a for a in terms if self._fixed(a)]
                 + [a for a in terms if not self._fixed(a)])
        # the rest as sympy's StrPrinter._print_Add, over the reordered terms
        prec = precedence(expr)
        parts: list[str] = []
        for term in terms:
            text = self._print(term)
            sign = "+"
            if text.startswith("-") and not term.is_Add:
                sign, text = "-", text[1:]
            if precedence(term) < prec or term.is_Add:
                text = f"({text})"
            parts.extend([sign, text])
        first = parts.pop(0)
        return ("" if first == "+" else first) + " ".join(parts)

    def _print_Symbol(self, expr):
        if expr in self._names:
            return self._names[expr]
        name = expr.name
        if not re.fullmatch(r"_c[0-9]+", name):     # only our own temporaries may appear
            raise ValueError(f"unexpected symbol {name!r} in generated code")
        return name

    def _print_Float(self, expr):
        return _float_literal(float(expr))

    def _print_Integer(self, expr):
        n = int(expr)
        if abs(n) <= 2**53:
            return str(n)
        try:
            return _float_literal(float(n))
        except OverflowError:
            return "math.inf" if n > 0 else "(-math.inf)"

    def _print_Rational(self, expr):
        p, q = int(expr.p), int(expr.q)
        if abs(p) <= 2**53 and q <= 2**53:
            return f"({p}/{q})"
        try:
            return _float_literal(p / q)
        except OverflowError:
            return "math.inf" if p > 0 else "(-math.inf)"

    _print_Half = _print_Rational

    def _print_Pow(self, expr, rational=False):
        # Integer powers and square roots as sympy prints them; any other exponent through
        # math.pow, which is real-valued (Python's ** would turn (-8.0)**(1/3) complex).
        exp = expr.exp
        if exp.is_Integer or exp in (sp.S.Half, -sp.S.Half):
            return super()._print_Pow(expr, rational=rational)
        return f"math.pow({self._print(expr.base)}, {self._print(exp)})"

    def _print_Heaviside(self, expr):
        arg = self._print(expr.args[0])
        h0 = expr.args[1] if len(expr.args) > 1 else sp.S.Half
        return (f"(1.0 if ({arg}) > 0 else (0.0 if ({arg}) < 0 else "
                f"{_float_literal(float(h0))}))")

    def _print_ImaginaryUnit(self, expr):
        raise ValueError("complex value in generated code")

    def _print_DiracDelta(self, expr):
        return "0.0"

    def _print_sign(self, expr):
        arg = self._print(expr.args[0])
        return f"(0.0 if ({arg}) == 0 else math.copysign(1.0, {arg}))"

    def _print_Piecewise(self, expr):
        pieces = list(expr.args)
        if pieces[-1].cond == sp.true:
            tail = self._print(pieces.pop().expr)
        else:
            tail = "math.nan"
        text = tail
        for piece in reversed(pieces):
            text = (f"(({self._print(piece.expr)}) if ({self._print(piece.cond)}) "
                    f"else {text})")
        return text


# --------------------------------------------------------------------------------------
# Plants
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Jacobians:
    """Exact Jacobians of ``dx/dt = f``, ``y = h`` (sympy matrices).

    Attributes
    ----------
    A : sympy.Matrix, shape (n, n)
        ``df/dx``.
    B : sympy.Matrix, shape (n, 1)
        ``df/du``.
    C : sympy.Matrix, shape (1, n)
        ``dh/dx``.
    D : sympy.Matrix, shape (1, 1)
        ``dh/du``.
    """

    A: sp.Matrix
    B: sp.Matrix
    C: sp.Matrix
    D: sp.Matrix


_PREFIX_RE = re.compile(r"(?:[A-Za-z_][A-Za-z0-9_]*)?", re.ASCII)


class PlantExpressions:
    """A nonlinear plant ``dx/dt = f(t, x, u, p)``, ``y = h(t, x, u, p)`` given as text.

    Parameters
    ----------
    states : list of str
        State names, in the order of the state vector ``x``.
    params : dict of str to float
        Parameter names and values, in the order of the parameter vector ``p``.
    f : list of str
        One expression per state: ``f[i]`` is ``d states[i] / dt``.
    y : str
        The output expression ``h``.
    key : str, default "plant"
        Prefix of error messages (``plant.states[1]``, ``plant.params.g``, ``plant.f[0]``,
        ``plant.y``).

    Attributes
    ----------
    states : tuple of str
    params : dict of str to float
    f_text : tuple of str
    y_text : str
    state_symbols : tuple of sympy.Symbol
    param_symbols : tuple of sympy.Symbol
    u, t : sympy.Symbol
    f_exprs : tuple of sympy.Expr
    h_expr : sympy.Expr

    Raises
    ------
    ExpressionError
        For names that are not ASCII identifiers, reserved (``u``, ``t``, functions, ``pi``,
        Python keywords), duplicated, or both a state and a parameter; an empty state
        list; parameter values that are not finite numbers; ``f`` of a length other than the
        number of states; and any expression :func:`parse_expression` refuses.

    Examples
    --------
    >>> plant = PlantExpressions(["theta", "omega"], {"g": 9.81, "l": 1.0},
    ...                          ["omega", "-g/l*sin(theta) + u"], "theta")
    >>> plant.jacobians().A[1, 0]
    -g*cos(theta)/l
    >>> print(plant.python_source().splitlines()[7])
        out[1] = u - p[0]/p[1]*math.sin(x[0])
    """

    def __init__(self, states: Sequence[str], params: Mapping[str, float],
                 f: Sequence[str], y: str, key: str = "plant"):
        self.key = key
        if isinstance(states, str) or not isinstance(states, Sequence):
            raise _error(f"{key}.states", "expected a list of state names, got "
                         f"{type(states).__name__}")
        if len(states) == 0:
            raise _error(f"{key}.states", "at least one state is needed")
        if not isinstance(params, Mapping):
            raise _error(f"{key}.params", "expected a table of parameter values, got "
                         f"{type(params).__name__}")
        seen: dict[str, str] = {}
        for i, name in enumerate(states):
            where = f"{key}.states[{i}]"
            why = _check_name(name)
            if why is not None:
                raise _error(where, why)
            if name in seen:
                raise _error(where, f"duplicate state name {name!r}")
            seen[name] = "state"
        values: dict[str, float] = {}
        for name, value in params.items():
            why = _check_name(name)
            if why is not None:
                raise _error(f"{key}.params", why)
            where = f"{key}.params.{name}"
            if name in seen:
                raise _error(where, f"{name!r} is both a state and a parameter")
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer,
                                                                 np.floating)):
                raise _error(where, f"expected a number, got {type(value).__name__}")
            if not math.isfinite(float(value)):
                raise _error(where, f"value {value!r} is not finite")
            seen[name] = "param"
            values[name] = float(value)
        if isinstance(f, str) or not isinstance(f, Sequence):
            raise _error(f"{key}.f", f"expected a list of expressions, got {type(f).__name__}")
        if len(f) != len(states):
            raise _error(f"{key}.f", f"expected {len(states)} expression"
                         f"{'s' if len(states) != 1 else ''} (one per state: "
                         f"{', '.join(states)}), got {len(f)}")

        self.states: tuple[str, ...] = tuple(states)
        self.params: dict[str, float] = values
        self.f_text: tuple[str, ...] = tuple(f)
        self.y_text: str = y
        self.state_symbols = tuple(_symbol(s) for s in self.states)
        self.param_symbols = tuple(_symbol(s) for s in self.params)
        self.u = _symbol("u")
        self.t = _symbol("t")
        names = dict(zip(self.states, self.state_symbols))
        names["u"] = self.u
        names["t"] = self.t
        names.update(zip(self.params, self.param_symbols))
        self.f_exprs: tuple[sp.Expr, ...] = tuple(
            _parse(text, names, f"{key}.f[{i}]") for i, text in enumerate(self.f_text))
        self.h_expr: sp.Expr = _parse(y, names, f"{key}.y")

    def __repr__(self) -> str:
        return (f"PlantExpressions(states={list(self.states)!r}, params={self.params!r}, "
                f"f={list(self.f_text)!r}, y={self.y_text!r})")

    @property
    def order(self) -> int:
        """Number of states."""
        return len(self.states)

    @property
    def param_values(self) -> np.ndarray:
        """Parameter values as a float array in declared order (the ``p`` argument)."""
        return np.array(list(self.params.values()), dtype=float)

    @cached_property
    def _jacobians(self) -> Jacobians:
        x = sp.Matrix(self.state_symbols)
        fv = sp.Matrix(self.f_exprs)
        hv = sp.Matrix([self.h_expr])
        u = sp.Matrix([self.u])
        return self._check_jacobians(Jacobians(A=fv.jacobian(x), B=fv.jacobian(u),
                                               C=hv.jacobian(x), D=hv.jacobian(u)))

    def _check_jacobians(self, jac: Jacobians) -> Jacobians:
        for name, matrix, rows in (("A", jac.A, self.f_text), ("B", jac.B, self.f_text),
                                   ("C", jac.C, [self.y_text]), ("D", jac.D, [self.y_text])):
            for (i, j), entry in np.ndenumerate(np.array(matrix, dtype=object)):
                if entry.has(*_BAD_ATOMS):
                    where = f"{self.key}.f[{i}]" if name in "AB" else f"{self.key}.y"
                    raise _error(where, f"its derivative ({name}[{i}, {j}]) is not a real, "
                                 "finite value", rows[i])
        return jac

    def jacobians(self) -> Jacobians:
        """Exact Jacobians ``A = df/dx``, ``B = df/du``, ``C = dh/dx``, ``D = dh/du``.

        Returns
        -------
        Jacobians
            sympy matrices of shapes (n, n), (n, 1), (1, n), (1, 1) in the plant's symbols;
            substitute values with ``.subs`` or generate code with
            ``python_source(jacobians=True)``.

        Raises
        ------
        ExpressionError
            If an entry is not real and finite (sympy found e.g. ``log`` of a negative
            constant), naming the expression it came from.
        """
        return self._jacobians

    def _symbol_names(self) -> dict[sp.Symbol, str]:
        names = {s: f"x[{i}]" for i, s in enumerate(self.state_symbols)}
        names.update({s: f"p[{j}]" for j, s in enumerate(self.param_symbols)})
        names[self.u] = "u"
        names[self.t] = "t"
        return names

    def _step_invariant(self) -> set[sp.Symbol]:
        # fixed during one integration step: the parameters and the held input
        return {*self.param_symbols, self.u}

    def python_source(self, func_name_prefix: str = "", jacobians: bool = False,
                      cse: bool = False) -> str:
        """Source text of numba-compilable functions evaluating ``f`` and ``h``.

        Parameters
        ----------
        func_name_prefix : str, default ""
            Prepended to every function name (``"pend_"`` gives ``pend_f``, ``pend_h``...);
            empty or an ASCII identifier.
        jacobians : bool, default False
            Also emit ``dfdx``, ``dfdu``, ``dhdx`` and ``dhdu``.
        cse : bool, default False
            Hoist common sub-expressions of each function into temporaries ``_c0, _c1...``.
            Off by default: LLVM removes repeated pure math calls itself, and hoisting
            would evaluate sub-expressions of untaken ``where`` branches (a domain error in
            plain Python, a NaN under numba).

        Returns
        -------
        str
            A module text that starts with ``import math`` and defines::

                def f(t, x, u, p, out):     # out[i] = f_i
                def h(t, x, u, p):          # returns h
                def dfdx(t, x, u, p, out):  # out[i, j] = df_i/dx_j
                def dfdu(t, x, u, p, out):  # out[i] = df_i/du
                def dhdx(t, x, u, p, out):  # out[j] = dh/dx_j
                def dhdu(t, x, u, p):       # returns dh/du

            ``x`` and ``p`` are float arrays in the declared state and parameter order;
            ``t`` and ``u`` are floats.  Only ``math`` functions, ``min``, ``max``,
            ``abs``, ``float`` and scalar arithmetic are used, so ``numba.njit`` compiles
            each function as is.
        """
        if not isinstance(func_name_prefix, str) or not _PREFIX_RE.fullmatch(func_name_prefix):
            raise ValueError(f"func_name_prefix {func_name_prefix!r} is not an identifier")
        printer = _NumbaPrinter(self._symbol_names(), self._step_invariant())
        pre = func_name_prefix
        n = self.order
        lines = ["import math", "",
                 f"# states x: {', '.join(self.states)}",
                 f"# parameters p: {', '.join(self.params) or '(none)'}", ""]

        def body(targets: list[str | None], exprs: list[sp.Expr]) -> list[str]:
            # a target None means "return this value"
            exprs = [e.replace(sp.DiracDelta, lambda *a: sp.S.Zero)
                     if e.has(sp.DiracDelta) else e for e in exprs]
            out: list[str] = []
            if cse:
                temps, exprs = sp.cse(exprs, symbols=sp.numbered_symbols("_c", real=True))
                for sym, sub in temps:
                    out.append(f"    {sym.name} = {printer.doprint(sub)}")
            for target, e in zip(targets, exprs):
                text = printer.doprint(e)
                if target is None:
                    out.append(f"    return float({text})")
                else:
                    out.append(f"    {target} = {text}")
            return out

        def define(name: str, with_out: bool, targets, exprs) -> None:
            args = "t, x, u, p, out" if with_out else "t, x, u, p"
            lines.append(f"def {pre}{name}({args}):")
            lines.extend(body(targets, exprs))
            lines.append("")
            lines.append("")

        define("f", True, [f"out[{i}]" for i in range(n)], list(self.f_exprs))
        define("h", False, [None], [self.h_expr])
        if jacobians:
            jac = self.jacobians()
            define("dfdx", True, [f"out[{i}, {j}]" for i in range(n) for j in range(n)],
                   [jac.A[i, j] for i in range(n) for j in range(n)])
            define("dfdu", True, [f"out[{i}]" for i in range(n)],
                   [jac.B[i, 0] for i in range(n)])
            define("dhdx", True, [f"out[{j}]" for j in range(n)],
                   [jac.C[0, j] for j in range(n)])
            define("dhdu", False, [None], [jac.D[0, 0]])
        return "\n".join(lines).rstrip() + "\n"

    def scalar_source(self, func_name_prefix: str = "") -> str:
        """Source text of ``f`` and ``h`` over scalar arguments, for unrolled integrators.

        Defines ``{prefix}fs(t, x_0, ..., x_{n-1}, u, p_0, ..., p_{m-1})`` returning the
        tuple ``(f_0, ..., f_{n-1})`` and ``{prefix}hs(...)`` (same arguments) returning
        ``h``, with states and parameters in declared order.  The arithmetic of every
        expression is printed exactly as :meth:`python_source` prints it, so both give the
        same floats; taking scalars lets a generated RK4 step keep the stages in registers
        instead of array rows (no loads and stores through memory the compiler must assume
        aliased).
        """
        if not isinstance(func_name_prefix, str) or not _PREFIX_RE.fullmatch(func_name_prefix):
            raise ValueError(f"func_name_prefix {func_name_prefix!r} is not an identifier")
        names = {s: f"_x{i}" for i, s in enumerate(self.state_symbols)}
        names.update({s: f"_p{j}" for j, s in enumerate(self.param_symbols)})
        names[self.u] = "u"
        names[self.t] = "t"
        printer = _NumbaPrinter(names, self._step_invariant())
        args = ", ".join(["t"] + [f"_x{i}" for i in range(self.order)] + ["u"]
                         + [f"_p{j}" for j in range(len(self.param_symbols))])

        def text(e: sp.Expr) -> str:
            if e.has(sp.DiracDelta):
                e = e.replace(sp.DiracDelta, lambda *a: sp.S.Zero)
            return printer.doprint(e)

        fs = ", ".join(f"float({text(e)})" for e in self.f_exprs)
        return (f"def {func_name_prefix}fs({args}):\n    return ({fs},)\n\n\n"
                f"def {func_name_prefix}hs({args}):\n    return float({text(self.h_expr)})\n")

    def functions(self, func_name_prefix: str = "", jacobians: bool = False,
                  cse: bool = False, njit: bool = False) -> dict[str, Callable]:
        """Run :meth:`python_source` (generated code only) and return its functions.

        Parameters
        ----------
        func_name_prefix, jacobians, cse
            As for :meth:`python_source`.
        njit : bool, default False
            Wrap each function in ``numba.njit(error_model="numpy")`` (compiled lazily, on
            the first call; division by zero gives inf/NaN as in the simulation kernel).

        Returns
        -------
        dict of str to callable
            ``{"f": ..., "h": ...}`` (plus the Jacobian functions), keyed without prefix.
        """
        source = self.python_source(func_name_prefix, jacobians, cse)
        namespace: dict = {"__builtins__": {"min": min, "max": max, "abs": abs,
                                            "float": float, "__import__": __import__}}
        # The code executed here is printed from the parsed sympy tree, never user text.
        exec(compile(source, f"<{self.key} expressions>", "exec"), namespace)  # noqa: S102
        names = ["f", "h"] + (["dfdx", "dfdu", "dhdx", "dhdu"] if jacobians else [])
        funcs = {name: namespace[func_name_prefix + name] for name in names}
        if njit:
            import numba
            funcs = {name: numba.njit(error_model="numpy")(fn) for name, fn in funcs.items()}
        return funcs

    def evaluate(self, t: float, x, u: float, params: Mapping[str, float] | None = None
                 ) -> tuple[np.ndarray, float]:
        """Reference values ``(f, h)`` by sympy substitution (slow; for checks).

        Parameters
        ----------
        t, u : float
        x : array_like, shape (n,)
        params : dict, optional
            Overrides of parameter values.

        Returns
        -------
        dx : ndarray, shape (n,)
        y : float
        """
        values = dict(self.params)
        values.update(params or {})
        subs = {self.t: t, self.u: u}
        subs.update({s: float(v) for s, v in zip(self.state_symbols, np.asarray(x, float))})
        subs.update({s: values[name] for s, name in zip(self.param_symbols, self.params)})
        dx = np.array([float(e.subs(subs).evalf()) for e in self.f_exprs])
        return dx, float(self.h_expr.subs(subs).evalf())
