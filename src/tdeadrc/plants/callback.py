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

:func:`nonlinear_output` and :func:`nonlinear_advance` take the places of
:func:`tdeadrc.plants.lti.lti_output` and :func:`tdeadrc.plants.lti.lti_advance` in the
loop template (with their signatures, spliced in the same way); the functions they call,
``plant_output_fn`` and ``plant_advance_fn``, are the first parameters of the loop that
:func:`tdeadrc.sim.loop.loop_for` generates.
"""

from __future__ import annotations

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


__all__ = ["ADVANCE_SIG", "ADVANCE_TYPE", "FUNCTION_PARAMS", "OUTPUT_SIG", "OUTPUT_TYPE",
           "item_pointer", "nonlinear_advance", "nonlinear_output"]
