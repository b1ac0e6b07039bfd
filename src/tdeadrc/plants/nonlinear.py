"""Nonlinear SISO plants ``dx/dt = f(t, x, u, p)``, ``y = h(t, x, u, p)`` with transport delays.

A :class:`NonlinearPlant` is built in one of three ways:

* from text expressions (:meth:`NonlinearPlant.from_expressions`, what a scenario file's
  ``[plant] kind = "nonlinear"`` gives), parsed safely by :mod:`tdeadrc.plants.expressions`;
* from Python functions ``f(t, x, u, p) -> array`` and ``h(t, x, u, p) -> float`` that numba
  can compile (``NonlinearPlant(f, h, states=..., x0=..., params=...)``);
* from a ``control.NonlinearIOSystem`` (:meth:`NonlinearPlant.from_control`).

This module is long because one class carries the three routes, the integrator template
of the generated code and the analysis helpers (operating point, linearisation).

Integration
-----------
The plant input is held constant over each simulation step (zero-order hold) and the
state is advanced by ``substeps`` classical Runge-Kutta (RK4) steps of ``dt/substeps``.
The step is written once, by the generator :func:`integrator_source` (unrolled per state,
since the order is known), and placed in a generated module next to the plant's compiled
``f`` and ``h`` (:meth:`NonlinearPlant.module`), twice: over arrays for
:func:`simulate_open_loop`, and over pointers as two C-callable functions that the closed
loop (:func:`tdeadrc.sim.loop.loop_for`, compiled once per controller structure and state
count for every nonlinear plant) receives as arguments (:mod:`tdeadrc.plants.callback`).  A non-finite state after a step is reported to the caller, which ends the run there.

Parameters live in a table ``P`` of shape ``(S, 1 + n_params)``, one row per plant segment
(parameter switches): column 0 is the RK4 substep count, the rest the parameter vector
``p`` in declared order.

Caching
-------
The generated module of an expression plant is named by the digest of its text, so numba
finds its compiled code again in another process.  A plant given as Python functions is
compiled in each process (numba cannot key a user's function by its source and globals, so
a disk copy could outlive an edit of them); the closed loop it is passed to is cached all
the same, since it holds none of the plant's code.
"""

from __future__ import annotations

import inspect
import itertools
import math
import threading
from typing import TYPE_CHECKING, Callable, Mapping, Sequence

import numpy as np

from .._jit import load_generated
from ..errors import InputError
from ..blocks.delay import delay_samples
from .lti import LTIPlant

__all__ = ["NonlinearPlant", "PlantError", "cached_expression_plant",
           "simulate_open_loop"]


class PlantError(InputError):
    """A nonlinear plant cannot be built or analysed as given (one-line message)."""


def integrator_source(n: int, n_params: int, scalar: bool) -> str:
    """Output and RK4 step of an ``n``-state plant, unrolled per state (generated text).

    ``plant_output`` and ``plant_advance`` have the signatures of
    :func:`tdeadrc.plants.lti.lti_output` and :func:`tdeadrc.plants.lti.lti_advance`
    (the open-loop response uses them); ``c_output`` and ``c_advance`` are the same two
    functions over pointers (:mod:`tdeadrc.plants.callback`), compiled as C-callable
    functions that the closed loop receives as arguments, so that the loop is compiled
    once for every plant of this order.  The step is written out per state because ``n``
    is known when the plant's module is generated: the four stages live in scalar locals
    (registers) rather than in rows of a work array, and the parameters are read once per
    step.  The arithmetic per state is the textbook RK4 in a fixed order, the same for
    every plant and in both pairs.

    Parameters
    ----------
    n, n_params : int
        Number of states and of parameters.
    scalar : bool
        True: the module defines ``plant_fs``/``plant_hs`` over scalar states and
        parameters (expression plants, :meth:`PlantExpressions.scalar_source`).  False:
        ``plant_fs`` takes ``(t, x_0, ..., x_{n-1}, u, p, work)`` with the parameter row
        ``p`` and the ``(5, n)`` scratch ``work``, and the output calls ``plant_h`` on
        the state array (Python-function plants, whose functions take arrays).

    Returns
    -------
    str
        Module text defining ``plant_output``, ``plant_advance``, ``c_output``,
        ``c_advance`` and ``open_loop``; it needs ``math``, ``np``, ``_decorator``,
        ``_cfunc``, ``_carray``, ``OUTPUT_SIG``, ``ADVANCE_SIG``, ``plant_fs`` and
        ``plant_hs`` (scalar) or ``plant_h`` (not scalar).
    """
    return (_step_source(n, n_params, scalar, pointers=False) + "\n\n"
            + _step_source(n, n_params, scalar, pointers=True) + _OPEN_LOOP_SOURCE)


