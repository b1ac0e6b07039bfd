"""Objective expressions, constraints and margin indices for tuning.

An *objective* is an expression over index names, in the safe grammar of
:func:`tdeadrc.plants.expressions.parse_expression` (numbers, ``+ - * / ^``, ``abs``,
``max``, ``log`` …; no ``eval``): ``"itae"``, ``"itae + 0.01*tv_u"``,
``"max(itae, 0.05) + 1e-3*int_u2"``.  A *constraint* is ``EXPR OP EXPR`` with ``OP`` one
of ``<= >= < >``: ``"delay_margin >= 0.05"``, ``"peak_u <= 2"``.

Index names
-----------
* time-domain indices of the batch (:attr:`tdeadrc.sim.batch.BatchResult.metric_names`):
  ``itae, iae, ise, rise_time, settling_time``, the scenario's overshoot windows and the
  control effort ``peak_u, tv_u, int_u2, sat_time`` of the signal the plant receives
  (``u_sat``, after the limits) and ``peak_u_cmd, tv_u_cmd, int_u2_cmd`` of the command
  before them (:data:`tdeadrc.sim.loop.EFFORT_METRICS`);
* margins of the exact-delay linearisation on the model matching the simulated controller
  (:func:`margin_values`, loop broken at the plant input): :data:`MARGIN_METRICS` ``gain_margin_db`` [dB],
  ``phase_margin`` [deg] and ``delay_margin`` [s] (also spelled ``phase_margin_deg``,
  ``delay_margin_s``).  A loop whose closed loop is not stable by the Nyquist count (or
  whose verdict is undetermined) has no margins: they are ``NaN`` and every expression using
  them is undefined, so the candidate does not count.

Margins cost about 0.06–0.1 s per evaluation (a frequency sweep of the linearised loop),
against about a millisecond per simulated run; :mod:`tdeadrc.studies.tune` therefore asks
for them only where they decide something (see there).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from ..scenario.config import ConfigError

if TYPE_CHECKING:  # only for annotations: studies may import sim, this keeps it light
    from ..sim.batch import BatchResult

#: margin indices (and their other spellings) computed by :func:`margin_values`
MARGIN_METRICS = ("gain_margin_db", "phase_margin", "delay_margin")
MARGIN_ALIASES = {"phase_margin_deg": "phase_margin", "delay_margin_s": "delay_margin"}
MARGIN_NAMES = MARGIN_METRICS + tuple(MARGIN_ALIASES)

_OPS = ("<=", ">=", "<", ">")


def _parse(text: str, names: Sequence[str], key: str):
    from ..plants.expressions import ExpressionError, parse_expression

    if not isinstance(text, str):
        raise ConfigError(f"{key} = {text!r}: expected an index name, an expression such as "
                          "'itae + 0.05*overshoot' or a mapping {index: weight}")
    if not text.strip():
        raise ConfigError(f"{key}: empty expression")
    try:
        return parse_expression(text, list(names), key)
    except ExpressionError as e:
        if e.reason.startswith("unknown name") and e.token:
            import difflib

            near = difflib.get_close_matches(e.token, names, n=1)
            hint = f"; did you mean {near[0]}?" if near else ""
            raise ConfigError(f"{key} = {text.strip()!r}: unknown index {e.token!r}{hint} "
                              f"(have {', '.join(names)})") from None
        raise ConfigError(str(e)) from None


@dataclass
class Expression:
    """A parsed expression over index names, evaluated on columns of values."""

    text: str
    names: tuple[str, ...]          # the index names it uses, sorted
    _fn: object = None

    @classmethod
    def parse(cls, text: str, allowed: Sequence[str], key: str = "objective") -> "Expression":
        import sympy as sp

        expr = _parse(text, allowed, key)
        used = tuple(sorted(str(s) for s in expr.free_symbols))
        if not used:
            raise ConfigError(f"{key} = {text!r}: uses no index (have "
                              f"{', '.join(allowed)})")
        syms = [sp.Symbol(n, real=True) for n in used]
        # the printed code comes from the parsed sympy tree, never from the user's text
        fn = sp.lambdify(syms, expr, modules="numpy")
        return cls(text, used, fn)

    @property
    def uses_margins(self) -> bool:
        return any(n in MARGIN_NAMES for n in self.names)

    def __call__(self, values: Mapping[str, np.ndarray]) -> np.ndarray:
        """Evaluate on ``{name: array}`` (same shapes); ``NaN`` where undefined."""
        cols = [np.asarray(values[n], dtype=float) for n in self.names]
        with np.errstate(all="ignore"):
            out = np.asarray(self._fn(*cols), dtype=float)
        shape = np.broadcast_shapes(*(c.shape for c in cols))
        out = np.broadcast_to(out, shape).astype(float)
        return np.where(np.isfinite(out), out, np.nan)


@dataclass
class Constraint:
    """``lhs OP rhs``; :meth:`slack` is ``≥ 0`` where it holds."""

    text: str
    lhs: Expression
    op: str
    rhs: Expression | float

    @classmethod
    def parse(cls, text: str, allowed: Sequence[str]) -> "Constraint":
        key = f"--require {text!r}"
        m = None
        for op in _OPS:         # two-character operators first
            i = text.find(op)
            if i >= 0:
                m = (text[:i], op, text[i + len(op):])
                break
        if m is None or any(o in m[2] for o in _OPS):
            raise ConfigError(f"{key}: expected EXPRESSION OP VALUE with OP one of "
                              f"{' '.join(_OPS)}, e.g. 'delay_margin >= 0.05'")
        left, op, right = m
        lhs = Expression.parse(left, allowed, key)
        try:
            rhs: Expression | float = float(right)
            if not math.isfinite(rhs):
                raise ConfigError(f"{key}: the bound {right.strip()!r} is not finite")
        except ValueError:
            rhs = Expression.parse(right, allowed, key)
        return cls(text.strip(), lhs, op, rhs)

    @property
    def names(self) -> tuple[str, ...]:
        r = self.rhs.names if isinstance(self.rhs, Expression) else ()
        return tuple(sorted(set(self.lhs.names) | set(r)))

    @property
    def uses_margins(self) -> bool:
        return any(n in MARGIN_NAMES for n in self.names)

    def slack(self, values: Mapping[str, np.ndarray]) -> np.ndarray:
        """``rhs − lhs`` for ``<``/``<=``, ``lhs − rhs`` for ``>``/``>=`` (``NaN`` where
        undefined: the constraint does not hold there).  A strict inequality needs a slack
        ``> 0``, see :meth:`holds`."""
        a = self.lhs(values)
        b = self.rhs(values) if isinstance(self.rhs, Expression) else self.rhs
        return (b - a) if self.op in ("<", "<=") else (a - b)

    def holds(self, values: Mapping[str, np.ndarray]) -> np.ndarray:
        s = self.slack(values)
        with np.errstate(invalid="ignore"):
            return (s > 0) if self.op in ("<", ">") else (s >= 0)

    def scale(self) -> float:
        """A size for the violation (the bound, or 1)."""
        return max(abs(self.rhs), 1e-12) if isinstance(self.rhs, float) and self.rhs else 1.0


def parse_constraints(specs: Sequence[str] | str | None, allowed: Sequence[str]
                      ) -> list[Constraint]:
    if specs is None:
        return []
    if isinstance(specs, str):
        specs = [specs]
    return [Constraint.parse(s, allowed) for s in specs]


def margin_values(scn, controller: str) -> dict[str, float]:
    """Margins of ``controller`` in ``scn`` by the exact-delay linearisation (loop broken at
    the plant input) on the model that matches the simulated controller
    (:func:`tdeadrc.analysis.stability.analyse`, ``mode = "auto"``: sampled-data where the
    controller has a sampled element or the two models disagree), under every name of
    :data:`MARGIN_NAMES`; ``NaN`` for all unless the closed loop is stable by the Nyquist
    count.  ``gain_margin_db`` is the gain *increase* margin (the smallest positive one).
    Not confirmed by simulation here (that is done for the returned design).

    Raises :class:`~tdeadrc.analysis.linmodel.LinearizationError` or
    :class:`~tdeadrc.analysis.margins.MarginError` when the loop has no linearisation.
    """
    from ..analysis.headline import upward_gain_margin_db
    from ..analysis.stability import analyse

    m = analyse(scn, controller, discrete_check=False, small_signal=False,
                confirm=False, paper_style=False).margins
    if m.closed_loop_stable is not True:
        v = {n: math.nan for n in MARGIN_METRICS}
    else:
        dm = m.delay_margin_s
        v = {"gain_margin_db": float(upward_gain_margin_db(m)),
             "phase_margin": float(m.phase_margin_deg),
             "delay_margin": math.nan if dm is None else float(dm)}
    v.update({a: v[n] for a, n in MARGIN_ALIASES.items()})
    return v


def parse_pareto(spec: str | Sequence[str], allowed: Sequence[str]
                 ) -> list[tuple[Expression, float]]:
    """``"itae,-delay_margin"`` → expressions and signs (``-1``: maximised)."""
    parts = spec.split(",") if isinstance(spec, str) else list(spec)
    out = []
    for p in parts:
        p = p.strip()
        sign = 1.0
        if p.startswith("-"):
            sign, p = -1.0, p[1:].strip()
        elif p.startswith("+"):
            p = p[1:].strip()
        out.append((Expression.parse(p, allowed, f"--pareto {spec!r}"), sign))
    if len(out) < 2:
        raise ConfigError(f"--pareto {spec!r}: give at least two objectives separated by "
                          "commas, e.g. 'itae,-delay_margin'")
    return out


__all__ = ["Constraint", "Expression", "MARGIN_ALIASES", "MARGIN_METRICS", "MARGIN_NAMES",
           "margin_values", "parse_constraints", "parse_pareto"]


# ---- parameters and objective ----------------------------------------------------------

def parse_param(text: str) -> tuple[str, float, float]:
    """``"c=0.1:5"`` → ``("c", 0.1, 5.0)``; refuses empty or inverted bounds."""
    name, sep, rng = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ConfigError(f"--param {text!r}: expected NAME=LOW:HIGH, e.g. c=0.1:5")
    lo_s, sep, hi_s = rng.partition(":")
    if not sep:
        raise ConfigError(f"--param {text!r}: expected NAME=LOW:HIGH, e.g. {name}=0.1:5")
    try:
        lo, hi = float(lo_s), float(hi_s)
    except ValueError:
        raise ConfigError(f"--param {name}: bounds {rng!r} are not two numbers") from None
    check_bounds(name, lo, hi)
    return name, lo, hi


def check_bounds(name: str, lo: float, hi: float) -> None:
    """Bounds must be finite with ``low < high``."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ConfigError(f"parameter {name}: bounds [{lo!r}, {hi!r}] must be finite")
    if not lo < hi:
        what = "empty" if lo == hi else "inverted"
        raise ConfigError(f"parameter {name}: bounds [{lo!r}, {hi!r}] are {what}; "
                          "need LOW < HIGH")


