"""Validation errors of a scenario as a user reads them: :class:`ConfigError` and one line
per problem (:func:`format_errors`), with a suggestion for a mistyped key.

Kept apart from :mod:`tdeadrc.scenario.config` (the schema) because none of it is a rule
of the format; the models are looked up by name when a report is formatted.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ValidationError

from ..errors import InputError
from .rules import brief, key_part, shown


class ConfigError(InputError):
    """A scenario failed validation; the message has one line per problem."""


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + key_part(part)
    return out


def _flat_types(tp: Any) -> list:
    """The alternatives of an annotation: ``Annotated`` stripped, unions split, ``None`` out."""
    import types as _types
    import typing

    origin = typing.get_origin(tp)
    if origin is Annotated:
        return _flat_types(typing.get_args(tp)[0])
    if origin is typing.Union or origin is _types.UnionType:
        return [t for a in typing.get_args(tp) for t in _flat_types(a)]
    return [] if tp is type(None) else [tp]


def allowed_keys(root: type, loc: tuple) -> list[str]:
    """Keys of the table at ``loc`` (a pydantic error location) below the model ``root``.

    Walks the location through field annotations (models, lists, dicts, unions); parts that
    match nothing (tags pydantic adds for unions and validators) are passed over.  Empty
    when the table is not a model.
    """
    import typing

    current = [root]
    for part in loc:
        nxt = []
        for tp in (t for c in current for t in _flat_types(c)):
            origin, args = typing.get_origin(tp), typing.get_args(tp)
            if isinstance(part, int):
                if origin in (list, tuple) and args:
                    nxt.append(args[0])
            elif isinstance(tp, type) and issubclass(tp, BaseModel):
                if part in tp.model_fields:
                    nxt.append(tp.model_fields[part].annotation)
            elif origin is dict and len(args) == 2:
                nxt.append(args[1])
        if nxt:
            current = nxt
    keys: list[str] = []
    for tp in (t for c in current for t in _flat_types(c)):
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            keys += [k for k in tp.model_fields if k not in keys]
    return keys


def suggest(word: str, choices) -> str:
    """``"; did you mean 'TDE-ADRC'?"`` when ``word`` is close to one of ``choices`` (a
    misspelt controller, scenario or field name), else ``""``; case differences count as
    close."""
    import difflib

    choices = [str(c) for c in choices if c is not None]
    word = str(word)
    by_case = [c for c in choices if c.lower() == word.lower() and c != word]
    close = by_case or difflib.get_close_matches(word, choices, n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def _did_you_mean(root: type | None, raw_loc: tuple) -> str:
    """``"; did you mean 'omega_c'?"`` for an unknown key close to an allowed one, else ``""``."""
    import difflib

    if root is None or not raw_loc or not isinstance(raw_loc[-1], str):
        return ""
    close = difflib.get_close_matches(raw_loc[-1], allowed_keys(root, raw_loc[:-1]), n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def format_errors(err: ValidationError, source: str = "") -> str:
    """One line per problem: ``source: key.path = value: rule``.

    An unknown key close to one the table allows gets a suggestion ("did you mean ...?").
    """
    from . import config

    root = getattr(config, err.title, None)
    if not (isinstance(root, type) and issubclass(root, BaseModel)):
        root = None
    lines = []
    for e in err.errors(include_url=False):
        loc = tuple(p for p in e["loc"] if not (isinstance(p, str) and
                                              (p.startswith("function-")
                                               or p in config.STRUCTURES)))
        key = _loc(loc) or "(top level)"
        value = e.get("input")
        msg = e["msg"]
        if e["type"] == "value_error":
            msg = str(e.get("ctx", {}).get("error", msg))
        if e["type"] == "plant_definition":
            lines.append(msg)
        elif e["type"] == "field_rule":
            ctx = e["ctx"]
            sub = ctx["field"]
            if key == "(top level)":
                key = sub
            else:
                key += ("" if sub.startswith("[") else ".") + sub
            lines.append(f"{key} = {shown(ctx['value'])}: {ctx['rule']}")
        elif e["type"] == "extra_forbidden":
            lines.append(f"{key}: unknown key (value {brief(repr(value))})"
                         f"{_did_you_mean(root, tuple(e['loc']))}")
        elif e["type"] == "missing":
            lines.append(f"{key}: required key is missing")
        elif e["type"] == "value_error" and (key == "(top level)" or
                                             isinstance(value, (dict, list))):
            # a rule about a whole table: its message names the keys itself
            lines.append(msg if key == "(top level)" else f"{key}: {msg}")
        else:
            lines.append(f"{key} = {shown(value)}: {msg}")
    if not source.isprintable():
        source = repr(source)
    head = f"invalid scenario{' ' + source if source else ''}:"
    return head + "\n  " + "\n  ".join(lines)