def _step_source(n: int, n_params: int, scalar: bool, pointers: bool) -> str:
    # pointers: the parameter row, Ed's row, x, out and work arrive as float64 pointers
    r = range(n)
    P = "prow[{j}]" if pointers else "P[seg, {j}]"
    E = "ed[{i}]" if pointers else "Ed[seg, {i}]"

    def seq(fmt: str) -> str:
        return ", ".join(fmt.format(i=i) for i in r)

    if scalar:
        hoist = [f"    p{j} = {P.format(j=j + 1)}" for j in range(n_params)]
        pargs = "".join(f", p{j}" for j in range(n_params))
    elif pointers:
        hoist = [f"    p = _carray(prow, {n_params + 1})[1:]", f"    work = _carray(workp, (5, {n}))"]
        pargs = ", p, work"
    else:
        hoist = ["    p = P[seg, 1:]"]
        pargs = ", p, work"

    def stage(tgt: str, t: str, xs: str, forced: bool) -> list[str]:
        # one evaluation of f, plus (forced) the state-hysteresis input through Ed
        return ([f"            {seq(tgt + '{i}')}, = plant_fs({t}, {xs}, u{pargs})"]
                + [f"            {tgt}{i} += e{i}" for i in r if forced])

    def substeps(forced: bool) -> list[str]:
        return [
            "        for s in range(nsub):",
            "            ts = t + s * hs",
            *stage("a", "ts", seq("o{i}"), forced),
            *stage("b", "ts + 0.5 * hs", seq("o{i} + 0.5 * hs * a{i}"), forced),
            *stage("c", "ts + 0.5 * hs", seq("o{i} + 0.5 * hs * b{i}"), forced),
            *stage("d", "ts + hs", seq("o{i} + hs * c{i}"), forced),
            *[f"            o{i} = o{i} + hs / 6.0 * (a{i} + 2.0 * b{i} + 2.0 * c{i} + d{i})"
              for i in r],
        ]

    if pointers:
        out_def = ["@_cfunc(OUTPUT_SIG)", "def c_output(prow, x, t, u):"]
        adv_def = ["@_cfunc(ADVANCE_SIG)",
                   "def c_advance(prow, ed, x, u, w_state, out, t, dt, workp):"]
        out_body = (hoist + [f"    return plant_hs(t, {seq('x[{i}]')}, u{pargs})"] if scalar
                    else [f"    return plant_h(t, _carray(x, {n}), u, "
                          f"_carray(prow, {n_params + 1})[1:])"])
    else:
        out_def = ["def plant_output(C, P, seg, x, t, u):"]
        adv_def = ["def plant_advance(Ad, Bd, Ed, P, seg, x, u, w_state, out, t, dt, work):"]
        out_body = (hoist + [f"    return plant_hs(t, {seq('x[{i}]')}, u{pargs})"] if scalar
                    else ["    return plant_h(t, x, u, P[seg, 1:])"])
    lines = [
        *out_def,
        '    """Undelayed output h(t, x, u, p) of segment ``seg``."""',
        *out_body,
        "",
        "",
        *adv_def,
        '    """RK4 over one step of length dt with u held; ``out`` receives x(t + dt).',
        "",
        "    ``Ed[seg]`` is the column through which ``w_state`` enters (hysteresis placed on",
        "    a state); with ``w_state == 0`` the stages leave it out, which takes one addition",
        "    per state off each stage's chain from the state to its derivative (the result",
        "    can differ only in the sign of a zero).  Returns False when the new state is not",
        "    finite.",
        '    """',
        *hoist,
        f"    nsub = int({P.format(j=0)})",
        "    hs = dt / nsub",
        *[f"    o{i} = x[{i}]" for i in r],
        "    if w_state == 0.0:",
        *substeps(False),
        "    else:",
        *[f"        e{i} = {E.format(i=i)} * w_state" for i in r],
        *substeps(True),
        *[f"    out[{i}] = o{i}" for i in r],
        f"    return {' and '.join(f'math.isfinite(o{i})' for i in r)}",
    ]
    return "\n".join(lines) + "\n"


