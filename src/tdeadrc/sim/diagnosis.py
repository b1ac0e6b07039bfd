"""Why a run stopped early: which value became non-finite, and where (post-hoc, plain Python).

The compiled loop (:func:`tdeadrc.sim.loop.run_loop`) stops a run at the first step whose
measured output leaves the divergence bound or is not finite, whose plant step gives a
non-finite state, or whose command is not finite; it returns only that step.  Nothing is
added to the loop to say which: when a run has stopped, :func:`diagnose` works it out after
the fact, at the cost of one more run and a replay of the plant, so that a run that stops
costs nothing extra in the loop and a run that completes nothing at all.

How (:func:`diagnose`):

1. The run is repeated with every channel recorded and its arrays filled with NaN first, so
   that what the loop wrote at the stopping step ``k`` shows (the loop is deterministic:
   the same steps, the same numbers).
2. A nonlinear plant's state is replayed from ``x0`` with the plant's own compiled step,
   the very function the loop called (:class:`tdeadrc.plants.callback.PlantCalls`), and
   the recorded plant input ``u_p`` (through the input delay), segment by segment.
   The replayed output is checked against the recorded one before anything is blamed.
3. At step ``k``:

   * the measurement was not written: the undelayed output ``h`` of ``k − n_out`` steps
     earlier is evaluated; non-finite blames ``plant.y``, finite means the output left the
     divergence bound (a plain divergence, no cause);
   * the measurement and the recorded row were written: the controller's command was not
     finite (cause ``controller``);
   * only the measurement was written: the plant's step failed.  Its input is the
     recorded ``u_p`` of ``n_in`` steps earlier; without an input delay it is made in the
     failing step itself, and is found by repeating the run with one more plant segment
     from step ``k`` on that delays the input by one step (:func:`_input_of_step`); when
     the step fails with that input too, the previous input stands in for it, and the
     cause's note says so.  A non-finite input blames the controller.  Otherwise the RK4 stages are evaluated one
     by one with the plant's compiled ``f``, in the order the step takes them (the stage
     arithmetic written out once more here, for the explanation only; the run's numbers
     come from the compiled step); the first non-finite derivative is blamed
     (``plant.f[i]``).  All stages finite means the state overflowed the double range: a
     plain divergence, and so is a non-finite value of an expression that is defined there
     (exactly, by sympy: ``x**2`` of a state of 1e200), or of a Python function at a state
     or input beyond :data:`OVERFLOW_LEVEL`.

   For an expression plant the innermost sub-expression that is not a finite real number
   there is named too (:func:`nonfinite_term`, by sympy on the exact values).

An LTI plant cannot make a non-finite value out of finite ones (short of overflow): its
non-finite step is blamed on its input, the controller's command.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from .layout import H_STATE, I_HYST, NREC, R_U, R_UP, R_W, R_Y

if TYPE_CHECKING:
    from ..scenario.config import Scenario
    from .build import CompiledRun

#: sources of a cause
PLANT = "plant"
CONTROLLER = "controller"

#: longest stopping step replayed [steps]: the replay calls the plant's compiled step from
#: Python, about 3 µs a step, so a run stopped later is reported without a cause
MAX_REPLAY = 1_000_000
#: largest recorded re-run [bytes] (N × 14 channels): beyond it no cause is looked for
MAX_RECORD_BYTES = 512 * 2**20


@dataclass(frozen=True)
class Cause:
    """A non-finite value that stopped a run, and where it came from.

    Attributes
    ----------
    source : str
        ``"plant"`` (one of the plant's expressions or functions gave a non-finite value
        from finite arguments) or ``"controller"`` (the controller's command, or an LTI
        plant's input, was not finite).
    where : str
        ``"plant.f[i]"`` (the derivative of state ``i``), ``"plant.y"`` (the output), or
        ``"u"`` (the command).
    t : float
        The instant [s]: the start of the plant step that failed, or of the output.
    value : float
        The non-finite value (``nan``, ``inf`` or ``-inf``).
    expression : str or None
        The expression's text as written (expression plants).
    term : str or None
        The innermost sub-expression that is not a finite real number at that point
        (sympy's spelling), when one is found.
    state : dict of str to float
        The plant state the value was computed from (an RK4 stage's state when ``stage``
        is not ``"a"`` of the first substep).
    u : float or None
        The plant input held over the step (``None`` when not known).
    stage : str or None
        ``"a"``–``"d"``: the RK4 stage (``"a"`` is the state at the start of the step).
    note : str
        A caveat, e.g. the input of the failing step was not recorded.
    """

    source: str
    where: str
    t: float
    value: float
    expression: str | None = None
    term: str | None = None
    state: dict[str, float] = field(default_factory=dict)
    u: float | None = None
    stage: str | None = None
    note: str = ""

    def short(self) -> str:
        """A few words for a table cell: ``"plant.f[1] not finite"``."""
        if self.source == PLANT:
            return f"{self.where} not finite"
        return "command not finite"

    def text(self) -> str:
        """One sentence: what became non-finite, when, and from what values."""
        if self.source == CONTROLLER:
            s = (f"the controller's command became {_num(self.value)} at t = {self.t:.4g} s "
                 "(the plant's values were finite)")
            return s + (f"; {self.note}" if self.note else "")
        what = "output" if self.where == "plant.y" else "right-hand side"
        s = f"the plant's {what} {self.where}"
        if self.expression is not None:
            s += f" = {self.expression!r}"
        s += f" gave {_num(self.value)} at t = {self.t:.4g} s"
        vals = ", ".join(f"{k} = {v:.6g}" for k, v in self.state.items())
        if self.u is not None and self.where != "plant.y":
            vals += f", u = {self.u:.6g}"
        if vals:
            s += f" ({vals}"
            if self.stage not in (None, "a"):
                s += f", RK4 stage {self.stage}"
            s += ")"
        if self.term is not None:
            s += f": {self.term} is not a finite real number there"
        return s + (f"; {self.note}" if self.note else "")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (non-finite numbers as the strings ``"nan"``, ``"inf"``, ``"-inf"``)."""
        return {"source": self.source, "where": self.where, "t": self.t,
                "value": _num(self.value), "expression": self.expression,
                "term": self.term, "state": dict(self.state), "u": self.u,
                "stage": self.stage, "note": self.note, "message": self.text()}


def _num(v: float) -> str:
    return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) \
        else repr(float(v))


def nonfinite_term(expr, values: dict, overflow: bool = True) -> str | None:
    """The innermost sub-expression of ``expr`` that is not a finite real number at
    ``values`` (sympy symbols to floats), every argument of it being one; ``None`` when
    there is none.  Evaluated exactly (sympy), so with ``overflow`` a value beyond the
    largest double counts as not finite too; without, only what is undefined there
    (complex, infinite, no value) does: ``sqrt(-1)`` and ``log(0)``, not ``x**2`` of a
    state of 1e200."""
    import sympy as sp

    def bad(node) -> bool:
        # exactly, never through a double (which would overflow to inf on the way)
        try:
            v = node.evalf(17, subs=values)
            if not v.is_number or v.has(sp.zoo, sp.nan, sp.oo) or v.is_finite is False:
                return True
            re, im = v.as_real_imag()
            if im != 0:
                return True
            return bool(overflow and abs(re) > sys.float_info.max)
        except (TypeError, ValueError, ArithmeticError):
            return True

    def walk(node):
        if isinstance(node, sp.Piecewise):
            # only the branch taken counts (where(c, a, b))
            for e, cond in node.args:
                taken = bool(cond.subs(values)) if cond is not sp.true else True
                if taken:
                    return walk(e)
            return None
        for a in node.args:
            if isinstance(a, sp.Expr) and not a.is_number:
                hit = walk(a)
                if hit is not None:
                    return hit
        return node if bad(node) else None

    try:
        hit = walk(expr)
    except (TypeError, ValueError, ArithmeticError, RecursionError):
        return None
    return None if hit is None else str(hit)


def _rerun(run: "CompiledRun") -> tuple[int, np.ndarray, np.ndarray]:
    from . import loop

    N = run.n_steps
    y = np.full(N, np.nan)
    rec = np.full((N, NREC), np.nan)
    eff = np.full(loop.NEFF, np.nan)
    done = run.kernel(*run.kernel_args(), y, rec, eff)
    return int(done), y, rec


def diagnose(scn: "Scenario", run: "CompiledRun", done: int) -> Cause | None:
    """The cause of a run of ``run`` that stopped at step ``done`` (see the module
    docstring), or ``None`` for a plain divergence: the output left the bound, or a state
    overflowed, or the run is too long to replay (:data:`MAX_REPLAY`,
    :data:`MAX_RECORD_BYTES`).

    Parameters
    ----------
    scn : Scenario
        The scenario the run was compiled from.
    run : CompiledRun
        The compiled run (:func:`tdeadrc.sim.build.compile_run`).
    done : int
        The step the loop stopped at (``< run.n_steps``).
    """
    N = run.n_steps
    if done >= N or done > MAX_REPLAY or 8 * N * NREC > MAX_RECORD_BYTES:
        return None
    k, y, rec = _rerun(run)
    if k != done:       # not the same run (cannot happen: the loop is deterministic)
        return None
    t = k * run.dt
    if not math.isnan(rec[k, R_Y]):
        # the whole step was recorded: the loop stopped at its command check
        return Cause(CONTROLLER, "u", t, float(rec[k, R_U]))
    nonlinear = scn.plant.kind == "nonlinear"
    if math.isnan(y[k]):
        # the measurement failed the bound check: a non-finite plant output, or a finite
        # one beyond the bound (a plain divergence); only a nonlinear plant can make one
        return _output_cause(scn, run, k, rec) if nonlinear else None
    # the plant's step failed: first the input it was given
    p = run.plant
    seg = _segment(p.start, k)
    lag = int(p.n_in[seg])
    u = (rec[k - lag, R_UP] if k >= lag else 0.0) if lag > 0 else _input_of_step(run, k, seg)
    approx = u is None
    if approx:
        # the step fails with the previous input as well: look at it with that one
        u = rec[k - 1, R_UP] if k > 0 else 0.0
    if not math.isfinite(u):
        note = ("an LTI plant makes no non-finite value out of finite ones" if not nonlinear
                else "")
        return Cause(CONTROLLER, "u", t, float(u),
                     note=f"the plant's input was {_num(u)}" + (f"; {note}" if note else ""))
    if not nonlinear:
        return None                           # a finite input: the state overflowed
    return _step_cause(scn, run, k, rec, seg, float(u), approx)


def _segment(start: np.ndarray, k: int) -> int:
    """The plant segment of step ``k`` (as the loop finds it)."""
    seg = 0
    while seg + 1 < start.shape[0] and k >= start[seg + 1]:
        seg += 1
    return seg


def _input_of_step(run: "CompiledRun", k: int, seg: int) -> float | None:
    """The plant input of step ``k`` of a run without an input delay there.

    The loop makes that input in step ``k`` itself and records it only after the plant's
    step, which failed.  So the run is repeated with one more plant segment, the same
    plant from step ``k`` on but with an input delay of one step: steps ``0 … k − 1`` and
    the measurement and command of step ``k`` are the same, and step ``k``'s plant step
    now takes the previous (finite) input, so the loop records the row of step ``k``
    with its input ``u_p``.  ``None`` when that step fails as well.
    """
    p = run.plant
    idx = list(range(seg + 1)) + [seg] + list(range(seg + 1, p.start.shape[0]))
    n_in = p.n_in[idx].copy()
    n_in[seg + 1] = 1
    sched = replace(p, start=np.concatenate([p.start[:seg + 1], [k], p.start[seg + 1:]]
                                            ).astype(p.start.dtype),
                    Ad=p.Ad[idx], Bd=p.Bd[idx], Ed=p.Ed[idx], C=p.C[idx], n_in=n_in,
                    n_out=p.n_out[idx].copy(), segments=[])
    done, _, rec = _rerun(replace(run, plant=sched, seg_P=run.seg_P[idx]))
    if done <= k or math.isnan(rec[k, R_Y]):
        return None
    return float(rec[k, R_UP])


class _Replay:
    """A nonlinear plant's states ``xs[j]`` at the start of steps ``0 … k`` and the input
    ``held[j]`` held over each, replayed with the plant's compiled step from the recorded
    plant input (``ok``: the replay reproduces the last recorded measurement).

    The step and the output are the machine code the loop itself called
    (:class:`tdeadrc.plants.callback.PlantCalls`): the replay repeats the loop's floats
    and compiles nothing, whatever the plant's parameters."""

    def __init__(self, scn: "Scenario", run: "CompiledRun", k: int, rec: np.ndarray):
        from ..plants.callback import PlantCalls

        plant = scn.plant.nonlinear()
        self.plant, self.mod, self.run = plant, plant.module(), run
        p = run.plant
        self.calls = calls = PlantCalls(self.mod, run.seg_P, p.Ed)
        dt = run.dt
        hyst_state = int(run.ip[I_HYST]) == H_STATE
        n = plant.order
        up = rec[:, R_UP]
        self.xs = xs = np.empty((k + 1, n))
        self.held = held = np.zeros(k + 1)
        segs = [_segment(p.start, j) for j in range(k)]
        for j in range(k):
            lag = int(p.n_in[segs[j]])
            held[j] = up[j - lag] if j >= lag else 0.0
        w_state = rec[:k, R_W].copy() if hyst_state else np.zeros(k)
        calls.trajectory(run.x0, segs, held[:k].tolist(), w_state.tolist(), dt, xs)
        self.ok = bool(np.all(np.isfinite(xs[:k])))
        if self.ok and k > 0:
            j = k - 1
            lag = int(p.n_out[_segment(p.start, j)])
            y_rep = (self.output(j - lag) if j >= lag else 0.0) + run.d_out[j]
            self.ok = y_rep == rec[j, R_Y]

    def u_before(self, j: int) -> float:
        """The input the output of step ``j`` sees (held over the step before)."""
        return self.held[j - 1] if j > 0 else 0.0

    def output(self, j: int) -> float:
        seg = _segment(self.run.plant.start, j)
        return self.calls.output(seg, self.xs[j], j * self.run.dt, self.u_before(j))

    def state(self, x: np.ndarray) -> dict[str, float]:
        return dict(zip(self.plant.states, map(float, x)))


def _output_cause(scn: "Scenario", run: "CompiledRun", k: int, rec: np.ndarray
                  ) -> Cause | None:
    rp = _Replay(scn, run, k, rec)
    j = k - int(run.plant.n_out[_segment(run.plant.start, k)])
    if not rp.ok or j < 0:
        return None
    v = rp.output(j)
    if math.isfinite(v):
        return None                           # a finite output beyond the bound
    expr = rp.plant.expressions
    term = None
    if expr is not None:
        seg = _segment(run.plant.start, j)
        term = nonfinite_term(expr.h_expr, _values(expr, j * run.dt, rp.xs[j],
                                                   rp.u_before(j), run.seg_P[seg, 1:]),
                              overflow=False)
        if term is None:
            return None                       # defined there: it overflowed
    elif _overflowing(rp.xs[j], rp.u_before(j)):
        return None
    note = "" if expr is not None else "returned by the plant's Python function h"
    return Cause(PLANT, "plant.y", j * run.dt, v, scn.plant.y, term, rp.state(rp.xs[j]),
                 note=note)


def _step_cause(scn: "Scenario", run: "CompiledRun", k: int, rec: np.ndarray, seg: int,
                u: float, approx: bool) -> Cause | None:
    rp = _Replay(scn, run, k, rec)
    if not rp.ok:
        return None
    w_state = rec[k, R_W] if int(run.ip[I_HYST]) == H_STATE else 0.0
    hit = _stages(rp.mod, rp.plant.expressions is not None, run.seg_P[seg],
                  run.plant.Ed[seg] * w_state, rp.xs[k], u, k * run.dt, run.dt)
    if hit is None:
        return None                           # finite stages: the state overflowed
    i, value, stage, t_s, x_s = hit
    expr = rp.plant.expressions
    term, notes = None, []
    if expr is not None:
        values = _values(expr, t_s, x_s, u, run.seg_P[seg, 1:])
        term = nonfinite_term(expr.f_exprs[i], values, overflow=False)
        if term is None:
            return None                       # defined there: it overflowed
        # at the step's own state, a term without u is undefined whatever the input was
        approx = approx and not (stage == "a" and term is not None
                                 and not _uses_input(expr, expr.f_exprs[i], values))
    else:
        if _overflowing(x_s, u):
            return None
        notes.append(f"returned by the plant's Python function f (d{rp.plant.states[i]}/dt)")
    if approx:
        notes.append("the input of that step is not known (the plant's step fails with the "
                     "previous step's input too, the one shown)")
    note = "; ".join(notes)
    return Cause(PLANT, f"plant.f[{i}]", t_s, value,
                 None if expr is None else scn.plant.f[i], term, rp.state(x_s), u, stage,
                 note)


def _uses_input(expr, e, values: dict) -> bool:
    """Whether the undefined sub-expression of ``e`` at ``values`` involves ``u``."""
    import sympy as sp

    term = nonfinite_term(e, values, overflow=False)
    return term is None or any(
        node.has(expr.u) for node in sp.preorder_traversal(e) if str(node) == term)


#: beyond this magnitude of a state or input a Python function's non-finite value is taken
#: for an overflow of a diverging state, not blamed on the function (its square overflows)
OVERFLOW_LEVEL = 1e150


def _overflowing(x: np.ndarray, u: float) -> bool:
    return bool(np.max(np.abs(x), initial=0.0) > OVERFLOW_LEVEL or abs(u) > OVERFLOW_LEVEL)


def _values(expr, t: float, x: np.ndarray, u: float, p: np.ndarray) -> dict:
    vals = {expr.t: float(t), expr.u: float(u)}
    vals.update({s: float(v) for s, v in zip(expr.state_symbols, x)})
    vals.update({s: float(v) for s, v in zip(expr.param_symbols, p)})
    return vals


def _stages(mod, scalar: bool, prow: np.ndarray, e: np.ndarray, x: np.ndarray, u: float,
            t: float, dt: float):
    """The first RK4 stage of the step from ``x`` whose derivative is not finite:
    ``(state index, value, stage, its time, its state)``; ``None`` when all are finite.
    The stages are those of the generated step (:func:`tdeadrc.plants.nonlinear.
    integrator_source`), in its order and arithmetic."""
    nsub = int(prow[0])
    p = prow[1:]
    hs = dt / nsub
    o = x.copy()
    n = o.shape[0]
    forced = bool(np.any(e != 0.0))

    def f(ts, xs):
        if scalar:
            # the scalar right-hand side the compiled step calls, already compiled with it
            out = np.array(mod.plant_fs(float(ts), *map(float, xs), float(u),
                                        *map(float, p)), dtype=float)
        else:
            out = np.zeros(n)
            mod.plant_f(ts, np.ascontiguousarray(xs), u, p, out)
        return out + e if forced else out

    for s in range(nsub):
        ts = t + s * hs
        stages = []
        for name, t_s, shift in (("a", ts, None), ("b", ts + 0.5 * hs, 0.5),
                                 ("c", ts + 0.5 * hs, 0.5), ("d", ts + hs, 1.0)):
            xs_ = o if shift is None else o + shift * hs * stages[-1]
            if not np.all(np.isfinite(xs_)):
                return None                   # the stage state overflowed
            d = f(t_s, xs_)
            bad = np.flatnonzero(~np.isfinite(d))
            if bad.size:
                i = int(bad[0])
                return i, float(d[i]), name, float(t_s), xs_.copy()
            stages.append(d)
        a, b, c, d = stages
        o = o + hs / 6.0 * (a + 2.0 * b + 2.0 * c + d)
    return None


__all__ = ["CONTROLLER", "Cause", "MAX_REPLAY", "PLANT", "diagnose", "nonfinite_term"]
