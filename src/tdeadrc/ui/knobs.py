"""The tunable fields of a controller, each with its bounds from the scenario schema.

A *knob* is one numeric field of a controller block that is in force for the controller's
structure (``nlsef.omega_c``, ``eso.b0``, ``pid.ki`` …).  Its hard bounds are the ones the
pydantic schema of :mod:`tdeadrc.scenario.config` states (``PositiveFloat``: ``> 0``;
``Field(gt=0, le=2)`` …); its slider range is a decade either side of the configured value
(log scale) for a positive field, or a span around it (linear scale) otherwise, clipped to
the hard bounds.  Whether a typed value is acceptable is decided by validating the whole
scenario (:func:`tdeadrc.load_scenario`), so cross-field rules (``u_min < u_max``, a gain
that contradicts a given bandwidth) are checked exactly as the CLI checks them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any, get_args, get_origin

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from ..scenario.config import ConfigError, Controller, Scenario
from ..scenario.fields import resolve_field

#: ADRC blocks and when they are in force
_ADRC_BLOCKS = ("td", "nlsef", "eso", "law", "espo", "tde", "saturation")
_PID_BLOCKS = ("pid", "smith", "saturation")
#: decades either side of the value on a log-scale slider
DECADES = 1.0


@dataclass(frozen=True)
class Knob:
    """One tunable field of the controller under study.

    Attributes
    ----------
    path : str
        Path relative to the controller (``"nlsef.omega_c"``); the control's accessible
        name on the page.
    value : float
        Value in force in the loaded scenario.
    low, high : float or None
        Hard bounds of the schema (``None``: unbounded).
    low_open, high_open : bool
        The bound itself is excluded (``gt``/``lt``) rather than included.
    log : bool
        The slider moves on a logarithmic scale.
    start, end : float
        Slider range.
    integer : bool
        The field holds a whole number.
    derived : str or None
        How the value is derived from others (then it is shown, not set).
    description : str
        The schema's description of the field.
    """

    path: str
    value: float
    low: float | None
    high: float | None
    low_open: bool
    high_open: bool
    log: bool
    start: float
    end: float
    integer: bool
    derived: str | None
    description: str

    def check(self, value: float) -> str | None:
        """The schema rule ``value`` breaks, in words, or ``None``."""
        if not math.isfinite(value):
            return f"{value!r} is not a finite number"
        if self.integer and value != int(value):
            return f"{value!r}: must be a whole number"
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return f"{value!r}: must be {'>' if self.low_open else '>='} {self.low:g}"
        if self.high is not None and (value > self.high or
                                      (self.high_open and value == self.high)):
            return f"{value!r}: must be {'<' if self.high_open else '<='} {self.high:g}"
        return None


def _bounds(info: FieldInfo) -> tuple[float | None, bool, float | None, bool, bool]:
    """``(low, low_open, high, high_open, integer)`` of a field from its schema."""
    low = high = None
    low_open = high_open = False
    kinds: set = set()
    stack: list[Any] = [info, info.annotation]
    while stack:
        a = stack.pop()
        if isinstance(a, FieldInfo):
            stack.extend(a.metadata)
            continue
        for name, is_low, is_open in (("gt", True, True), ("ge", True, False),
                                      ("lt", False, True), ("le", False, False)):
            b = getattr(a, name, None)
            if isinstance(b, (int, float)) and not isinstance(b, bool) and not isinstance(a, type):
                if is_low:
                    low, low_open = float(b), is_open
                else:
                    high, high_open = float(b), is_open
        if a in (int, float, bool):
            kinds.add(a)
        if get_origin(a) is Annotated:
            args = get_args(a)
            stack.append(args[0])
            stack.extend(args[1:])
        elif get_args(a):
            stack.extend(get_args(a))
    return low, low_open, high, high_open, kinds == {int}


def _slider(value: float, low: float | None, high: float | None, low_open: bool
            ) -> tuple[bool, float, float]:
    """``(log, start, end)`` of the slider for a field at ``value``."""
    if value > 0 and low is not None and low >= 0:
        start, end = value / 10 ** DECADES, value * 10 ** DECADES
        if high is not None and end > high:
            end = high
        return True, start, end
    span = 2.0 * abs(value) if value != 0 else 1.0
    start, end = value - span, value + span
    if low is not None and start < low:
        start = low
    if high is not None and end > high:
        end = high
    if low is not None and low >= 0 and value == 0:
        start, end = low, max(1.0, low + 1.0)
    return False, start, end


def blocks_in_force(ctrl: Controller) -> list[str]:
    """The blocks of ``ctrl`` its structure uses, as configured."""
    names = _PID_BLOCKS if ctrl.is_pid else _ADRC_BLOCKS
    out = []
    for b in names:
        block = getattr(ctrl, b)
        if block is None:
            continue
        if b == "smith" and not ctrl.uses_smith:
            continue
        if b == "td" and block.kind == "none":
            continue
        if b == "law" and block.kind != "paper":
            continue
        if b == "saturation" and not block.enabled:
            continue
        out.append(b)
    return out


def knobs(scn: Scenario, controller: str | Controller) -> list[Knob]:
    """Every tunable field of ``controller`` in ``scn``, in block order.

    A field is tunable when it is numeric (not a switch), in force (not ``None``) and
    accepted by :func:`tdeadrc.scenario.fields.resolve_field` (the check batches and
    tuning apply).  Derived fields are listed with :attr:`Knob.derived` set.
    """
    ctrl = controller if isinstance(controller, Controller) else scn.controller(controller)
    derived = ctrl.derived()
    out: list[Knob] = []
    entries: list[tuple[str, BaseModel | None, str]] = [
        (b, getattr(ctrl, b), f) for b in blocks_in_force(ctrl)
        for f in type(getattr(ctrl, b)).model_fields]
    entries.append(("", None, "sample_time"))
    for block, model, name in entries:
        path = f"{block}.{name}" if block else name
        value = getattr(model if model is not None else ctrl, name)
        if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        try:
            resolve_field(scn, ctrl, path)
        except ConfigError:
            continue
        info = type(model if model is not None else ctrl).model_fields[name]
        low, low_open, high, high_open, integer = _bounds(info)
        log, start, end = _slider(float(value), low, high, low_open)
        d = derived.get(path)
        out.append(Knob(path, float(value), low, high, low_open, high_open, log, start, end,
                        integer, None if d is None else d[0], info.description or ""))
    return out


#: significant digits a knob shows of a value it computed (a derived gain, a bandwidth the
#: design knobs set); the design keeps the value itself, and a typed value is shown as typed
SHOWN_DIGITS = 6


def shown(value: float, typed: bool = False) -> str:
    """``value`` as a knob's text box shows it.

    A typed value (``typed``) or one that :data:`SHOWN_DIGITS` significant digits hold
    exactly is shown exactly (its ``repr``: ``5.5``, ``11.0``, ``1.2345678``); any other
    to :data:`SHOWN_DIGITS` significant digits (``1.633519882076`` as ``1.63352``).  Display
    only: the scenario and the ``--set`` line keep the value itself.
    """
    v = float(value)
    short = f"{v:.{SHOWN_DIGITS}g}"
    return repr(v) if typed or not math.isfinite(v) or float(short) == v else short


def parse_number(text: str) -> float:
    """A typed value as a float; raises ``ValueError`` naming the text."""
    t = str(text).strip()
    try:
        v = float(t)
    except ValueError:
        raise ValueError(f"{t!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{t!r} is not a finite number")
    return v


__all__ = ["SHOWN_DIGITS", "Knob", "blocks_in_force", "knobs", "parse_number", "shown"]
