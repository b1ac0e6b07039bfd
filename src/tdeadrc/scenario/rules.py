"""Rules shared by the configuration models: one-field validation errors, numbers that
must be numbers, IEEE arithmetic for derived gains, and how keys and values are shown in
messages (one problem, one line).

Kept apart from :mod:`tdeadrc.scenario.config` so that the models stay readable; nothing
here knows a particular model.
"""

from __future__ import annotations

import json
import math
import re
import types
from typing import Annotated, Any, Union, get_args, get_origin

from pydantic import BaseModel
from pydantic_core import PydanticCustomError


def rule(field: str, value: Any, text: str) -> PydanticCustomError:
    """A validation error about ``field`` (a key below the model that raises it, e.g.
    ``"B"`` or ``"reference.t_start"``), printed by
    :func:`tdeadrc.scenario.errors.format_errors` as ``model.field = value: text``."""
    return PydanticCustomError("field_rule", "{field} = {value}: {rule}",
                               {"field": field, "value": value, "rule": text})


# ---- numbers must be numbers --------------------------------------------------------------

#: types a number field refuses although pydantic's lax mode would convert them
#: (``true`` → 1.0, ``"0.5"`` → 0.5)
NOT_NUMBERS = frozenset((bool, str))

#: model class -> ({field: annotation} of the fields holding numbers, the keys of those
#: holding one number, the keys of those holding lists or tables of numbers)
NUMERIC_FIELDS: dict[type, tuple[dict[str, Any], tuple[str, ...], tuple[str, ...]]] = {}


def _number_problem(ann: Any, value: Any, where: str = "") -> tuple[str, Any, str] | None:
    """``(subpath, value, kind)`` of the first bool or string in ``value`` at a place
    where annotation ``ann`` wants a number (``None`` if there is none).  Integers are
    numbers, also for float fields."""
    origin = get_origin(ann)
    if origin is Annotated:
        return _number_problem(get_args(ann)[0], value, where)
    if origin is Union or origin is types.UnionType:
        if value is None:
            return None
        found = None
        for member in get_args(ann):
            if member is type(None):
                continue
            p = _number_problem(member, value, where)
            if p is None:
                return None          # a member that takes the value as it is
            found = found or p
        return found
    if ann is float or ann is int:
        if isinstance(value, bool):
            return where, value, "a boolean"
        if isinstance(value, str):
            return where, value, "a string"
        return None
    if origin in (list, tuple) and isinstance(value, (list, tuple)):
        args = get_args(ann)
        for i, item in enumerate(value):
            if origin is list or (len(args) == 2 and args[1] is Ellipsis):
                a = args[0] if args else Any
            else:
                a = args[i] if i < len(args) else Any
            p = _number_problem(a, item, f"{where}[{i}]")
            if p is not None:
                return p
        return None
    if origin is dict and isinstance(value, dict):
        args = get_args(ann)
        for k, item in value.items():
            p = _number_problem(args[1] if args else Any, item, f"{where}.{key_part(k)}")
            if p is not None:
                return p
    return None


def plain_numbers(v: Any) -> bool:
    """``v`` is a number, or a list/tuple/dict with only numbers inside (no bool, no str)."""
    t = type(v)
    if t is float or t is int:
        return True
    if t is list or t is tuple:
        return all(type(x) is float or type(x) is int or plain_numbers(x) for x in v)
    if t is dict:
        return all(plain_numbers(x) for x in v.values())
    return False


def refuse_non_number(key: str, ann: Any, value: Any) -> None:
    """Raise :func:`rule` for field ``key`` if ``value`` has a bool or string where its
    annotation ``ann`` wants a number."""
    p = _number_problem(ann, value)
    if p is not None:
        sub, v, kind = p
        raise rule(key + sub, v, f"must be a number, not {kind}")


def _has_number(ann: Any) -> bool:
    if ann is float or ann is int:
        return True
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return False
    return any(_has_number(a) for a in get_args(ann) if a is not Ellipsis)


def _container(ann: Any) -> bool:
    if get_origin(ann) is Annotated:
        return _container(get_args(ann)[0])
    return get_origin(ann) in (list, tuple, dict) or any(_container(a) for a in get_args(ann))


def numeric_fields(cls: type) -> tuple[dict[str, Any], tuple[str, ...], tuple[str, ...]]:
    """The number-holding fields of model class ``cls`` (cached in :data:`NUMERIC_FIELDS`)."""
    fields = {k: f.annotation for k, f in cls.model_fields.items() if _has_number(f.annotation)}
    spec = (fields, tuple(k for k, a in fields.items() if not _container(a)),
            tuple(k for k, a in fields.items() if _container(a)))
    NUMERIC_FIELDS[cls] = spec
    return spec


# ---- derived gains --------------------------------------------------------------------------

def square(x: float) -> float:
    """``x²``; ``inf`` where Python's float power would raise ``OverflowError``."""
    try:
        return x**2
    except OverflowError:
        return math.inf


def inv_square(x: float) -> float:
    """``1/x²`` as IEEE arithmetic gives it (Python raises on the overflow of ``x²`` and
    on the division when ``x²`` underflows to 0)."""
    try:
        return 1.0 / x**2
    except OverflowError:
        return 0.0
    except ZeroDivisionError:
        return math.inf


# ---- messages ---------------------------------------------------------------------------------

_BARE_KEY = re.compile(r"[A-Za-z0-9_\-]+")


def key_part(key: Any) -> str:
    """``key`` as shown in a dotted path: as is when it is a bare TOML key, else quoted
    with escapes (a key may hold dots, spaces or line breaks)."""
    key = str(key)
    if _BARE_KEY.fullmatch(key):
        return key
    return json.dumps(key, ensure_ascii=False).replace("\u2028", "\\u2028").replace(
        "\u2029", "\\u2029").replace("\x85", "\\u0085")


def shown(value: Any) -> str:
    """A value in a message: ``{...}`` for a table, ``nan``/``inf`` bare, else its repr."""
    if isinstance(value, dict):
        return "{...}"
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return brief(repr(value))


def brief(text: str) -> str:
    """``text`` on one line and at most 200 characters."""
    text = text.replace("\n", "\\n")
    return text if len(text) <= 200 else text[:197] + "..."
