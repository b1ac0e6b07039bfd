"""Source-level inlining of compiled blocks into the closed loop.

Numba's own inlining of a function that takes many arrays (the controller's ring buffers,
predictor matrices ...) leaves reference counting of each array on every step of the loop
that calls it, which made the loop three times slower.  The controller is therefore
*spliced* into the loop at the source level: :func:`splice` replaces the statement
``(a, b, …) = callee(x, y, …)`` of a template function by the callee's body, with its
parameters renamed to the call's arguments and its other locals given a private prefix,
and its final ``return (…)`` turned into the assignment.  The result is written once to a
file named by a digest of its text (next to the compiled-code cache, see
:mod:`tdeadrc._jit`) and imported, so numba caches it like any module.

The blocks the controller calls (ESO, NLSEF, fhan, ring buffers, hysteresis ...) are
spliced the same way, recursively (:func:`splice_blocks`), instead of being left to
numba's inlining at its IR level: that inlining deep-copies and re-analyses the callee's
IR at every call site, which made compiling one loop cost 12 s, most of it there.  The
machine code is the same statements either way.  A block that cannot be spliced (a
``return`` inside a loop, keyword arguments) is left as a call, which numba inlines.

Two rewrites specialise the spliced loop further: :func:`specialise` fixes structural flags
and drops the branches they rule out, :func:`fix_shapes` fixes the lengths of the state
arrays so that the loops over them are unrolled.  A last one, :func:`branchless_signs`,
only saves compilation: each spliced signum becomes one branch-free statement of the same
value.  The module is long because the rewrites work on one syntax tree and rely on the same invariants (a name assigned once,
parameters renamed at the call); split apart, each would repeat the others' checks.

There is still one implementation of every block: the loop and
:class:`tdeadrc.deploy.realtime.RealTimeController` compile the same source text of
:func:`tdeadrc.sim.controller.controller_step`.
"""

from __future__ import annotations

import ast
import builtins
import copy
import functools
import hashlib
import inspect
import textwrap
import threading
import types
from typing import Callable, Mapping

from .._jit import find_generated, load_generated, package_digest


# CPython 3.11's parser keeps a process-wide recursion counter that two threads parsing at
# once can corrupt ("AST constructor recursion depth mismatch"); Dask workers compile runs
# on several threads
_PARSE_LOCK = threading.Lock()


def _source_tree(fn: Callable) -> ast.FunctionDef:
    src = textwrap.dedent(inspect.getsource(getattr(fn, "py_func", fn)))
    with _PARSE_LOCK:
        tree = ast.parse(src)
    node = tree.body[0]
    assert isinstance(node, ast.FunctionDef)
    node.decorator_list = []
    return node


def _assigned_names(fn: ast.FunctionDef) -> set[str]:
    return set(_assign_counts(fn))


class _Rename(ast.NodeTransformer):
    def __init__(self, mapping: dict[str, str]) -> None:
        self.mapping = mapping

    def visit_Name(self, node: ast.Name) -> ast.AST:
        if node.id in self.mapping:
            return ast.copy_location(ast.Name(id=self.mapping[node.id], ctx=node.ctx), node)
        return node


def _has_return(node: ast.AST) -> bool:
    return any(isinstance(n, ast.Return) for n in ast.walk(node))


def _single_exit(stmts: list[ast.stmt], targets: list[ast.expr] | None) -> list[ast.stmt]:
    """``stmts`` with every ``return v`` turned into ``targets = v`` (or dropped, for no
    targets) and nothing left after it on its path: the statements that follow an ``if``
    holding a return are moved into both of its branches (the branch that returned drops
    them again).  Returns inside loops are refused (TypeError)."""
    out: list[ast.stmt] = []
    for i, st in enumerate(stmts):
        if isinstance(st, ast.Return):
            if targets is not None and st.value is not None:
                out.append(ast.Assign(targets=targets, value=st.value))
            return out
        if isinstance(st, ast.If) and _has_return(st):
            rest = stmts[i + 1:]
            body = _single_exit(st.body + rest, targets) or [ast.Pass()]
            orelse = _single_exit(st.orelse + rest, targets)
            out.append(ast.If(test=st.test, body=body, orelse=orelse))
            return out
        if _has_return(st):
            raise TypeError("a return inside a loop or a with block cannot be spliced")
        out.append(st)
    return out