def parse_objective(spec: str | Mapping[str, float], metric_names: Sequence[str]
                    ) -> dict[str, float]:
    """Objective terms ``{index: weight}``.

    ``spec`` is an index name (``"itae"``), a weighted sum (``"itae + 0.05*overshoot"``)
    or a mapping.  Every name must be one of ``metric_names``.
    """
    if isinstance(spec, Mapping):
        terms = {}
        for k, v in spec.items():
            if isinstance(v, (bool, str)) or not isinstance(v, (int, float, np.number)):
                raise ConfigError(f"objective: weight of {k} = {v!r} is not a number")
            terms[str(k)] = float(v)
    elif not isinstance(spec, str):
        raise ConfigError(f"objective {spec!r}: expected an index name, a weighted sum such "
                          "as 'itae + 0.05*overshoot' or a mapping {index: weight}")
    else:
        terms = {}
        text = spec.replace(" ", "")
        if not text:
            raise ConfigError("objective: empty")
        for part in re.split(r"(?<!\d[eE])\+", text):
            m = re.fullmatch(r"(?:([0-9.eE\-]+)\*)?([A-Za-z_][A-Za-z0-9_]*)", part)
            if not m:
                raise ConfigError(f"objective {spec!r}: cannot read term {part!r} "
                                  "(expected NAME or WEIGHT*NAME joined by +)")
            try:
                w = float(m.group(1)) if m.group(1) else 1.0
            except ValueError:
                raise ConfigError(f"objective {spec!r}: weight {m.group(1)!r} of "
                                  f"{m.group(2)} is not a number") from None
            terms[m.group(2)] = terms.get(m.group(2), 0.0) + w
    if not terms:
        raise ConfigError("objective: no terms")
    for name, w in terms.items():
        if name not in metric_names:
            raise ConfigError(f"objective: unknown index {name!r} (have "
                              f"{', '.join(metric_names)})")
        if not math.isfinite(w):
            raise ConfigError(f"objective: weight of {name} = {w!r} is not finite")
    return terms


def raw_objective(res: BatchResult, terms: Mapping[str, float]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``(value, good)``: the objective of each set and whether it counts (a valid,
    converged run with a defined value)."""
    val = np.zeros(len(res))
    for name, w in terms.items():
        val = val + w * res.metric(name)
    good = res.valid & res.converged & np.isfinite(val)
    return val, good


def objective_values(res: BatchResult, terms: Mapping[str, float], penalty: float
                     ) -> np.ndarray:
    """Objective of each set of a batch, penalised where it does not count (invalid, not
    converged, or undefined); what the search minimises."""
    val, good = raw_objective(res, terms)
    n = float(res.n_steps or max(1, int(res.steps.max(initial=1))))
    frac = np.clip(np.where(res.valid, res.steps, 0) / n, 0.0, 1.0)
    return np.where(good, val, penalty * (2.0 - frac))
