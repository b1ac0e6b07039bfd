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

There is still one implementation of every block: the loop and
:class:`tdeadrc.sim.realtime.RealTimeController` compile the same source text of
:func:`tdeadrc.sim.controller.controller_step`.
"""

from __future__ import annotations

import ast
import builtins
import inspect
import textwrap
import types
from typing import Callable

from .._jit import load_generated


def _source_tree(fn: Callable) -> ast.FunctionDef:
    src = textwrap.dedent(inspect.getsource(getattr(fn, "py_func", fn)))
    tree = ast.parse(src)
    node = tree.body[0]
    assert isinstance(node, ast.FunctionDef)
    node.decorator_list = []
    return node


def _assigned_names(fn: ast.FunctionDef) -> set[str]:
    out = set()
    for node in ast.walk(fn):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            out.add(node.id)
        elif isinstance(node, (ast.For, ast.comprehension)):
            pass
    return out


class _Rename(ast.NodeTransformer):
    def __init__(self, mapping: dict[str, str]) -> None:
        self.mapping = mapping

    def visit_Name(self, node: ast.Name) -> ast.AST:
        if node.id in self.mapping:
            return ast.copy_location(ast.Name(id=self.mapping[node.id], ctx=node.ctx), node)
        return node


def _inline_call(stmt: ast.Assign, callee: ast.FunctionDef, prefix: str) -> list[ast.stmt]:
    call = stmt.value
    assert isinstance(call, ast.Call) and not call.keywords
    params = [a.arg for a in callee.args.args]
    if len(call.args) != len(params):
        raise TypeError(f"{callee.name}: {len(call.args)} arguments for {len(params)} "
                        "parameters")
    pre: list[ast.stmt] = []
    mapping: dict[str, str] = {}
    for p, a in zip(params, call.args):
        if isinstance(a, ast.Name):
            mapping[p] = a.id
        else:  # an expression argument is evaluated once, into a private local
            mapping[p] = prefix + p
            pre.append(ast.Assign(targets=[ast.Name(id=prefix + p, ctx=ast.Store())],
                                  value=a))
    for name in _assigned_names(callee) - set(params):
        mapping[name] = prefix + name
    body = [s for s in callee.body
            if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant))]
    ret = body[-1]
    if not isinstance(ret, ast.Return) or any(isinstance(n, ast.Return)
                                              for s in body[:-1] for n in ast.walk(s)):
        raise TypeError(f"{callee.name}: only a single final return can be spliced")
    body = [_Rename(mapping).visit(s) for s in body[:-1]]
    value = _Rename(mapping).visit(ret.value)
    return pre + body + [ast.Assign(targets=stmt.targets, value=value)]


class _Splicer(ast.NodeTransformer):
    def __init__(self, callees: dict[str, ast.FunctionDef]) -> None:
        self.callees = callees

    def generic_visit(self, node):
        super().generic_visit(node)
        for field in ("body", "orelse"):
            stmts = getattr(node, field, None)
            if not isinstance(stmts, list):
                continue
            new = []
            for s in stmts:
                if (isinstance(s, ast.Assign) and isinstance(s.value, ast.Call)
                        and isinstance(s.value.func, ast.Name)
                        and s.value.func.id in self.callees):
                    name = s.value.func.id
                    new.extend(_inline_call(s, self.callees[name], f"_{name}_"))
                else:
                    new.append(s)
            setattr(node, field, new)
        return node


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


def splice(template: Callable, callees: dict[str, Callable], name: str,
           decorator: str) -> Callable:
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

    Returns
    -------
    function
        The decorated generated function, from a module written under the compiled-code
        cache and named by the digest of its source.
    """
    tree = _source_tree(template)
    trees = {k: _source_tree(f) for k, f in callees.items()}
    spliced = _Splicer(trees).visit(tree)
    spliced.name = name
    used = _globals_used(template, tree)
    for k, f in callees.items():
        used.update(_globals_used(f, trees[k]))
    for k in callees:
        used.pop(k, None)
    for b in list(used):
        if hasattr(builtins, b) and used[b] is getattr(builtins, b):
            used.pop(b)
    dmod, dattr = decorator.split(":")
    header = ['"""Generated by tdeadrc.sim.codegen; do not edit (see that module)."""',
              "from __future__ import annotations", f"from {dmod} import {dattr} as _decorator"]
    text = "\n".join(header + _import_lines(used)) + "\n\n\n@_decorator\n" + \
        ast.unparse(ast.fix_missing_locations(spliced)) + "\n"
    return getattr(load_generated(text, name), name)


__all__ = ["splice"]