def _inline_call(stmt: ast.stmt, callee: ast.FunctionDef, prefix: str) -> list[ast.stmt]:
    """The statements that replace ``stmt`` (``targets = callee(args)`` or a bare call
    ``callee(args)``): the callee's body with its parameters bound to the arguments and
    its other locals renamed with ``prefix``, ending in the assignment of the targets."""
    call = stmt.value
    assert isinstance(call, ast.Call)
    if call.keywords or any(isinstance(a, ast.Starred) for a in call.args):
        raise TypeError(f"{callee.name}: keyword or starred arguments cannot be spliced")
    params = [a.arg for a in callee.args.args]
    if len(call.args) != len(params):
        raise TypeError(f"{callee.name}: {len(call.args)} arguments for {len(params)} "
                        "parameters")
    assigned = _assigned_names(callee)
    pre: list[ast.stmt] = []
    mapping: dict[str, str] = {}
    for p, a in zip(params, call.args):
        if isinstance(a, ast.Name) and p not in assigned:
            mapping[p] = a.id
        else:  # an expression argument, or a parameter the callee assigns: a private copy
            mapping[p] = prefix + p
            pre.append(ast.Assign(targets=[ast.Name(id=prefix + p, ctx=ast.Store())],
                                  value=a))
    for name in assigned - set(params):
        mapping[name] = prefix + name
    body = [st for st in callee.body
            if not (isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant))]
    targets = stmt.targets if isinstance(stmt, ast.Assign) else None
    if not body or not isinstance(body[-1], ast.Return):
        body = body + [ast.Return(value=None)]
    body = [_Rename(mapping).visit(st) for st in body]
    return pre + _single_exit(body, targets)


class _StatementRewriter(ast.NodeTransformer):
    """Replaces every statement of every statement list (``body``, ``orelse``), innermost
    first, by the statements :meth:`rewrite` returns for it."""

    def rewrite(self, s: ast.stmt) -> list[ast.stmt]:
        return [s]

    def generic_visit(self, node):
        super().generic_visit(node)
        for field in ("body", "orelse"):
            stmts = getattr(node, field, None)
            if isinstance(stmts, list):
                setattr(node, field, [t for s in stmts for t in self.rewrite(s)])
        return node


class _Hoist(_StatementRewriter):
    """Calls of ``names`` nested in a statement's expressions become statements of their
    own, ``_hN = callee(args)`` just before it, so that :class:`_Splicer` can splice
    them.  Calls under a conditional expression (``a if c else b``, ``and``/``or``), in a
    ``while`` test or a comprehension stay where they are: hoisting would evaluate them
    when the original does not; but an assignment of a conditional expression,
    ``t = a if c else f(x)``, becomes an ``if`` statement whose branches assign ``t``."""

    def __init__(self, names: set[str]) -> None:
        self.names = names
        self.n = 0

    def _hoistable(self, node: ast.AST, out: list[ast.stmt]) -> ast.AST:
        if isinstance(node, (ast.IfExp, ast.BoolOp, ast.Lambda, ast.ListComp, ast.SetComp,
                             ast.DictComp, ast.GeneratorExp)):
            return node
        for field, value in ast.iter_fields(node):
            if isinstance(value, ast.expr):
                setattr(node, field, self._hoistable(value, out))
            elif isinstance(value, list):
                setattr(node, field, [self._hoistable(v, out) if isinstance(v, ast.expr)
                                      else v for v in value])
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in self.names):
            self.n += 1
            tmp = f"_h{self.n}"
            out.append(ast.Assign(targets=[ast.Name(id=tmp, ctx=ast.Store())], value=node))
            return ast.Name(id=tmp, ctx=ast.Load())
        return node

    def _calls(self, node: ast.AST) -> bool:
        return any(isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
                   and n.func.id in self.names for n in ast.walk(node))

    def rewrite(self, s: ast.stmt) -> list[ast.stmt]:
        pre: list[ast.stmt] = []
        if (isinstance(s, ast.Assign) and len(s.targets) == 1
                and isinstance(s.targets[0], ast.Name) and isinstance(s.value, ast.IfExp)
                and not self._calls(s.value.test)
                and (self._calls(s.value.body) or self._calls(s.value.orelse))):
            # ``t = a if c else f(x)`` evaluates what ``if c: t = a`` ``else: t = f(x)``
            # does, in the same order; as statements, the call is spliced like any other
            # (left in the expression, numba would inline it at its IR level)
            tgt = s.targets[0].id
            return [ast.copy_location(ast.If(
                test=s.value.test,
                body=self.rewrite(ast.Assign(targets=[ast.Name(id=tgt, ctx=ast.Store())],
                                             value=s.value.body)),
                orelse=self.rewrite(ast.Assign(targets=[ast.Name(id=tgt, ctx=ast.Store())],
                                               value=s.value.orelse))), s)]
        if isinstance(s, (ast.Assign, ast.Expr)) and isinstance(s.value, ast.Call):
            # the call itself is spliced in place; only its arguments are hoisted
            s.value.args = [self._hoistable(a, pre) for a in s.value.args]
        elif isinstance(s, (ast.Assign, ast.AugAssign, ast.Expr, ast.Return)):
            if s.value is not None:
                s.value = self._hoistable(s.value, pre)
        elif isinstance(s, ast.If):
            s.test = self._hoistable(s.test, pre)
        elif isinstance(s, ast.For):
            s.iter = self._hoistable(s.iter, pre)
        return pre + [s]