#: open-loop response through the closed loop's own plant step (``_advance``)
_OPEN_LOOP_SOURCE = '''

@_decorator
def open_loop(P, x0, u, n_in, n_out, dt, y):
    """Open-loop response to input samples u (each held one step); returns steps done."""
    n = x0.shape[0]
    x = x0.copy()
    xn = np.zeros(n)
    work = np.zeros((5, n))
    Ed = np.zeros((1, n))
    N = u.shape[0]
    u_held = 0.0
    done = N
    for k in range(N):
        y[k] = _output(Ed, P, 0, x, k * dt, u_held)
        u_held = u[k - n_in] if k - n_in >= 0 else 0.0
        if not _advance(Ed, Ed, Ed, P, 0, x, u_held, 0.0, xn, k * dt, dt, work):
            done = k + 1
            break
        for i in range(n):
            x[i] = xn[i]
    for k in range(N - 1, -1, -1):
        y[k] = y[k - n_out] if k - n_out >= 0 else 0.0
    return done


_output = _decorator(plant_output)
_advance = _decorator(plant_advance)
'''

def _python_scalar_wrappers(n: int) -> str:
    # plant_fs of a Python-function plant: the scalar states go through the work
    # array's last row, f writes its first row (the user's f takes and fills arrays)
    xs = ", ".join(f"x{i}" for i in range(n))
    put = "".join(f"    xs[{i}] = x{i}\n" for i in range(n))
    ks = ", ".join(f"k[{i}]" for i in range(n))
    return (f"\n\n@_decorator\ndef plant_fs(t, {xs}, u, p, work):\n"
            f"    xs = work[4]\n    k = work[0]\n{put}    plant_f(t, xs, u, p, k)\n"
            f"    return ({ks},)\n")


# Python plants: their compiled functions, looked up by the generated module that wraps them
_REGISTRY: dict[str, tuple[Callable, Callable]] = {}
_KEYS = itertools.count()


def _first_paragraph(err: BaseException) -> str:
    text = str(err).strip()
    for marker in ("\n\n",):
        text = text.split(marker)[0]
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    # numba's report starts with a generic header; keep the lines saying what failed
    keep = [ln for ln in lines if not ln.startswith(("During:", "File ", "^"))]
    return " ".join(keep)[:600]


