"""A small TOML writer for scenario mappings (the standard library only reads TOML).

:func:`dumps` writes a mapping of strings, numbers, booleans, lists and nested mappings:
nested mappings become ``[tables]``, lists of mappings ``[[arrays of tables]]``, other lists
inline arrays.  ``None`` values are left out (TOML has no null).  Floats are written with
``repr``, which reads back as the same float, so ``tomllib.loads(dumps(d)) == d`` for such
mappings (tuples read back as lists).  :func:`scenario_toml` writes a validated scenario with
every default filled in and each derived value marked by a comment.
"""

from __future__ import annotations

import math
import re
from typing import Any, Mapping

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_ESCAPES = {"\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r", '"': '\\"',
            "\\": "\\\\"}


def _key(k: str) -> str:
    k = str(k)
    return k if _BARE_KEY.fullmatch(k) else _string(k)


def _string(s: str) -> str:
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, Mapping):
        items = [f"{_key(k)} = {_value(x)}" for k, x in v.items() if x is not None]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    if isinstance(v, (list, tuple)):
        if any(x is None for x in v):
            raise ValueError("TOML arrays cannot hold None")
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write a {type(v).__name__} as TOML")


def value(v: Any) -> str:
    """TOML text of one value (inline tables and arrays; floats as TOML spells them)."""
    return _value(v)


def string(s: str) -> str:
    """``s`` as a TOML basic string, every control character escaped."""
    return _string(s)


def _is_table(v: Any) -> bool:
    return isinstance(v, Mapping) and len(v) > 0


def _is_table_array(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(isinstance(x, Mapping)
                                                               for x in v)


def dumps(data: Mapping[str, Any], comments: Mapping[tuple, str] | None = None) -> str:
    """TOML text of ``data``.

    Parameters
    ----------
    data : mapping
        String keys; values as described in the module docstring.
    comments : mapping, optional
        ``path -> text`` written as ``# text`` after the value at ``path``, a tuple of keys
        and list positions (``("controllers", 0, "nlsef", "h1")``).
    """
    lines: list[str] = []
    _table(lines, (), (), data, comments or {})
    while lines and not lines[-1]:
        lines.pop()
    return "\n".join(lines) + "\n"


def _table(lines: list[str], path: tuple, names: tuple, table: Mapping, comments) -> None:
    subtables = []
    for k, v in table.items():
        if v is None:
            continue
        if _is_table(v) or _is_table_array(v):
            subtables.append((k, v))
            continue
        line = f"{_key(k)} = {_value(v)}"
        note = comments.get(path + (k,))
        lines.append(line + (f"  # {note}" if note else ""))
    for k, v in subtables:
        header = ".".join(_key(n) for n in names + (k,))
        if _is_table(v):
            lines += ["", f"[{header}]"]
            _table(lines, path + (k,), names + (k,), v, comments)
        else:
            for i, item in enumerate(v):
                lines += ["", f"[[{header}]]"]
                _table(lines, path + (k, i), names + (k,), item, comments)


def scenario_toml(scn) -> str:
    """The validated scenario ``scn`` as TOML, every default filled in.

    Values derived from others carry a comment with their formula.  Loading the text again
    gives the same scenario (every value then counts as given).
    """
    comments: dict[tuple, str] = {}
    for i, c in enumerate(getattr(scn, "controllers", [])):
        for field, (formula, _) in c.derived().items():
            comments[("controllers", i) + tuple(field.split("."))] = f"derived: {formula}"
    head = (f"# scenario {scn.name!r} as it runs: every default filled in; 'derived' marks a "
            "value computed from others\n")
    return head + dumps(scn.model_dump(exclude_none=True), comments)