class _Splicer(_StatementRewriter):
    """Splices the calls of ``callees`` (statements ``targets = f(args)`` or ``f(args)``).

    ``numbered``: each call site gets its own prefix ``_<name><n>_`` and a call that cannot
    be spliced is left as it is (the blocks, :func:`splice_blocks`).  Otherwise the prefix
    is ``_<name>_`` (the names :func:`tdeadrc.sim.loop.structure` fixes refer to it) and a
    call that cannot be spliced is an error (the callees :func:`splice` is given).
    """

    def __init__(self, callees: dict[str, ast.FunctionDef], numbered: bool) -> None:
        self.callees = callees
        self.numbered = numbered
        self.n = 0
        self.spliced: set[str] = set()

    def rewrite(self, s: ast.stmt) -> list[ast.stmt]:
        if not (isinstance(s, (ast.Assign, ast.Expr)) and isinstance(s.value, ast.Call)
                and isinstance(s.value.func, ast.Name) and s.value.func.id in self.callees):
            return [s]
        name = s.value.func.id
        if not self.numbered:
            self.spliced.add(name)
            return _inline_call(s, self.callees[name], f"_{name}_")
        self.n += 1
        try:
            out = _inline_call(s, copy.deepcopy(self.callees[name]), f"_{name}{self.n}_")
        except TypeError:
            return [s]
        self.spliced.add(name)
        return out


class _FixConstants(_StatementRewriter):
    """Assignments of the named locals become constants (``a, b = t`` gives ``a, _b = t``
    followed by ``b = <constant>``)."""

    def __init__(self, constants: Mapping[str, object]) -> None:
        self.constants = constants
        self.seen: dict[str, int] = {}

    def rewrite(self, s: ast.stmt) -> list[ast.stmt]:
        new = [s]
        if not (isinstance(s, ast.Assign) and len(s.targets) == 1):
            return new
        tgt = s.targets[0]
        if isinstance(tgt, ast.Name) and tgt.id in self.constants:
            self.seen[tgt.id] = self.seen.get(tgt.id, 0) + 1
            s.value = ast.Constant(self.constants[tgt.id])
        elif isinstance(tgt, ast.Tuple):
            for j, el in enumerate(tgt.elts):
                if isinstance(el, ast.Name) and el.id in self.constants:
                    self.seen[el.id] = self.seen.get(el.id, 0) + 1
                    tgt.elts[j] = ast.Name(id="_unused" + el.id, ctx=ast.Store())
                    new.append(ast.Assign(targets=[ast.Name(id=el.id, ctx=ast.Store())],
                                          value=ast.Constant(self.constants[el.id])))
        return new


_NOT_KNOWN = object()
_COMPARE = {ast.Eq: lambda a, b: a == b, ast.NotEq: lambda a, b: a != b,
            ast.Lt: lambda a, b: a < b, ast.LtE: lambda a, b: a <= b,
            ast.Gt: lambda a, b: a > b, ast.GtE: lambda a, b: a >= b}


