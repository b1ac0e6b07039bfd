"""A nonlinear plant's output and step as compiled functions the closed loop calls.

A nonlinear plant's RK4 step (:func:`tdeadrc.plants.nonlinear.integrator_source`) is
compiled on its own, as two C-callable functions of its generated module, and handed to
the closed loop as arguments (numba first-class functions):

* ``output(prow, x, t, u) -> y``: the undelayed output of the plant segment whose row of
  the parameter table starts at ``prow``;
* ``advance(prow, ed, x, u, w_state, out, t, dt, work) -> finite``: one step of length
  ``dt`` with ``u`` held, ``out`` receiving the new state (``ed``: that segment's row of
  the state-hysteresis column ``Ed``, ``work``: the ``(5, n)`` scratch).

Arrays travel as pointers to their first element (:func:`item_pointer`): passing numba
arrays through a function pointer costs a dozen words per array and their reference
counts; a pointer costs one.  The loop is then compiled once per controller structure and
state count, not once per plant: a new plant expression compiles only these two small
functions (well under a second) instead of the whole loop (5-15 s), and every plant of
that order shares the loop in numba's cache.  The floats are the same: the step is the
same text, compiled without fast-math, so an indirect call changes no operation.
The price is one indirect call per output and per step, a few ns per step.

:class:`PlantCalls` calls the same two machine-code functions from Python (through
ctypes), for work done after a run that must repeat the loop's plant exactly: the replay
of a stopped run (:mod:`tdeadrc.sim.diagnosis`).  Being the functions the loop called, they
give its floats by construction, and nothing is compiled for it: they exist as soon as the
plant's module is loaded.

:func:`nonlinear_output` and :func:`nonlinear_advance` take the places of
:func:`tdeadrc.plants.lti.lti_output` and :func:`tdeadrc.plants.lti.lti_advance` in the
loop template (with their signatures, spliced in the same way); the functions they call,
``plant_output_fn`` and ``plant_advance_fn``, are the first parameters of the loop that
:func:`tdeadrc.sim.loop.loop_for` generates.
"""

from __future__ import annotations

import ctypes
from typing import Sequence

import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

_F = types.float64
_PTR = types.CPointer(types.float64)

#: ``output(prow, x, t, u) -> y`` (see the module's docstring)
OUTPUT_SIG = _F(_PTR, _PTR, _F, _F)
#: ``advance(prow, ed, x, u, w_state, out, t, dt, work) -> finite``
ADVANCE_SIG = types.boolean(_PTR, _PTR, _PTR, _F, _F, _PTR, _F, _F, _PTR)

#: numba types of the two functions, as the loop's first parameters
OUTPUT_TYPE = types.FunctionType(OUTPUT_SIG)
ADVANCE_TYPE = types.FunctionType(ADVANCE_SIG)

#: names of the loop's parameters that receive them
FUNCTION_PARAMS = ("plant_output_fn", "plant_advance_fn")


@intrinsic
def item_pointer(typingctx, arr, i):
    """Pointer to ``arr[i, 0, ...]`` (``arr[i]`` of a vector), unchecked: ``i`` must be a
    valid row (the segment index, or 0 of a non-empty array)."""
    if not isinstance(arr, types.Array) or not isinstance(i, types.Integer):
        return None
    sig = types.CPointer(arr.dtype)(arr, i)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        idx = context.cast(builder, args[1], signature.args[1], types.intp)
        zero = ir.Constant(idx.type, 0)
        return cgutils.get_item_pointer(context, builder, aryty, ary,
                                        [idx] + [zero] * (aryty.ndim - 1))

    return sig, codegen


def nonlinear_output(C, P, seg, x, t, u):
    """Undelayed output of segment ``seg`` through the plant's compiled ``output``
    (the signature of :func:`tdeadrc.plants.lti.lti_output`; ``C`` unused)."""
    return plant_output_fn(item_pointer(P, seg), item_pointer(x, 0), t, u)  # noqa: F821


