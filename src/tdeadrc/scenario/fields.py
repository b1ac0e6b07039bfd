"""Names of the numeric configuration fields that batches, tuning and sweeps vary.

A *field* is a dotted path into a scenario.  Three forms are accepted:

* a path relative to the controller under study, starting with one of its blocks
  (``nlsef.c``, ``law.g0``, ``eso.b0``, ``tde.eta``, ``espo.omega_e`` …);
* a scenario path (``plant.output_delay``, ``hysteresis.gamma``,
  ``disturbance.eq26.square_amplitude``, ``disturbance.input.0.amplitude`` …);
* an explicit controller path ``controllers.NAME.block.field`` (``NAME`` is the
  controller's name or structure, or its index), which changes that controller only.

Short aliases cover the paper's six tuned gains and the usual study variables
(:data:`ALIASES`).  :func:`resolve_field` checks a name against a validated scenario and
refuses, with a message naming it, anything that is not a numeric field.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, get_args

from pydantic import BaseModel

from .config import ConfigError, Controller, Scenario
from .errors import suggest
from .load import list_index

#: short names → dotted field paths (the paper's six GA-tuned gains first)
ALIASES: dict[str, str] = {
    "c": "nlsef.c",
    "h1": "nlsef.h1",
    "r": "nlsef.r",
    "g0": "law.g0",
    "b0": "eso.b0",
    "b0dc": "law.b0dc",
    "eta": "tde.eta",
    "L": "tde.L",
    "omega_e": "espo.omega_e",
    "omega_o": "eso.omega_o",
    "omega_c": "nlsef.omega_c",
    "tau_d": "eso.design_delay",
    "tau_s": "plant.output_delay",
    "gamma": "hysteresis.gamma",
    "alpha": "hysteresis.alpha",
    "beta": "hysteresis.beta",
}

_CONTROLLER_BLOCKS = tuple(k for k in Controller.model_fields if k not in ("name", "structure"))
_SCENARIO_KEYS = tuple(k for k in Scenario.model_fields if k != "controllers")


@dataclass(frozen=True)
class FieldRef:
    """A resolved numeric field.

    Attributes
    ----------
    name : str
        The name as the user gave it (alias or path); used for table columns.
    path : str
        The dotted path it stands for (aliases expanded).
    keys : tuple
        Concrete keys into the raw scenario mapping (list positions as ``int``).
    controller_block : tuple or None
        ``(block, field)`` when the field is a direct field of a block of the controller
        under study (the only fields the fast path of :mod:`tdeadrc.sim.batch` may patch).
    scenario_block : tuple or None
        ``(section..., field)`` for a scenario-level field (``("hysteresis", "gamma")``).
    integer : bool
        The field holds an integer (values are passed on as ``int``).
    """

    name: str
    path: str
    keys: tuple
    controller_block: tuple[str, str] | None
    scenario_block: tuple[str, ...] | None
    integer: bool


def _annotation_numeric(model: BaseModel, key: str) -> tuple[bool, bool]:
    """``(numeric, integer)`` for field ``key`` of ``model`` from its annotation."""
    ann = type(model).model_fields[key].annotation
    kinds = set()
    stack = [ann]
    while stack:
        a = stack.pop()
        args = get_args(a)
        if a in (int, float, bool):
            kinds.add(a)
        elif args:
            stack.extend(args)
    numeric = bool(kinds & {int, float}) and bool not in kinds
    return numeric, kinds == {int} or kinds == {int, type(None)}


def _list_index(items: list, key: str, where: str) -> int:
    return list_index(items, key, f"field {where!r}")


#: optional settings whose ``None`` means "off" rather than "not used by this structure":
#: a batch or a tuner may switch them on by giving them values
_OFF_WHEN_NONE = {("Saturation", "rate_max"), ("PID", "tt"), ("Smith", "filter_tf"),
                  ("Smith", "delay")}


def resolve_field(scn: Scenario, controller: Controller, name: str) -> FieldRef:
    """Check that ``name`` is a numeric field of ``scn`` / ``controller`` and locate it.

    Parameters
    ----------
    scn : Scenario
        Validated scenario.
    controller : Controller
        The controller under study (one of ``scn.controllers``); controller-relative
        paths refer to it.
    name : str
        Alias (:data:`ALIASES`) or dotted path.

    Raises
    ------
    ConfigError
        Unknown field, a path through a value, or a non-numeric field (a switch such as
        ``kind`` or ``enabled``); the message names the field.
    """
    path = ALIASES.get(name, name)
    parts = [p for p in path.split(".") if p]
    if not parts:
        raise ConfigError(f"field {name!r}: empty field name")
    ci = next(i for i, c in enumerate(scn.controllers) if c is controller)
    head = parts[0]
    node: Any
    if head in _CONTROLLER_BLOCKS:
        keys: list = ["controllers", ci]
        node = controller
        rest = parts
    elif head == "controllers":
        if len(parts) < 3:
            raise ConfigError(f"field {name!r}: expected controllers.NAME.block.field")
        j = _list_index(scn.controllers, parts[1], name)
        keys, node, rest = ["controllers", j], scn.controllers[j], parts[2:]
    elif head in _SCENARIO_KEYS:
        keys, node, rest = [], scn, parts
    else:
        known = sorted(ALIASES) + [f"{b}.…" for b in _CONTROLLER_BLOCKS + _SCENARIO_KEYS]
        hint = suggest(head, list(ALIASES) + list(_CONTROLLER_BLOCKS + _SCENARIO_KEYS)) \
            if len(parts) == 1 else suggest(head, _CONTROLLER_BLOCKS + _SCENARIO_KEYS)
        raise ConfigError(f"field {name!r}: unknown field{hint} (a field starts with one of: "
                          f"{', '.join(known)})")
    numeric = integer = False
    for depth, key in enumerate(rest):
        where = ".".join(rest[: depth + 1])
        if isinstance(node, BaseModel):
            if isinstance(node, Controller) and key in node.unused_tables():
                raise ConfigError(f"field {name!r} ({path}): not used by controller "
                                  f"{node.name!r} (structure {node.structure}: table "
                                  f"{key!r} is not part of it)")
            if key not in type(node).model_fields:
                raise ConfigError(f"field {name!r}: {where!r} is not a configuration field"
                                  f"{suggest(key, type(node).model_fields)} (fields here: "
                                  f"{', '.join(type(node).model_fields)})")
            numeric, integer = _annotation_numeric(node, key)
            keys.append(key)
            parent = type(node).__name__
            node = getattr(node, key)
            if node is None and keys[:1] == ["controllers"] and \
                    (parent, key) not in _OFF_WHEN_NONE:
                c = scn.controllers[keys[1]]
                raise ConfigError(f"field {name!r} ({path}): not used by controller "
                                  f"{c.name!r} (structure {c.structure}, as configured); "
                                  "a field can be varied only where it is in force")
        elif isinstance(node, (list, tuple)):
            i = _list_index(list(node), key, name)
            keys.append(i)
            node = node[i]
            numeric = isinstance(node, (int, float)) and not isinstance(node, bool)
            integer = isinstance(node, int) and not isinstance(node, bool)
        elif isinstance(node, dict):
            if key not in node:
                raise ConfigError(f"field {name!r}: no key {key!r}{suggest(key, node)} "
                                  f"(have {sorted(node)})")
            keys.append(key)
            node = node[key]
            numeric = isinstance(node, (int, float, tuple, list)) and not isinstance(node, bool)
            integer = False
        else:
            raise ConfigError(f"field {name!r}: {'.'.join(rest[:depth])!r} is a value, "
                              "not a table")
    if isinstance(node, (BaseModel, dict, list, tuple)) or not numeric:
        raise ConfigError(f"field {name!r} ({path!r}): not a numeric field")
    cblock = None
    sblock = None
    if keys[:2] == ["controllers", ci] and len(keys) == 4 and isinstance(keys[3], str):
        cblock = (keys[2], keys[3])
    if keys and keys[0] != "controllers" and all(isinstance(k, str) for k in keys):
        sblock = tuple(keys)
    return FieldRef(name, path, tuple(keys), cblock, sblock, integer)


def set_raw(data: dict, keys: tuple, value: Any) -> dict:
    """A copy of the raw mapping ``data`` with ``keys`` set to ``value``.

    Only the containers along the path are copied, so preparing thousands of variants
    of one scenario costs little; ``data`` itself is not modified.  A table missing from
    ``data`` (a scenario as given leaves out the tables it takes as they are) is created.
    """
    root = dict(data)
    node: Any = root
    for i, key in enumerate(keys[:-1]):
        child = node.get(key) if isinstance(node, dict) else node[key]
        if child is None:
            child = {}
        child = dict(child) if isinstance(child, dict) else list(child)
        node[key] = child
        node = child
    node[keys[-1]] = value
    return root