def _value(node: ast.AST, known: Mapping[str, object]):
    """The value of a test made of constants, known names, not/and/or and comparisons."""
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Name):
        return known.get(node.id, _NOT_KNOWN)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
        v = _value(node.operand, known)
        return _NOT_KNOWN if v is _NOT_KNOWN else (not v)
    if isinstance(node, ast.BoolOp):
        values = [_value(v, known) for v in node.values]
        decisive = isinstance(node.op, ast.Or)     # the value that settles the operator
        if any(v is not _NOT_KNOWN and bool(v) == decisive for v in values):
            return decisive
        return _NOT_KNOWN if any(v is _NOT_KNOWN for v in values) else (not decisive)
    if isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in _COMPARE:
        a = _value(node.left, known)
        b = _value(node.comparators[0], known)
        if a is _NOT_KNOWN or b is _NOT_KNOWN:
            return _NOT_KNOWN
        return _COMPARE[type(node.ops[0])](a, b)
    return _NOT_KNOWN


def _assign_counts(fn: ast.FunctionDef) -> dict[str, int]:
    counts: dict[str, int] = {}
    for node in ast.walk(fn):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            counts[node.id] = counts.get(node.id, 0) + 1
        elif isinstance(node, ast.AugAssign) and isinstance(node.target, ast.Name):
            counts[node.target.id] = counts.get(node.target.id, 0) + 1
    return counts


class _Fold(ast.NodeTransformer):
    """Keep only the taken branch of every ``if`` and ``x if c else y`` whose test is known.

    A name is known when it is assigned exactly once in the function, to a constant or to
    a test of known names (in statement order), or is a numeric module constant.
    """

    def __init__(self, known: dict[str, object], once: set[str]) -> None:
        self.known = known
        self.once = once

    def _stmts(self, stmts: list[ast.stmt]) -> list[ast.stmt]:
        out: list[ast.stmt] = []
        for s in stmts:
            if isinstance(s, ast.If):
                v = _value(s.test, self.known)
                if v is not _NOT_KNOWN:
                    out.extend(self._stmts(s.body if v else s.orelse))
                    continue
            s = self.visit(s)
            if (isinstance(s, ast.Assign) and len(s.targets) == 1
                    and isinstance(s.targets[0], ast.Name) and s.targets[0].id in self.once):
                v = _value(s.value, self.known)
                if v is not _NOT_KNOWN and isinstance(v, (bool, int, float)):
                    self.known[s.targets[0].id] = v
            out.append(s)
        return out

    def generic_visit(self, node):
        for field in ("body", "orelse"):
            stmts = getattr(node, field, None)
            if isinstance(stmts, list) and stmts and isinstance(stmts[0], ast.stmt):
                setattr(node, field, self._stmts(stmts) or [ast.Pass()])
        for name, value in ast.iter_fields(node):
            if name in ("body", "orelse") and isinstance(value, list):
                continue
            if isinstance(value, ast.AST):
                setattr(node, name, self.visit(value))
            elif isinstance(value, list):
                setattr(node, name, [self.visit(v) if isinstance(v, ast.AST) else v
                                     for v in value])
        return node

    def visit_IfExp(self, node: ast.IfExp) -> ast.AST:
        v = _value(node.test, self.known)
        if v is not _NOT_KNOWN:
            return self.visit(node.body if v else node.orelse)
        return self.generic_visit(node)


def _const(node: ast.AST) -> float | None:
    """The float of ``c`` or ``-c`` (a float literal), else None."""
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        v = _const(node.operand)
        return None if v is None else -v
    if isinstance(node, ast.Constant) and type(node.value) is float:
        return node.value
    return None


def _compare_zero(test: ast.AST, op: type) -> str | None:
    """``x`` of the test ``x > 0.0`` (``op`` ``ast.Gt``) or ``x < 0.0``, a name."""
    if (isinstance(test, ast.Compare) and len(test.ops) == 1 and type(test.ops[0]) is op
            and isinstance(test.left, ast.Name) and _const(test.comparators[0]) == 0.0):
        return test.left.id
    return None


def _only_assign(stmts: list[ast.stmt], value: float) -> str | None:
    """The target of ``stmts`` when they are one ``name = value``."""
    if (len(stmts) == 1 and isinstance(stmts[0], ast.Assign) and len(stmts[0].targets) == 1
            and isinstance(stmts[0].targets[0], ast.Name)):
        v = _const(stmts[0].value)
        if v is not None and v == value and (v != 0.0 or str(v) == "0.0"):
            return stmts[0].targets[0].id
    return None