def nonlinear_advance(Ad, Bd, Ed, P, seg, x, u, w_state, out, t, dt, work):
    """One RK4 step of segment ``seg`` through the plant's compiled ``advance`` (the
    signature of :func:`tdeadrc.plants.lti.lti_advance`; ``Ad``, ``Bd`` unused)."""
    return plant_advance_fn(item_pointer(P, seg), item_pointer(Ed, seg),  # noqa: F821
                            item_pointer(x, 0), u, w_state, item_pointer(out, 0), t, dt,
                            item_pointer(work, 0))


_VP, _D = ctypes.c_void_p, ctypes.c_double
#: the C prototypes of OUTPUT_SIG and ADVANCE_SIG, with the pointers as plain addresses
_OUTPUT_PROTO = ctypes.CFUNCTYPE(_D, _VP, _VP, _D, _D)
_ADVANCE_PROTO = ctypes.CFUNCTYPE(ctypes.c_bool, _VP, _VP, _VP, _D, _D, _VP, _D, _D, _VP)


class PlantCalls:
    """A nonlinear plant's compiled ``output`` and ``advance`` (the ``c_output`` and
    ``c_advance`` of its generated module, the functions the closed loop calls), called
    from Python on a segment table.

    Parameters
    ----------
    module
        The plant's generated module (:meth:`tdeadrc.plants.nonlinear.NonlinearPlant.module`).
    P : ndarray (S, n_params + 1)
        The segments' rows of substeps and parameters (``CompiledRun.seg_P``).
    Ed : ndarray (S, n)
        The segments' state-hysteresis columns (``PlantSchedule.Ed``).
    """

    def __init__(self, module, P: np.ndarray, Ed: np.ndarray):
        # contiguous float64 copies held here: the functions read them through addresses
        self._P = np.array(P, dtype=np.float64, order="C")
        self._Ed = np.array(Ed, dtype=np.float64, order="C")
        n = self._Ed.shape[1]
        self._rows = [(self._P.ctypes.data + s * self._P.strides[0],
                       self._Ed.ctypes.data + s * self._Ed.strides[0])
                      for s in range(self._P.shape[0])]
        # two state buffers a step goes between, and the step's scratch
        self._buf = np.zeros((2, n))
        self._work = np.zeros((5, n))
        self._addr = (self._buf[0].ctypes.data, self._buf[1].ctypes.data,
                      self._work.ctypes.data)
        self._output = _OUTPUT_PROTO(module.c_output.address)
        self._advance = _ADVANCE_PROTO(module.c_advance.address)

    def _row(self, seg: int) -> tuple[int, int]:
        if not 0 <= seg < len(self._rows):
            raise IndexError(f"segment {seg} of {len(self._rows)}")
        return self._rows[seg]

    def output(self, seg: int, x: np.ndarray, t: float, u: float) -> float:
        """Undelayed output ``h(t, x, u, p)`` of segment ``seg`` at state ``x``, time
        ``t`` [s] and input ``u``."""
        self._buf[0] = x
        return float(self._output(self._row(seg)[0], self._addr[0], float(t), float(u)))

    def trajectory(self, x0: np.ndarray, segs: Sequence[int], held: Sequence[float],
                   w_state: Sequence[float], dt: float, xs: np.ndarray) -> None:
        """States at the start of steps ``0 … k`` into ``xs`` (``k + 1`` rows): from
        ``x0`` at ``t = 0``, step ``j`` in segment ``segs[j]`` with ``held[j]`` held and
        ``w_state[j]`` (the state hysteresis), each step from where the last ended: the
        loop's own steps, without copying the state in and out of every call."""
        adv, rows, buf = self._advance, self._rows, self._buf
        a, b, w = self._addr
        buf[0] = x0
        xs[0] = x0
        for j in range(xs.shape[0] - 1):
            prow, ed = rows[segs[j]]
            adv(prow, ed, a, held[j], w_state[j], b, j * dt, dt, w)
            xs[j + 1] = buf[1 if j % 2 == 0 else 0]
            a, b = b, a


__all__ = ["ADVANCE_SIG", "ADVANCE_TYPE", "FUNCTION_PARAMS", "OUTPUT_SIG", "OUTPUT_TYPE",
           "PlantCalls", "item_pointer", "nonlinear_advance", "nonlinear_output"]
