"""Scenarios as data: TOML files, the shipped paper experiments, and ``--set`` overrides.

A scenario file is a TOML document that validates as :class:`tdeadrc.scenario.config.Scenario`.
The experiments of the paper ship inside the package (``paper-4.1`` … ``paper-4.6``,
``paper-fig1``); anywhere a file is accepted, one of these names is accepted too.
"""

from __future__ import annotations

import copy
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Iterable

from .config import ConfigError, HysteresisLoop, Scenario, plant_table, validate_scenario

_PACKAGE_DIR = "shipped"


def shipped_names() -> list[str]:
    """Names of the scenarios shipped with the package, sorted."""
    root = resources.files("tdeadrc.scenario").joinpath(_PACKAGE_DIR)
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def _shipped_text(name: str) -> str:
    return resources.files("tdeadrc.scenario").joinpath(_PACKAGE_DIR, f"{name}.toml").read_text("utf-8")


def read_raw(source: str | Path) -> tuple[dict, str]:
    """Raw mapping of a scenario file or shipped name, and a label for messages."""
    src = str(source)
    if src in shipped_names():
        text, label = _shipped_text(src), src
    else:
        path = Path(src)
        if not path.is_file():
            from .errors import suggest

            raise ConfigError(f"scenario {src!r}: no such file, and not a shipped scenario"
                              f"{suggest(src, shipped_names())} (shipped: "
                              f"{', '.join(shipped_names())})")
        label = str(path)
        if not label.isprintable():
            label = repr(label)         # one line, whatever the file is called
        try:
            text = path.read_text("utf-8")
        except UnicodeDecodeError as e:
            raise ConfigError(f"scenario {label!r}: not UTF-8 text (byte {e.object[e.start]:#04x} "
                              f"at offset {e.start}); save the file as UTF-8") from None
        except (OSError, ValueError) as e:
            raise ConfigError(f"scenario {label!r}: cannot be read ({e.strerror or e})"
                              ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"invalid scenario {label}: TOML syntax error: "
                          f"{str(e).splitlines()[0]}") from None
    except RecursionError:
        raise ConfigError(f"invalid scenario {label}: values nested too deeply") from None
    ref = data.get("reference")
    if src not in shipped_names() and isinstance(ref, dict) and isinstance(ref.get("file"), str):
        # a reference table's CSV path is relative to the scenario file, not the cwd
        f = Path(ref["file"]).expanduser()
        if not f.is_absolute():
            ref["file"] = str(Path(src).resolve().parent / f)
    return data, label


def parse_value(text: str) -> Any:
    """A ``--set`` value: any TOML value (``0.2``, ``true``, ``[1, 2]``, ``"x"``), else a string."""
    try:
        doc = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:
        raise ConfigError(f"--set value {text[:40]!r}...: nested too deeply") from None
    # a value with a line break could define further keys; it is then text, not TOML
    return doc["v"] if set(doc) == {"v"} else text


def apply_override(data: dict, assignment: str) -> None:
    """Apply ``key.path=value`` (a ``--set`` argument) to a raw scenario mapping, in place.

    The value is parsed by :func:`parse_value`; the path as in :func:`set_path`.
    """
    if "=" not in assignment:
        raise ConfigError(f"--set {assignment!r}: expected key.path=value")
    path, _, value = assignment.partition("=")
    set_path(data, path.strip(), parse_value(value.strip()))


def set_path(data: dict, path: str, value: Any) -> None:
    """Set the field at dotted ``path`` of a raw scenario mapping to ``value``, in place.

    A path segment that meets a list selects an element by index or, for lists of tables
    such as ``controllers``, by the element's ``name`` or ``structure``:
    ``controllers.TDE-ADRC.tde.eta``.  Missing tables are created, so a misspelt key
    reaches validation and is reported there as unknown.

    The segment ``+`` appends to a list (created if missing): as the last segment it appends
    ``value`` (``disturbance.input.+={kind="step", amplitude=0.1}``), elsewhere a new empty
    table whose fields the rest of the path sets (``disturbance.input.+.kind=step``); the
    element just appended is then ``-1`` (``disturbance.input.-1.amplitude=0.1``).
    """
    keys = [k for k in path.split(".") if k]
    if not keys:
        raise ConfigError(f"--set {path!r}: empty key path")
    node: Any = data
    for i, key in enumerate(keys[:-1]):
        node = _child(node, key, keys[: i + 1], create=True,
                      new=[] if keys[i + 1] == APPEND else None)
    last = keys[-1]
    if last == APPEND:
        if not isinstance(node, list):
            raise ConfigError(f"--set {path}: '+' appends to a list, and "
                              f"{keys[-2] if len(keys) > 1 else '(top level)'!r} is not one")
        node.append(value)
    elif isinstance(node, list):
        node[_index(node, last, keys)] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise ConfigError(f"--set {path!r}: {keys[-2]!r} is a value, not a table")