class _SignSelect(_StatementRewriter):
    """Every spliced signum (:func:`tdeadrc.blocks.han.sign`: ``if x > 0.0: s = 1.0``
    ``elif x < 0.0: s = -1.0`` ``else: s = 0.0``) becomes the one statement
    ``s = (x > 0.0) * 1.0 - (x < 0.0) * 1.0``.

    The same float in every case (``1.0``, ``-1.0``, and ``0.0`` for a zero of either
    sign and for NaN, where both tests are false), and no branch: the loop spliced with
    thirty of them has some 150 basic blocks fewer, which numba's SSA, typing and
    lowering passes go through one by one (a sixth of a loop's compilation); LLVM made
    selects of the branches anyway.
    """

    def rewrite(self, s: ast.stmt) -> list[ast.stmt]:
        if not (isinstance(s, ast.If) and len(s.orelse) == 1
                and isinstance(s.orelse[0], ast.If)):
            return [s]
        inner = s.orelse[0]
        x = _compare_zero(s.test, ast.Gt)
        target = _only_assign(s.body, 1.0)
        if (x is None or target is None or _compare_zero(inner.test, ast.Lt) != x
                or x == target or _only_assign(inner.body, -1.0) != target
                or _only_assign(inner.orelse, 0.0) != target):
            return [s]

        def test(op: ast.cmpop) -> ast.expr:
            return ast.BinOp(left=ast.Compare(left=ast.Name(id=x, ctx=ast.Load()), ops=[op],
                                              comparators=[ast.Constant(0.0)]),
                             op=ast.Mult(), right=ast.Constant(1.0))

        value = ast.BinOp(left=test(ast.Gt()), op=ast.Sub(), right=test(ast.Lt()))
        return [ast.copy_location(ast.Assign(targets=[ast.Name(id=target, ctx=ast.Store())],
                                             value=value), s)]


def branchless_signs(fn: ast.FunctionDef) -> ast.FunctionDef:
    """``fn`` with every spliced signum made one branch-free statement (:class:`_SignSelect`);
    the same floats."""
    return _SignSelect().visit(fn)


def specialise(fn: ast.FunctionDef, constants: Mapping[str, object],
               module_constants: Mapping[str, object]) -> ast.FunctionDef:
    """Fix locals of ``fn`` to constants and drop the branches that become dead.

    Parameters
    ----------
    fn : ast.FunctionDef
        A (spliced) function.
    constants : mapping
        Local name → value; each must be assigned exactly once in ``fn`` (plain or tuple
        assignment), which is what makes replacing it sound.
    module_constants : mapping
        Module-level names the tests may compare against (``HAN``, ``H_OFF`` ...).

    Raises
    ------
    TypeError
        When a name of ``constants`` is not assigned exactly once.
    """
    fixer = _FixConstants(constants)
    fixer.visit(fn)
    bad = [k for k in constants if fixer.seen.get(k, 0) != 1]
    counts = _assign_counts(fn)
    bad += [k for k in constants if counts.get(k, 0) != 1 and k not in bad]
    if bad:
        raise TypeError(f"{fn.name}: cannot fix {', '.join(sorted(bad))} (not assigned "
                        "exactly once)")
    once = {k for k, c in counts.items() if c == 1}
    params = {a.arg for a in fn.args.args}
    known = {k: v for k, v in module_constants.items()
             if isinstance(v, (bool, int, float)) and k not in counts and k not in params}
    known.update(constants)
    return _Fold(known, once).visit(fn)


class _FixShapes(ast.NodeTransformer):
    """``a.shape[k]`` of the named arrays becomes the constant ``shapes[a][k]`` (``None``
    in ``shapes[a]``: that length stays read at run time)."""

    def __init__(self, shapes: Mapping[str, tuple[int | None, ...]]) -> None:
        self.shapes = shapes

    def visit_Subscript(self, node: ast.Subscript) -> ast.AST:
        self.generic_visit(node)
        v, k = node.value, node.slice
        if (isinstance(node.ctx, ast.Load) and isinstance(v, ast.Attribute)
                and v.attr == "shape" and isinstance(v.value, ast.Name)
                and v.value.id in self.shapes and isinstance(k, ast.Constant)
                and type(k.value) is int):
            dims = self.shapes[v.value.id]
            if -len(dims) <= k.value < len(dims) and dims[k.value] is not None:
                return ast.copy_location(ast.Constant(int(dims[k.value])), node)
        return node


