"""TOML out: a small writer for scenario mappings, and the user's own file with tuned
values in place (:func:`write_tuned`, through tomlkit, which keeps comments and layout).

:func:`dumps` writes a mapping of strings, numbers, booleans, lists and nested mappings:
nested mappings become ``[tables]``, lists of mappings ``[[arrays of tables]]``, other lists
inline arrays.  ``None`` values are left out (TOML has no null).  Floats are written with
``repr``, which reads back as the same float, so ``tomllib.loads(dumps(d)) == d`` for such
mappings (tuples read back as lists).  :func:`scenario_toml` writes a validated scenario with
every default filled in and each derived value marked by a comment.
"""

from __future__ import annotations

import math
import numbers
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


def dumps(data: Mapping[str, Any], comments: Mapping[tuple, str] | None = None,
          commented: set[tuple] | frozenset = frozenset()) -> str:
    """TOML text of ``data``.

    Parameters
    ----------
    data : mapping
        String keys; values as described in the module docstring.
    comments : mapping, optional
        ``path -> text`` written as ``# text`` after the value at ``path``, a tuple of keys
        and list positions (``("controllers", 0, "nlsef", "h1")``).
    commented : set of paths, optional
        Values written as comments (``# key = value``), shown but not set when the text is
        read again.
    """
    lines: list[str] = []
    _table(lines, (), (), data, comments or {}, commented)
    while lines and not lines[-1]:
        lines.pop()
    return "\n".join(lines) + "\n"


def _table(lines: list[str], path: tuple, names: tuple, table: Mapping, comments,
           commented=frozenset()) -> None:
    subtables = []
    for k, v in table.items():
        if v is None:
            continue
        if _is_table(v) or _is_table_array(v):
            subtables.append((k, v))
            continue
        line = f"{_key(k)} = {_value(v)}"
        if path + (k,) in commented:
            line = "# " + line
        note = comments.get(path + (k,))
        lines.append(line + (f"  # {note}" if note else ""))
    for k, v in subtables:
        header = ".".join(_key(n) for n in names + (k,))
        if _is_table(v):
            lines += ["", f"[{header}]"]
            _table(lines, path + (k,), names + (k,), v, comments, commented)
        else:
            for i, item in enumerate(v):
                lines += ["", f"[[{header}]]"]
                _table(lines, path + (k, i), names + (k,), item, comments, commented)


def scenario_toml(scn) -> str:
    """The validated scenario ``scn`` as TOML, every default filled in.

    Values derived from others are written as comments with their formula
    (``# kp = 0.09  # derived: nlsef.omega_c^2``): shown, but derived again when the text is
    read, so that changing their source (``--set``, tuning) changes them too.  Tables the
    controller's structure does not use are left out.  Loading the text again gives the
    same scenario, and every value written as a value then counts as given.
    """
    comments: dict[tuple, str] = {}
    commented: set[tuple] = set()
    data = scn.model_dump(exclude_none=True)
    if data.get("expected_status") == {}:
        del data["expected_status"]       # the default, and an empty table says nothing
    for i, c in enumerate(getattr(scn, "controllers", [])):
        for t in c.unused_tables():
            data["controllers"][i].pop(t, None)
        for field, (formula, _) in c.derived().items():
            path = ("controllers", i) + tuple(field.split("."))
            comments[path] = f"derived: {formula}"
            commented.add(path)
    head = (f"# scenario {scn.name!r} as it runs: every default filled in; a value derived "
            "from others is shown as a comment ('derived') and computed again when read\n")
    return head + dumps(data, comments, commented)


# ---- the user's own file, with tuned values in place ------------------------------------

#: first words of the comment lines :func:`tuned_text` puts at the top of a tuned file (an
#: earlier such head is replaced, not stacked, when the file is tuned again)
TUNED_HEAD = "# tuned by tdeadrc"


def _source_text(source) -> tuple[str, list[str], Any]:
    """The TOML text behind ``source``, the ``--set`` overrides it was loaded with and the
    folder of its file (``None`` for a shipped or a Python-built scenario)."""
    from pathlib import Path

    from .config import ConfigError, Scenario
    from .load import _shipped_text, shipped_names

    overrides: list[str] = []
    if isinstance(source, Scenario):
        origin = source.source
        if origin is None:
            # built in Python: its given values are all there is (none derived)
            import tomlkit

            return tomlkit.dumps(_plain(source.given())), [], None
        source, overrides = origin[0], list(origin[1])
    src = str(source)
    if src in shipped_names():       # as read_raw reads it
        return _shipped_text(src), overrides, None
    path = Path(src)
    if not path.is_file():
        raise ConfigError(f"scenario {src!r}: no such file, and not a shipped scenario")
    return path.read_text("utf-8"), overrides, path.resolve().parent