def _float_list(values, n: int | None, what: str) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise PlantError(f"{what} = {values!r}: expected a list of numbers") from None
    if n is not None and arr.shape[0] != n:
        raise PlantError(f"{what} = {list(map(float, arr))}: expected {n} values (one per "
                         f"state), got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise PlantError(f"{what} = {list(map(float, arr))}: values must be finite")
    return arr


class NonlinearPlant:
    """A SISO nonlinear plant with input and output transport delays.

    Parameters
    ----------
    f : callable
        ``f(t, x, u, p) -> array`` of shape (n,) (or ``f(t, x, u, p, out)`` writing into
        ``out``): the state derivative.  ``t`` [s] and ``u`` are floats, ``x`` and ``p``
        float arrays (parameters in the order of ``params``).  Must compile with numba.
    h : callable
        ``h(t, x, u, p) -> float``: the measured output.  In the closed loop the output is
        read before the controller computes the new input, so ``h`` sees the input held
        over the previous step.
    states : list of str
        State names (their count is the order n).
    x0 : array_like, optional
        Initial state (default zeros).
    params : dict of str to float, optional
        Parameter names and values.
    input_delay, output_delay : float
        Transport delays [s].
    substeps : int
        RK4 steps per simulation step.
    name : str
        Used in messages.

    Raises
    ------
    PlantError
        Bad names or sizes, or a function numba cannot compile (numba's reason in one
        paragraph).
    """

    def __init__(self, f: Callable, h: Callable, states: Sequence[str], x0=None,
                 params: Mapping[str, float] | None = None, input_delay: float = 0.0,
                 output_delay: float = 0.0, substeps: int = 1, name: str = "plant",
                 _expressions=None):
        params = dict(params or {})
        self.name = name
        if _expressions is None:
            from .expressions import ExpressionError, PlantExpressions

            # names are checked by the expression layer's rules (identifiers, no clashes)
            try:
                PlantExpressions(list(states), params, ["0"] * len(states), "0", key=name)
            except ExpressionError as e:
                raise PlantError(str(e)) from None
        self.states = tuple(states)
        self.params = {k: float(v) for k, v in params.items()}
        self.x0 = _float_list(np.zeros(len(self.states)) if x0 is None else x0,
                              len(self.states), f"{name}.x0")
        for what, v in (("input_delay", input_delay), ("output_delay", output_delay)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise PlantError(f"{name}.{what} = {v!r}: must be a finite number >= 0")
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or \
                substeps < 1:
            raise PlantError(f"{name}.substeps = {substeps!r}: must be an integer >= 1")
        self.input_delay = float(input_delay)
        self.output_delay = float(output_delay)
        self.substeps = int(substeps)
        self.expressions = _expressions
        self._f = f
        self._h = h
        self._shared: dict = {}          # generated module, shared by with_values copies
        self._jit_funcs = None
        if _expressions is None:
            self._compile_python()

    # ---- construction ---------------------------------------------------------------

    @classmethod
    def from_expressions(cls, states: Sequence[str], f: Sequence[str], y: str, x0=None,
                         params: Mapping[str, float] | None = None, input_delay: float = 0.0,
                         output_delay: float = 0.0, substeps: int = 1,
                         key: str = "plant") -> "NonlinearPlant":
        """A plant from text expressions (see :mod:`tdeadrc.plants.expressions`).

        Raises
        ------
        ExpressionError
            One line naming the key, the expression and the offending token.
        PlantError
            Wrong x0 length, bad delays or substeps; an output that depends on ``u``.
        """
        from .expressions import ExpressionError, PlantExpressions  # sympy: ~1 s to import

        expr = PlantExpressions(list(states), dict(params or {}), list(f), y, key=key)
        if expr.h_expr.has(expr.u):
            raise ExpressionError(f"{key}.y = {y!r}: the output depends on u; it must not "
                                  "(the loop measures y before it computes the input)")
        funcs = expr.functions(func_name_prefix="")
        f_py, h_py = funcs["f"], funcs["h"]
        n = expr.order

        def f_array(t, x, u, p, _f=f_py, _n=n):
            out = np.empty(_n)
            _f(t, x, u, p, out)
            return out

        return cls(f_array, h_py, expr.states, x0, expr.params, input_delay, output_delay,
                   substeps, key, _expressions=expr)

    @classmethod
    def from_control(cls, sys, x0=None, input_delay: float = 0.0, output_delay: float = 0.0,
                     substeps: int = 1, name: str = "plant") -> "NonlinearPlant":
        """A plant from a continuous-time ``control.NonlinearIOSystem``.

        Its ``updfcn(t, x, u, params)`` and ``outfcn(t, x, u, params)`` must compile with
        numba; they receive ``u`` as a float array of length 1 and ``params`` as a float
        array in the order of ``sys.params`` (not a dict).

        Raises
        ------
        PlantError
            Not a continuous-time SISO nonlinear system, no output function, or a function
            numba cannot compile.
        """
        try:
            import control
        except ImportError:  # pragma: no cover - python-control is a dependency
            raise PlantError("from_control needs the python-control package") from None
        if not isinstance(sys, control.NonlinearIOSystem):
            raise PlantError(f"{name}: expected a control.NonlinearIOSystem, got "
                             f"{type(sys).__name__} (use LTIPlant.from_control for linear "
                             "systems)")
        if getattr(sys, "dt", 0) not in (0, None):
            raise PlantError(f"{name}: expected a continuous-time system, got dt = {sys.dt!r}")
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise PlantError(f"{name}: must be SISO, got {sys.ninputs} inputs and "
                             f"{sys.noutputs} outputs")
        upd = getattr(sys, "updfcn", None)
        out = getattr(sys, "outfcn", None)
        if upd is None or out is None:
            raise PlantError(f"{name}: the system needs both an update and an output function")
        import numba

        compiled = []
        for label, fn in (("updfcn", upd), ("outfcn", out)):
            try:
                jf = numba.njit(error_model="numpy")(fn)
                jf.compile("(float64, float64[::1], float64[::1], float64[::1])")
            except Exception as e:  # numba raises many error types
                raise PlantError(f"{name}: numba cannot compile {label}: "
                                 f"{_first_paragraph(e)} (its params argument is passed as "
                                 "a float array in the order of sys.params)") from None
            compiled.append(jf)
        jupd, jout = compiled
        n = int(sys.nstates)

        def f(t, x, u, p):
            uu = np.empty(1)
            uu[0] = u
            v = jupd(t, x, uu, p)
            out = np.empty(n)
            for i in range(n):
                out[i] = v[i]
            return out

        def h(t, x, u, p):
            uu = np.empty(1)
            uu[0] = u
            return jout(t, x, uu, p)[0]

        params = dict(getattr(sys, "params", {}) or {})
        states = list(sys.state_labels) if hasattr(sys, "state_labels") else \
            [f"x{i}" for i in range(n)]
        states = [s if s.isidentifier() else f"x{i}" for i, s in enumerate(states)]
        return cls(f, h, states, x0, params, input_delay, output_delay, substeps, name)

    def _compile_python(self) -> None:
        import numba

        n = len(self.states)
        self._arity = {}
        for label, fn, arities in (("f", self._f, (4, 5)), ("h", self._h, (4,))):
            if not callable(fn):
                raise PlantError(f"{self.name}: {label} must be a function, got "
                                 f"{type(fn).__name__}")
            py = getattr(fn, "py_func", fn)
            try:
                nargs = len(inspect.signature(py).parameters)
            except (TypeError, ValueError):
                nargs = 4
            if nargs not in arities:
                raise PlantError(f"{self.name}: {label} must take (t, x, u, p"
                                 f"{', out' if label == 'f' and nargs == 5 else ''}), "
                                 f"got {nargs} parameters")
            self._arity[label] = nargs
        jf = []
        for label, fn in (("f", self._f), ("h", self._h)):
            d = fn if isinstance(fn, numba.core.registry.CPUDispatcher) else \
                numba.njit(error_model="numpy", inline="always")(fn)
            sig = ("(float64, float64[::1], float64, float64[::1], float64[::1])"
                   if label == "f" and self._arity["f"] == 5 else
                   "(float64, float64[::1], float64, float64[::1])")
            try:
                d.compile(sig)
            except Exception as e:
                raise PlantError(f"{self.name}: numba cannot compile {label}: "
                                 f"{_first_paragraph(e)}") from None
            jf.append(d)
        self._jit_funcs = tuple(jf)
        # check sizes once, at the initial state
        p = self.param_vector()
        try:
            if self._arity["f"] == 5:
                v = np.zeros(n)
                jf[0](0.0, self.x0.copy(), 0.0, p, v)
            else:
                v = np.asarray(jf[0](0.0, self.x0.copy(), 0.0, p), dtype=float).reshape(-1)
            yv = jf[1](0.0, self.x0.copy(), 0.0, p)
        except Exception as e:
            raise PlantError(f"{self.name}: evaluating f or h at x0 failed: "
                             f"{_first_paragraph(e)}") from None
        if v.shape[0] != n:
            raise PlantError(f"{self.name}.f: returns {v.shape[0]} values; the plant has {n} "
                             f"states ({', '.join(self.states)})")
        if np.ndim(yv) != 0:
            raise PlantError(f"{self.name}.h: must return a float, got an array of shape "
                             f"{np.shape(yv)}")

    def with_values(self, x0=None, params: Mapping[str, float] | None = None,
                    input_delay: float | None = None, output_delay: float | None = None,
                    substeps: int | None = None) -> "NonlinearPlant":
        """A copy with other numbers (same functions, same compiled code).

        ``params`` overrides some or all parameter values; None keeps a value as is.
        """
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        if x0 is not None:
            new.x0 = _float_list(x0, self.order, f"{self.name}.x0")
        if params:
            new.params = dict(zip(self.params, self.param_vector(params)))
        for what, v in (("input_delay", input_delay), ("output_delay", output_delay)):
            if v is not None:
                if not (math.isfinite(v) and v >= 0):
                    raise PlantError(f"{self.name}.{what} = {v!r}: must be a finite number >= 0")
                setattr(new, what, float(v))
        if substeps is not None:
            if int(substeps) != substeps or substeps < 1:
                raise PlantError(f"{self.name}.substeps = {substeps!r}: must be an integer >= 1")
            new.substeps = int(substeps)
        return new

    # ---- pickling (Dask): the compiled parts are rebuilt where the plant is used ------

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_shared"] = {}
        state["_jit_funcs"] = None
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        if self.expressions is None:
            self._compile_python()

    def __repr__(self) -> str:
        src = "expressions" if self.expressions is not None else "Python functions"
        return (f"NonlinearPlant({src}, states={list(self.states)}, params={self.params}, "
                f"input_delay={self.input_delay}, output_delay={self.output_delay})")

    # ---- properties ---------------------------------------------------------------------

    @property
    def order(self) -> int:
        return len(self.states)

    def param_vector(self, params: Mapping[str, float] | None = None) -> np.ndarray:
        """Parameter values in declared order, with optional overrides."""
        values = dict(self.params)
        for k, v in (params or {}).items():
            if k not in values:
                raise PlantError(f"{self.name}.params: no parameter {k!r} (have "
                                 f"{', '.join(self.params) or 'none'})")
            values[k] = float(v)
        return np.array(list(values.values()), dtype=float)

    def param_table(self, rows: Sequence[Mapping[str, float] | None],
                    substeps: int | None = None) -> np.ndarray:
        """The kernel's table ``(S, 1 + n_params)``: substeps, then ``p``, per segment."""
        ns = self.substeps if substeps is None else substeps
        out = np.zeros((len(rows), 1 + len(self.params)))
        for i, r in enumerate(rows):
            out[i, 0] = ns
            out[i, 1:] = self.param_vector(r)
        return out

    # ---- generated code -----------------------------------------------------------------

    def module(self):
        """The generated module with ``plant_f``, ``plant_h``, ``plant_output``,
        ``plant_advance`` and ``open_loop`` (compiled lazily by numba)."""
        if "module" in self._shared:
            return self._shared["module"]
        if self.expressions is not None:
            decorator = "tdeadrc._jit:jit"
            src = (self.expressions.python_source(func_name_prefix="plant_") + "\n\n"
                   + self.expressions.scalar_source(func_name_prefix="plant_"))
            src = "\n".join(("@_decorator\n" + ln) if ln.startswith("def ") else ln
                            for ln in src.splitlines())
            body = src.replace("import math\n", "", 1)
        else:
            decorator = "tdeadrc._jit:jit_nocache"
            key = f"p{next(_KEYS)}_{id(self):x}"
            _REGISTRY[key] = self._jit_funcs
            f_call = ("    _user_f(t, x, u, p, out)\n" if self._arity["f"] == 5 else
                      "    v = _user_f(t, x, u, p)\n    for i in range(out.shape[0]):\n"
                      "        out[i] = v[i]\n")
            body = (f"from tdeadrc.plants.nonlinear import _REGISTRY\n"
                    f"_user_f, _user_h = _REGISTRY[{key!r}]\n\n\n"
                    f"@_decorator\ndef plant_f(t, x, u, p, out):\n{f_call}\n\n"
                    f"@_decorator\ndef plant_h(t, x, u, p):\n"
                    f"    return float(_user_h(t, x, u, p))\n" + _python_scalar_wrappers(self.order))
        dmod, dattr = decorator.split(":")
        cattr = {"jit": "cfunc", "jit_nocache": "cfunc_nocache"}[dattr]
        text = ('"""Generated by tdeadrc.plants.nonlinear; do not edit (see that module)."""\n'
                "import math\n\nimport numpy as np\nfrom numba import carray as _carray\n\n"
                f"from {dmod} import {dattr} as _decorator\n"
                f"from {dmod} import {cattr} as _cfunc\n"
                "from tdeadrc.plants.callback import ADVANCE_SIG, OUTPUT_SIG\n\n"
                f"DECORATOR = {decorator!r}\nN_STATES = {self.order}\n"
                f"N_PARAMS = {len(self.params)}\n\n" + body.strip("\n") + "\n\n"
                + integrator_source(self.order, len(self.params),
                                    self.expressions is not None))
        self._shared["module"] = load_generated(text, "plant")
        return self._shared["module"]

    # ---- numerical evaluation (Python side: analysis, references) ---------------------

    def rhs(self, t: float, x, u: float, params: Mapping[str, float] | None = None
            ) -> np.ndarray:
        """``f(t, x, u, p)`` as a float array."""
        p = self.param_vector(params)
        x = np.ascontiguousarray(x, dtype=float)
        if self.expressions is None and self._arity["f"] == 5:
            out = np.zeros(self.order)
            self._f(float(t), x, float(u), p, out)
            return out
        return np.asarray(self._f(float(t), x, float(u), p), dtype=float).reshape(-1)

    def output(self, t: float, x, u: float = 0.0, params: Mapping[str, float] | None = None
               ) -> float:
        """``h(t, x, u, p)``."""
        return float(self._h(float(t), np.ascontiguousarray(x, dtype=float), float(u),
                             self.param_vector(params)))

    def jacobians(self, x, u: float, params: Mapping[str, float] | None = None,
                  t: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """``(A, B, C, D)`` at ``(x, u)``: exact for expressions, else central differences.

        Returns
        -------
        A : ndarray (n, n)
        B, C : ndarray (n,)
        D : float
        """
        x = np.asarray(x, dtype=float)
        n = self.order
        if self.expressions is not None:
            jf = self.expressions.functions(jacobians=True)
            p = self.param_vector(params)
            A = np.zeros((n, n))
            B = np.zeros(n)
            C = np.zeros(n)
            jf["dfdx"](t, x, u, p, A)
            jf["dfdu"](t, x, u, p, B)
            jf["dhdx"](t, x, u, p, C)
            return A, B, C, float(jf["dhdu"](t, x, u, p))
        A = np.zeros((n, n))
        C = np.zeros(n)
        for j in range(n):
            hj = 1e-6 * max(1.0, abs(x[j]))
            xp, xm = x.copy(), x.copy()
            xp[j] += hj
            xm[j] -= hj
            A[:, j] = (self.rhs(t, xp, u, params) - self.rhs(t, xm, u, params)) / (2 * hj)
            C[j] = (self.output(t, xp, u, params) - self.output(t, xm, u, params)) / (2 * hj)
        hu = 1e-6 * max(1.0, abs(u))
        B = (self.rhs(t, x, u + hu, params) - self.rhs(t, x, u - hu, params)) / (2 * hu)
        D = (self.output(t, x, u + hu, params) - self.output(t, x, u - hu, params)) / (2 * hu)
        return A, B, C, float(D)

    def operating_point(self, r: float, params: Mapping[str, float] | None = None,
                        guess: Sequence[float] | None = None) -> tuple[np.ndarray, float]:
        """An equilibrium ``(x*, u*)`` with ``f(0, x*, u*, p) = 0`` and ``h(x*) = r``.

        Solves the n + 1 equations in n + 1 unknowns by ``scipy.optimize.root`` from
        ``guess`` (default: ``x0`` and ``u = 0``), then from a few other starts.

        Raises
        ------
        PlantError
            When no solution is found to a residual of 1e-9.
        """
        from scipy import optimize

        n = self.order

        def residual(z):
            x, u = z[:n], z[n]
            return np.append(self.rhs(0.0, x, u, params), self.output(0.0, x, u, params) - r)

        starts = [np.append(self.x0, 0.0) if guess is None else
                  np.asarray(guess, dtype=float).reshape(-1)]
        if starts[0].shape[0] != n + 1:
            raise PlantError(f"{self.name}: operating-point guess needs {n + 1} values "
                             f"(x then u), got {starts[0].shape[0]}")
        starts += [np.full(n + 1, v) for v in (0.0, r, 1.0, -1.0)]
        best = None
        for z0 in starts:
            with np.errstate(all="ignore"):
                try:
                    sol = optimize.root(residual, z0, method="hybr", tol=1e-14)
                except (ValueError, ArithmeticError):
                    continue
            res = np.max(np.abs(residual(sol.x))) if np.all(np.isfinite(sol.x)) else np.inf
            if np.isfinite(res) and (best is None or res < best[0]):
                best = (res, sol.x)
            if res <= 1e-9:
                break
        if best is None or not best[0] <= 1e-9:
            raise PlantError(f"{self.name}: no operating point with f = 0 and y = {r!r} was "
                             "found (residual "
                             f"{'n/a' if best is None else f'{best[0]:.3g}'}); give one as "
                             "x and u")
        z = best[1]
        return z[:n].copy(), float(z[n])

    def linearize(self, x, u: float, params: Mapping[str, float] | None = None) -> LTIPlant:
        """The plant linearised at ``(x, u)``, with its delays, as an :class:`LTIPlant`.

        Raises
        ------
        PlantError
            When ``dh/du`` is not zero there (the loop needs a strictly proper plant).
        """
        A, B, C, D = self.jacobians(x, u, params)
        if abs(D) > 1e-12:
            raise PlantError(f"{self.name}: dh/du = {D!r} at the operating point; the output "
                             "must not depend on u")
        try:
            return LTIPlant.from_ss(A, B, C, 0.0, self.input_delay, self.output_delay,
                                    self.name)
        except ValueError as e:
            raise PlantError(str(e)) from None


_PLANT_CACHE: dict[tuple, NonlinearPlant] = {}
# the store is shared by every thread of the process (a tuner's computation beside a
# notebook's run, a Dask worker's threads): looking through it while another thread
# inserts raised "dictionary changed size during iteration"
_PLANT_CACHE_LOCK = threading.RLock()


def cached_expression_plant(states, f, y, x0, params, input_delay, output_delay, substeps):
    """:meth:`NonlinearPlant.from_expressions`, remembered by its definition.

    Parsing with sympy costs milliseconds; a batch re-validates the same plant for every
    parameter set, so plants are kept by their definition (values included: they are part
    of the object), and one with other values reuses the parsed form.  The store is
    bounded: a long sweep of ``plant.params.*`` clears it now and then.  Safe to call from
    several threads at once (one lookup or insertion at a time).
    """
    key = (states, f, y, x0, params, input_delay, output_delay, substeps)
    with _PLANT_CACHE_LOCK:
        return _cached_plant(key, states, f, y, x0, params, input_delay, output_delay,
                             substeps)


def _cached_plant(key, states, f, y, x0, params, input_delay, output_delay, substeps):
    hit = _PLANT_CACHE.get(key)
    if hit is None:
        shape = (states, f, y, tuple(n for n, _ in params))
        base = next((p for k, p in _PLANT_CACHE.items()
                     if k[:3] + (tuple(n for n, _ in k[4]),) == shape), None)
        if base is not None:  # same expressions, other values: reuse the parsed form
            hit = base.with_values(x0, dict(params), input_delay, output_delay, substeps)
        else:
            hit = NonlinearPlant.from_expressions(list(states), list(f), y, x0, dict(params),
                                                  input_delay, output_delay, substeps)
        if len(_PLANT_CACHE) > 256:
            _PLANT_CACHE.clear()
        _PLANT_CACHE[key] = hit
    return hit


def simulate_open_loop(plant, u: np.ndarray, dt: float,
                       params: Mapping[str, float] | None = None) -> np.ndarray:
    """Open-loop response of any plant to input samples ``u`` (each held for one step).

    Parameters
    ----------
    plant : NonlinearPlant or LTIPlant
        An LTI plant uses its exact ZOH step (:func:`tdeadrc.plants.lti.simulate_open_loop`);
        a nonlinear one the RK4 step of the closed loop, from its state ``x0``.
    u : ndarray, shape (N,)
        Plant input samples.
    dt : float
        Step [s].
    params : dict, optional
        Parameter overrides (nonlinear plants).

    Returns
    -------
    ndarray, shape (N,)
        ``y[k] = y(k dt)`` with the plant's delays; NaN from the step on which the state
        stopped being finite.
    """
    if isinstance(plant, LTIPlant):
        from .lti import simulate_open_loop as lti_open_loop

        return lti_open_loop(plant, u, dt)
    n_in = delay_samples(plant.input_delay, dt, "plant.input_delay")
    n_out = delay_samples(plant.output_delay, dt, "plant.output_delay")
    u = np.ascontiguousarray(u, dtype=float)
    y = np.zeros_like(u)
    P = plant.param_table([params])
    done = plant.module().open_loop(P, plant.x0.copy(), u, n_in, n_out, float(dt), y)
    if done < u.shape[0]:
        y[done + n_out:] = np.nan
    return y