def fix_shapes(fn: ast.FunctionDef, shapes: Mapping[str, tuple[int | None, ...]]
               ) -> ast.FunctionDef:
    """Make the lengths of arrays compile-time constants.

    Every read ``a.shape[k]`` of an array named in ``shapes`` is replaced by the constant
    ``shapes[a][k]``, so loops over the plant's or the predictor's states get constant trip
    counts (the compiler unrolls them: about 15 % fewer ns per step of the paper's loop).
    The function's parameters among them are checked on entry: called with other lengths,
    it raises ``ValueError`` instead of indexing past an array.

    Raises
    ------
    TypeError
        When a local of ``shapes`` is assigned more than once, or a parameter of it is
        assigned at all (its length would not be one throughout).
    """
    params = [a.arg for a in fn.args.args]
    counts = _assign_counts(fn)
    bad = [a for a in shapes if counts.get(a, 0) != (0 if a in params else 1)]
    if bad:
        raise TypeError(f"{fn.name}: cannot fix the shape of {', '.join(sorted(bad))} "
                        "(a parameter reassigned or a local not assigned exactly once)")
    fn = _FixShapes(shapes).visit(fn)
    tests = [f"{a}.shape[{k}] != {d}" for a in params if a in shapes
             for k, d in enumerate(shapes[a]) if d is not None]
    if tests:
        with _PARSE_LOCK:
            guard = ast.parse(f"if {' or '.join(tests)}:\n    raise ValueError("
                              f"'array lengths differ from those {fn.name} was compiled "
                              "for')").body
        doc = 1 if (fn.body and isinstance(fn.body[0], ast.Expr)
                    and isinstance(fn.body[0].value, ast.Constant)) else 0
        fn.body[doc:doc] = guard
    return fn


@functools.lru_cache(maxsize=None)
def unpacked_names(fn: Callable, source: str) -> tuple[str, ...]:
    """Target names of the statement ``(a, b, ...) = source`` in ``fn``'s body (parsed
    once per function: the loop's structure is read for every run and batch set)."""
    for node in ast.walk(_source_tree(fn)):
        if (isinstance(node, ast.Assign) and isinstance(node.value, ast.Name)
                and node.value.id == source and isinstance(node.targets[0], ast.Tuple)):
            return tuple(el.id for el in node.targets[0].elts)
    raise TypeError(f"{fn.__name__}: no tuple assignment from {source!r}")


def _globals_used(fn: Callable, tree: ast.AST) -> dict[str, object]:
    g = getattr(fn, "py_func", fn).__globals__
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    return {n: g[n] for n in names if n in g}


def _import_lines(used: dict[str, object]) -> list[str]:
    lines = []
    for name, obj in sorted(used.items()):
        if isinstance(obj, types.ModuleType):
            lines.append(f"import {obj.__name__} as {name}")
        elif isinstance(obj, (bool, int, float)):
            lines.append(f"{name} = {obj!r}")
        else:
            mod = getattr(obj, "__module__", None)
            qual = getattr(getattr(obj, "py_func", obj), "__name__", None)
            if mod is None or qual is None:
                raise TypeError(f"cannot import {name!r} into generated code")
            lines.append(f"from {mod} import {qual} as {name}")
    return lines


def _block_functions(used: Mapping[str, object]) -> dict[str, Callable]:
    """The names of ``used`` bound to the package's compiled blocks that numba would
    inline (decorated with :data:`tdeadrc._jit.jit`)."""
    out = {}
    for k, v in used.items():
        py = getattr(v, "py_func", None)
        opts = getattr(v, "targetoptions", {})
        if (py is not None and opts.get("inline") == "always"
                and (py.__module__ or "").startswith("tdeadrc.")):
            out[k] = v
    return out


def splice_blocks(tree: ast.FunctionDef, used: dict[str, object],
                  max_depth: int = 8) -> ast.FunctionDef:
    """Splice every call of a package block (see :func:`_block_functions`) found in
    ``tree``, then the blocks those call, and so on; ``used`` (the globals the source
    refers to) gains the globals of the spliced blocks.

    Raises
    ------
    TypeError
        When two spliced sources bind one global name to different objects.
    """
    for _ in range(max_depth):
        blocks = _block_functions(used)
        names = {n.func.id for n in ast.walk(tree)
                 if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
                 and n.func.id in blocks}
        if not names:
            break
        trees = {k: _source_tree(blocks[k]) for k in names}
        _Hoist(names).visit(tree)
        splicer = _Splicer(trees, numbered=True)
        tree = splicer.visit(tree)
        if not splicer.spliced:
            break
        for k in splicer.spliced:
            for g, obj in _globals_used(blocks[k], trees[k]).items():
                if g in used and used[g] is not obj:
                    raise TypeError(f"{k}: global {g!r} means another object in the code "
                                    "it is spliced into")
                used[g] = obj
    return tree


