"""Sphinx directive ``tdeadrc-schema``: the scenario file reference, read from the models.

Every table of a scenario file is a pydantic model in :mod:`tdeadrc.scenario.config`; this
walks them from :class:`~tdeadrc.scenario.config.Scenario` down and writes, per table, its
docstring and one row per key: type, default, bounds and the field's description (which
carries the unit).  Nothing is written by hand, so the page follows the code.
"""

from __future__ import annotations

import enum
import inspect
import types
import typing
from typing import Any

import annotated_types as at
from docutils import nodes
from docutils.statemachine import StringList
from pydantic import BaseModel
from pydantic_core import PydanticUndefined
from sphinx.util.docutils import SphinxDirective

_BOUNDS = ((at.Gt, "gt", "> {}"), (at.Ge, "ge", "≥ {}"), (at.Lt, "lt", "< {}"),
           (at.Le, "le", "≤ {}"), (at.MinLen, "min_length", "at least {} entries"),
           (at.MaxLen, "max_length", "at most {} entries"))


def _bounds(metadata: list) -> list[str]:
    out = []
    for m in metadata:
        for cls, attr, fmt in _BOUNDS:
            if isinstance(m, cls):
                out.append(fmt.format(getattr(m, attr)))
        # Annotated[float, Field(gt=...)] keeps its constraints in a nested metadata list
        inner = getattr(m, "metadata", None)
        if isinstance(inner, list):
            out.extend(_bounds(inner))
    return out


def _strip(tp: Any) -> tuple[Any, list[str]]:
    """``tp`` without Annotated wrappers, and the bounds those wrappers carried."""
    bounds: list[str] = []
    while typing.get_origin(tp) is typing.Annotated:
        args = typing.get_args(tp)
        bounds += _bounds(list(args[1:]))
        tp = args[0]
    return tp, bounds


def _type_name(tp: Any) -> tuple[str, list[str]]:
    tp, bounds = _strip(tp)
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        parts, extra = [], []
        for a in typing.get_args(tp):
            if a is type(None):
                continue
            name, b = _type_name(a)
            parts.append(name)
            extra += b
        return " or ".join(parts), bounds + extra
    if origin is typing.Literal:
        return "one of " + ", ".join(f'``{a!r}``'.replace("'", '"') for a in typing.get_args(tp)), bounds
    if origin in (list, tuple, dict):
        args = typing.get_args(tp)
        inner = []
        for a in args:
            if a is Ellipsis:
                continue
            name, b = _type_name(a)
            inner.append(name)
            bounds += b
        label = {list: "list", tuple: "pair" if len(args) == 2 else "tuple", dict: "table"}[origin]
        if origin is dict and len(inner) == 2:
            return f"table of {inner[0]} → {inner[1]}", bounds
        if origin is list and inner and _model(args[0]):
            return f"list of ``{inner[0]}`` tables", bounds
        return f"{label} of {', '.join(inner)}" if inner else label, bounds
    if _model(tp):
        return tp.__name__, bounds
    if tp is Any:
        return "object", bounds
    if isinstance(tp, type):
        return {"float": "number", "int": "integer", "str": "string", "bool": "boolean"}.get(
            tp.__name__, tp.__name__), bounds
    return str(tp), bounds


def _model(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _submodels(tp: Any) -> list[type[BaseModel]]:
    tp, _ = _strip(tp)
    if _model(tp):
        return [tp]
    out = []
    for a in typing.get_args(tp):
        out += _submodels(a)
    return out


def _default(field) -> str:
    if field.is_required():
        return "**required**"
    if field.default_factory is not None:
        value = field.default_factory()
    else:
        value = field.default
    if value is PydanticUndefined:
        return "**required**"
    if value is None:
        return "none (derived or unused)"
    if isinstance(value, BaseModel):
        return "(table)"
    if isinstance(value, enum.Enum):
        value = value.value
    if isinstance(value, str):
        return f'``"{value}"``'
    if isinstance(value, bool):
        return f"``{str(value).lower()}``"
    if isinstance(value, (list, dict)) and not value:
        return "empty"
    return f"``{value!r}``"


def _cell(text: str) -> str:
    return " ".join(str(text).split()) or "—"


def _docstring(model: type[BaseModel]) -> list[str]:
    # only the model's own docstring (pydantic's BaseModel docstring is not the schema's)
    own = model.__dict__.get("__doc__")
    return inspect.cleandoc(own).splitlines() if own else []


def _esc(text: str) -> str:
    # descriptions are plain text: keep |x| and *, _ from being read as markup
    return (text.replace("\\", "\\\\").replace("|", "\\|").replace("*", "\\*")
            .replace("_", "\\_").replace("`", "\\`"))


def schema_rst(root: type[BaseModel], prefix: str = "") -> list[str]:
    """The reference of ``root`` and every table below it, as reStructuredText lines.

    ``prefix`` starts the labels (``schema-PREFIX...``), so two roots sharing a table name
    get distinct labels.
    """
    lines: list[str] = []
    queue: list[tuple[str, type[BaseModel], bool]] = [("", root, False)]
    seen: set[tuple[str, type]] = set()
    while queue:
        path, model, is_list = queue.pop(0)
        if (path, model) in seen:
            continue
        seen.add((path, model))
        title = ("the top level" if not path else
                 (f"[[{path}]]" if is_list else f"[{path}]"))
        anchor = "".join(ch if ch.isalnum() or ch in ".-_" else "-" for ch in path) or "top"
        lines += [f".. _schema-{prefix}{anchor}:", "", title, "-" * max(len(title), 3), ""]
        lines += [f"Model: ``{model.__module__}.{model.__qualname__}``.", ""]
        lines += _docstring(model) + [""]
        lines += [".. list-table::", "   :header-rows: 1", "   :widths: 16 22 16 12 34", "",
                  "   * - key", "     - type", "     - default", "     - bounds",
                  "     - meaning"]
        children = []
        for name, field in model.model_fields.items():
            tname, bounds = _type_name(field.annotation)
            bounds = _bounds(list(field.metadata)) + bounds
            key = f"``{field.alias or name}``"
            lines += [f"   * - {key}", f"     - {_cell(tname)}",
                      f"     - {_cell(_default(field))}",
                      f"     - {_cell(', '.join(dict.fromkeys(bounds)))}",
                      f"     - {_cell(_esc(field.description or ''))}"]
            ann, _ = _strip(field.annotation)
            listy = typing.get_origin(ann) is list
            for sub in _submodels(field.annotation):
                sub_path = f"{path}.{name}" if path else name
                children.append((sub_path, sub, listy))
        lines.append("")
        queue[0:0] = children
    return lines


class SchemaDirective(SphinxDirective):
    """``.. tdeadrc-schema:: MODEL [PREFIX]``: the schema of a model of
    :mod:`tdeadrc.scenario.config` (``Scenario``, or ``HysteresisLoop`` for the open-loop
    hysteresis experiment) and of every table below it."""

    required_arguments = 1
    optional_arguments = 1
    has_content = False

    def run(self) -> list[nodes.Node]:
        from tdeadrc.scenario import config

        model = getattr(config, self.arguments[0])
        prefix = self.arguments[1] if len(self.arguments) > 1 else ""
        container = nodes.section()
        container.document = self.state.document
        text = StringList(schema_rst(model, prefix), source="tdeadrc.scenario.config")
        self.state.nested_parse(text, 0, container, match_titles=True)
        return container.children


def setup(app):
    app.add_directive("tdeadrc-schema", SchemaDirective)
    return {"parallel_read_safe": True, "version": "1"}