def list_index(items: list, key: str, where: str) -> int:
    """Position of ``key`` in a list of tables: an index, or an element's name/structure.

    Works on raw mappings and on validated models alike.  ``where`` names the path for
    the error message.
    """
    if key.lstrip("-").isdigit():
        i = int(key)
        if -len(items) <= i < len(items):
            return i % len(items)
    names = []
    for i, item in enumerate(items):
        get = item.get if isinstance(item, dict) else (lambda k, it=item: getattr(it, k, None))
        if key in (get("name"), get("structure")):
            return i
        names += [get("name"), get("structure")]
    from .errors import suggest

    names = [n for n in dict.fromkeys(names) if isinstance(n, str)]
    have = f": have {', '.join(names)}" if names else ""
    raise ConfigError(f"{where}: no element {key!r} in this list ({len(items)} elements"
                      f"{have}){suggest(key, names)}")


def _index(lst: list, key: str, keys: list[str]) -> int:
    return list_index(lst, key, f"--set {'.'.join(keys)!r}")


#: the ``--set`` path segment that appends to a list
APPEND = "+"


def _child(node: Any, key: str, keys: list[str], create: bool, new: Any = None) -> Any:
    """The element ``key`` of ``node``; a missing one is created as ``new`` (default ``{}``)."""
    if isinstance(node, list):
        if key == APPEND:
            node.append({})
            return node[-1]
        return node[_index(node, key, keys)]
    if not isinstance(node, dict):
        raise ConfigError(f"--set {'.'.join(keys)!r}: {keys[-2] if len(keys) > 1 else key!r} "
                          "is a value, not a table")
    if key == APPEND:
        raise ConfigError(f"--set {'.'.join(keys)}: '+' appends to a list, and "
                          f"{keys[-2] if len(keys) > 1 else '(top level)'!r} is not one")
    if key not in node and create:
        node[key] = {} if new is None else new
    return node[key]


def load_scenario(source: str | Path | dict | Scenario | HysteresisLoop,
                  overrides: str | Iterable[str] = ()) -> Scenario | HysteresisLoop:
    """Load, override and validate a scenario.

    Parameters
    ----------
    source : str, Path, dict, Scenario or HysteresisLoop
        A TOML file, a shipped scenario name (``paper-4.1`` …), a raw mapping, or an
        already validated scenario.  A mapping's ``"plant"`` may be a plant object instead of
        a table: a SISO ``control.TransferFunction``/``StateSpace`` (no delay), an
        ``LTIPlant`` (``LTIPlant.from_control(sys, output_delay=0.5)`` carries delays) or a
        ``NonlinearPlant`` (see :func:`tdeadrc.scenario.config.plant_table`).  A validated one is returned as it is when there are no
        overrides; with overrides, a new scenario is validated from the values it was given
        (:meth:`Scenario.given`), so that defaults derived from an overridden field are
        derived again, as for a file.
    overrides : str or iterable of str
        ``key.path=value`` assignments applied before validation; one string is one
        assignment.

    Raises
    ------
    ConfigError
        With one line per problem, naming the key, the value and the rule.
    """
    if isinstance(overrides, str):
        overrides = [overrides]
    overrides = list(overrides)
    for ov in overrides:
        if not isinstance(ov, str):
            raise ConfigError(f"overrides: {ov!r} is not a 'key.path=value' string")
    origin = None
    if isinstance(source, (Scenario, HysteresisLoop)):
        if not overrides:
            return source
        data, label = source.model_dump(exclude_unset=True), source.name
        prev = getattr(source, "source", None)
        if prev is not None:
            origin = (prev[0], tuple(prev[1]) + tuple(overrides))
    elif isinstance(source, dict):
        plant = plant_table(source.get("plant"))
        data, label = copy.deepcopy({k: v for k, v in source.items()
                                     if not (k == "plant" and plant is not None)}), "(mapping)"
        if plant is not None:
            data["plant"] = plant
    elif not isinstance(source, (str, Path)):
        raise ConfigError(f"scenario {source!r}: expected a file name, a shipped scenario "
                          "name, a mapping or a Scenario")
    else:
        data, label = read_raw(source)
        src = str(source)
        origin = (src if src in shipped_names() else str(Path(src).resolve()),
                  tuple(overrides))
    for ov in overrides:
        apply_override(data, ov)
    scn = validate_scenario(data, label)
    if origin is not None and isinstance(scn, Scenario):
        scn._set_source(origin)
    return scn


def describe_shipped() -> list[tuple[str, str]]:
    """``(name, one-line description)`` of each shipped scenario."""
    out = []
    for name in shipped_names():
        data = tomllib.loads(_shipped_text(name))
        out.append((name, str(data.get("description", "")).strip().splitlines()[0]
                    if data.get("description") else ""))
    return out


def with_values(scn: Scenario, assignments: dict[str, Any], warn: bool = False) -> Scenario:
    """A copy of ``scn`` with dotted-path fields set (validated like a file).

    ``assignments`` maps paths as accepted by :func:`set_path`
    (``"plant.output_delay"``, ``"controllers.TDE-ADRC.tde.eta"``) to values.  The fields
    are set in the scenario *as given* (:meth:`Scenario.given`), so every default derived
    from a changed field is derived again (a derived ``eso.design_delay`` follows a changed
    plant delay; an explicit one stays).  ``warn`` issues the checks' warnings.
    """
    data = scn.given()
    for path, value in assignments.items():
        set_path(data, path, value)
    return validate_scenario(data, scn.name, warn=warn)