def splice(template: Callable, callees: dict[str, Callable], name: str,
           decorator: str, constants: Mapping[str, object] | None = None,
           shapes: Mapping[str, tuple[int | None, ...]] | None = None,
           leading: tuple[str, ...] = ()) -> Callable:
    """Compile ``template`` with every call statement of ``callees`` spliced in.

    Parameters
    ----------
    template : function
        Plain Python function; its statements ``targets = callee(args)`` are replaced.
    callees : dict
        Name in ``template``'s source → the (compiled or plain) function to splice in.
    name : str
        Name of the generated function.
    decorator : str
        ``"module:attribute"`` of the decorator that compiles it (e.g. ``tdeadrc._jit:jit``).
    constants : mapping, optional
        Locals of the spliced function (callee locals under their private prefix
        ``_<callee>_``) fixed to these values, with the branches they make dead removed
        (:func:`specialise`): the same statements of the same blocks, fewer of them.
    shapes : mapping, optional
        Array name → its lengths, fixed at compile time (:func:`fix_shapes`).
    leading : tuple of str, optional
        Parameters put before ``template``'s own: free names of the callees that the
        generated function receives as arguments (a plant's compiled functions, see
        :mod:`tdeadrc.plants.callback`).

    Returns
    -------
    function
        The decorated generated function, from a module written under the compiled-code
        cache and named by a digest of what it is made from (the sources of ``template``
        and ``callees``, the package's source for the blocks, ``constants``, ``shapes``), so that a
        later process imports it without splicing again.
    """
    key = _splice_key(template, callees, name, decorator, constants, shapes, leading)
    done = find_generated(name, key)
    if done is not None:
        return getattr(done, name)
    tree = _source_tree(template)
    trees = {k: _source_tree(f) for k, f in callees.items()}
    spliced = _Splicer(trees, numbered=False).visit(tree)
    spliced.name = name
    used = _globals_used(template, tree)
    for k, f in callees.items():
        used.update(_globals_used(f, trees[k]))
    for k in callees:
        used.pop(k, None)
    if constants:
        spliced = specialise(spliced, constants, used)
    spliced = splice_blocks(spliced, used)
    if shapes:
        spliced = fix_shapes(spliced, shapes)
    spliced = branchless_signs(spliced)
    spliced.args.args[:0] = [ast.arg(arg=a) for a in leading]
    names = {n.id for n in ast.walk(spliced) if isinstance(n, ast.Name)}
    used = {k: v for k, v in used.items() if k in names}
    for b in list(used):
        if hasattr(builtins, b) and used[b] is getattr(builtins, b):
            used.pop(b)
    dmod, dattr = decorator.split(":")
    header = ['"""Generated by tdeadrc.sim.codegen; do not edit (see that module).',
              "",
              "Long by design: every block this function calls is spliced into it, so that the",
              "compiler sees one flat function.  It is a compiled-code cache file, not project",
              'source: the package\'s own modules are what to read and split."""',
              "from __future__ import annotations", f"from {dmod} import {dattr} as _decorator"]
    text = "\n".join(header + _import_lines(used)) + "\n\n\n@_decorator\n" + \
        ast.unparse(ast.fix_missing_locations(spliced)) + "\n"
    return getattr(load_generated(text, name, key), name)


def _splice_key(template: Callable, callees: dict[str, Callable], name: str,
                decorator: str, constants: Mapping[str, object] | None,
                shapes: Mapping[str, tuple[int | None, ...]] | None = None,
                leading: tuple[str, ...] = ()) -> str:
    """Digest of everything :func:`splice` makes its text from."""
    h = hashlib.sha256(package_digest().encode())
    for part in (name, decorator, repr(sorted((constants or {}).items())),
                 repr(sorted((shapes or {}).items())), repr(tuple(leading))):
        h.update(part.encode() + b"\0")
    for k, f in [("", template)] + sorted(callees.items()):
        py = getattr(f, "py_func", f)
        h.update(f"{k}={py.__module__}.{py.__qualname__}\0".encode())
        h.update(inspect.getsource(py).encode())
    return h.hexdigest()[:16]


__all__ = ["branchless_signs", "fix_shapes", "specialise", "splice", "splice_blocks", "unpacked_names"]