def _plain(v: Any) -> Any:
    # tuples -> lists, None left out: what TOML can hold
    if isinstance(v, Mapping):
        return {k: _plain(x) for k, x in v.items() if x is not None}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _tk_set(doc, path: str, value: Any) -> None:
    """Set dotted ``path`` (as :func:`tdeadrc.scenario.load.set_path` reads it) in a tomlkit
    document, keeping every other line, comment and the layout as they are."""
    import tomlkit

    from .config import ConfigError
    from .load import list_index

    keys = [k for k in path.split(".") if k]
    if not keys:
        raise ConfigError(f"{path!r}: empty key path")
    node = doc
    for i, key in enumerate(keys[:-1]):
        if isinstance(node, list):
            node = node[list_index(node, key, f"{'.'.join(keys[: i + 1])!r}")]
            continue
        if key not in node:
            # a new block of a controller written inline stays inline; else a table
            node[key] = tomlkit.inline_table() if i == len(keys) - 2 else tomlkit.table()
        node = node[key]
    last = keys[-1]
    if isinstance(node, list):
        node[list_index(node, last, repr(path))] = value
    else:
        node[last] = value


def tuned_text(source, changes: Mapping[str, Any], header: str | None = None,
               dest_dir=None) -> str:
    """The scenario text of ``source`` with only ``changes`` applied.

    Parameters
    ----------
    source : str, Path or Scenario
        The user's TOML file, a shipped scenario name, or a loaded scenario (its file and
        ``--set`` overrides are used when it was loaded from one; a scenario built in
        Python is written from its given values).
    changes : mapping
        Dotted path (``"controllers.LADRC.nlsef.omega_c"``, as ``--set`` takes it) → value.
        The source's own ``--set`` overrides are applied first.
    header : str, optional
        Comment lines put at the top (each prefixed ``# `` if it is not); an earlier
        header of a tuned file is replaced.
    dest_dir : path, optional
        Folder the text will be written to: a reference CSV given relative to the source
        file is then written as the absolute path it names, so the new file finds it.

    Returns
    -------
    str
        The source's text with its comments, key order and layout kept and only the
        changed keys rewritten.  Derived values are not written (they derive again from
        the new values when the file is read).  The text is checked to validate.

    Raises
    ------
    ConfigError
        ``source`` cannot be read, a path does not exist in it, or the result does not
        validate (one line naming the key).
    """
    import tomlkit

    from .config import validate_scenario
    from .load import parse_value

    text, overrides, base_dir = _source_text(source)
    lines = text.splitlines(keepends=True)
    while lines and lines[0].startswith(TUNED_HEAD):
        lines.pop(0)
        while lines and lines[0].startswith("#   "):
            lines.pop(0)
    doc = tomlkit.parse("".join(lines))
    for ov in overrides:
        path, _, value = ov.partition("=")
        _tk_set(doc, path.strip(), parse_value(value.strip()))
    ref = doc.get("reference")
    if base_dir is not None and dest_dir is not None and isinstance(ref, Mapping) and \
            isinstance(ref.get("file"), str):
        from pathlib import Path

        f = Path(str(ref["file"])).expanduser()
        if not f.is_absolute() and Path(dest_dir).resolve() != base_dir:
            ref["file"] = str(base_dir / f)
    for path, value in changes.items():
        if isinstance(value, numbers.Real) and not isinstance(value, (bool, int)):
            value = float(value)          # numpy floats from a search, as TOML floats
        _tk_set(doc, path, value)
    out = tomlkit.dumps(doc)
    if header:
        head = "".join((ln if ln.startswith("#") else f"# {ln}") + "\n"
                       for ln in header.splitlines())
        out = head + out
    import tomllib
    from pathlib import Path

    data = tomllib.loads(out)
    ref = data.get("reference")
    if base_dir is not None and isinstance(ref, dict) and isinstance(ref.get("file"), str):
        # as read_raw reads it: a reference CSV is relative to the scenario file
        f = Path(ref["file"]).expanduser()
        if not f.is_absolute():
            ref["file"] = str(base_dir / f)
    validate_scenario(data, "tuned scenario", warn=False)
    return out


def write_tuned(source, changes: Mapping[str, Any], path, header: str | None = None):
    """Write :func:`tuned_text` of ``source`` with ``changes`` to ``path`` (atomically).

    This is how ``tdeadrc tune`` writes ``tuned.toml``: the user's own file with the tuned
    keys changed and nothing else.  Returns the path written.
    """
    from ..output.files import write_text

    from pathlib import Path

    return write_text(path, tuned_text(source, changes, header, Path(path).parent))
