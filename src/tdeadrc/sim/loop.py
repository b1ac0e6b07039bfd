"""The closed loop: plant, controller and actuator of one run, compiled, in one place.

:func:`run_loop` is the single compiled implementation that every path uses (one run,
batches, tuning, sweeps, the checks of the linear analysis).  Scalar settings arrive packed
in two vectors laid out as :mod:`tdeadrc.sim.layout` says (re-exported here for the
callers); :mod:`tdeadrc.sim.build` builds them from a validated configuration.

One step ``k`` (``t = k dt``), in this order (SPEC §11):

1. plant output through its output delay (+ output disturbance); divergence check;
2.–8. the controller sample (only on the steps ``k`` that are multiples of the controller's
   sample time ``Ts = ip[I_NS] dt``; in between its outputs are held, a zero-order hold),
   :func:`tdeadrc.sim.controller.controller_step`: predictor
   outputs, tracking differentiator, NLSEF and control law, TDE, actuator limits (with
   anti-windup), ESO, TD and ESPO updates; for the PID family (``ip[I_PID] != 0``)
   :func:`tdeadrc.sim.controller.pid_step` instead (Smith model, PID, limits);
9. actuator: Duhem hysteresis and input disturbances → plant input ``u_p``;
10. plant ZOH step through its input delay, on the realisation in force at step ``k``.

The loop allocates its state and ring buffers once, before the first step; the steps
themselves allocate nothing.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..blocks.delay import new_ring, ring_read, ring_write
from ..blocks.disturbance import state_disturbance
from ..blocks.hysteresis import duhem_step
from ..plants.callback import FUNCTION_PARAMS, nonlinear_advance, nonlinear_output
from ..plants.lti import lti_advance, lti_output
from .codegen import splice, unpacked_names
from .controller import (ADRC, controller_rings, controller_settings, controller_step,
                         pid_settings, pid_step)
from .layout import *  # noqa: F401,F403  (the layouts, for the loop's callers)
from .layout import (F_ALPHA, F_BETA, F_BOUND, F_DEXP, F_DT, F_DU, F_GAMMA, F_RATE, F_TS,
                     F_Z01, F_Z02, F_Z03, H_ADDITIVE, H_OFF, H_SERIES, H_STATE, I_DIDX,
                     I_DSTATE, I_HMETH, I_HYST, I_N, I_NS, I_PID, I_REFD, R_DHAT, R_E, R_R, R_U,
                     R_UA, R_UP, R_USAT, R_W, R_Y, R_YHAT, R_Z1, R_Z2, R_Z3, R_ZETA)


def _run_loop_template(fp: np.ndarray, ip: np.ndarray,
             seg_start: np.ndarray, seg_Ad: np.ndarray, seg_Bd: np.ndarray,
             seg_Ed: np.ndarray, seg_C: np.ndarray, seg_nin: np.ndarray,
             seg_nout: np.ndarray,
             P_Phi: np.ndarray, P_Gu: np.ndarray, P_Gi: np.ndarray, P_c: np.ndarray,
             P_g: np.ndarray,
             ref: np.ndarray, d_in: np.ndarray, d_out: np.ndarray,
             seg_P: np.ndarray, x0: np.ndarray,
             y_out: np.ndarray, rec: np.ndarray, eff: np.ndarray) -> int:
    """Simulate the closed loop for ``ip[I_N]`` steps.

    Parameters
    ----------
    fp, ip : ndarray
        Packed float and integer settings (layouts ``F_*`` and ``I_*``).
    seg_start, seg_Ad, seg_Bd, seg_Ed, seg_C, seg_nin, seg_nout : ndarray
        Plant segments: first step, ZOH matrices, output row, input/output delay [samples].
    P_Phi, P_Gu, P_Gi, P_c, P_g : ndarray
        Predictor observer ``ξ⁺ = Φξ + Γu u + Γi (y − ŷ)``, ``ŷ = c·ξ(t − τd)``, ``δ̂ = g·ξ``.
    ref, d_in, d_out : ndarray, shape (N,)
        Reference, plant-input disturbance and output disturbance samples.  With
        ``ip[I_REFD]`` (``reference.derivatives = "profile"``) ``ref`` has shape ``(3N,)``:
        ``r``, then ``dr/dt``, then ``d²r/dt²``.
    seg_P : ndarray, shape (S, n_params + 1)
        Nonlinear plants: per segment, the parameter vector ``p`` followed by the number of
        RK4 substeps per step (LTI plants: shape (S, 1), unused).
    x0 : ndarray, shape (n,)
        Initial plant state.
    y_out : ndarray, shape (N,)
        Receives the measured output.
    rec : ndarray, shape (N, NREC) or (0, NREC)
        Receives every channel of :data:`CHANNELS` when it has ``N`` rows.
    eff : ndarray, shape (NEFF,)
        Receives the control-effort indices of :data:`EFFORT_METRICS` of a completed run
        (left untouched when the run stops early): accumulated step by step, so they need
        no recorded channel (batches keep none).

    Returns
    -------
    int
        ``N`` when the run completed; otherwise the step at which the output left the
        bound ``fp[F_BOUND]`` or became non-finite, or the command or the plant state
        became non-finite (the run is unstable and every array is valid only before that
        step).
    """
    N = ip[I_N]
    f, iflags = controller_settings(fp, ip)
    f_pid, i_pid = pid_settings(fp, ip)
    adrc = ip[I_PID] == ADRC
    gamma = fp[F_GAMMA]
    alpha = fp[F_ALPHA]
    beta = fp[F_BETA]
    dexp = fp[F_DEXP]
    du = fp[F_DU]
    bound = fp[F_BOUND]
    hyst = ip[I_HYST]
    hmeth = ip[I_HMETH]
    dstate = ip[I_DSTATE] != 0
    didx = ip[I_DIDX]
    record = rec.shape[0] >= N
    refd = ip[I_REFD] != 0
    rd1 = 0.0
    rd2 = 0.0

    n = x0.shape[0]
    S = seg_start.shape[0]
    m = P_Phi.shape[0]
    x = x0.copy()
    xn = np.zeros(n)
    work = np.zeros((5, n))    # scratch of a nonlinear plant's integrator
    dt = fp[F_DT]
    u_del = 0.0                # plant input held over the previous step
    xi = np.zeros(m)
    xin = np.zeros(m)
    max_out = 0
    max_in = 0
    for s in range(S):
        max_out = max(max_out, seg_nout[s])
        max_in = max(max_in, seg_nin[s])
    y_und = new_ring(max_out)
    u_plant = new_ring(max_in)
    y_ring, ua_ring, u_ring, ydd_ring, yh_ring = controller_rings(ip)

    z1 = fp[F_Z01] if adrc else 0.0
    z2 = fp[F_Z02] if adrc else 0.0
    z3 = fp[F_Z03] if adrc else 0.0
    z4 = 0.0         # fourth ESO state (third-order ADRC only)
    v1 = 0.0
    v2 = 0.0
    v_lim = 0.0      # limiter output of the previous step (the rate limit's memory)
    w = 0.0
    v_prev = 0.0
    # control-effort accumulators (EFFORT_METRICS), over the actuator-limited command va
    e_peak = 0.0     # max |va|
    e_tv = 0.0       # sum |va_k - va_(k-1)|
    e_u2 = 0.0       # sum va^2 (times dt at the end)
    e_sat = 0        # steps with u != va (the limits acted)
    va_last = 0.0
    # the same three over the command u before the limits (the *_cmd indices)
    c_peak = 0.0
    c_tv = 0.0
    c_u2 = 0.0
    u_last = 0.0
    # controller sample and hold: it runs when `hold` reaches 0, as sample `kc`
    ns = max(ip[I_NS], 1)
    hold = 0
    kc = 0
    u = 0.0
    va = 0.0
    u_a = 0.0
    y_hat = 0.0
    d_hat = 0.0
    zeta = 0.0
    z1k = 0.0
    z2k = 0.0
    z3k = 0.0
    seg = 0
    for k in range(N):
        while seg + 1 < S and k >= seg_start[seg + 1]:
            seg += 1
        tk = k * dt
        # 1. measured output
        y_p = plant_output(seg_C, seg_P, seg, x, tk, u_del)
        ring_write(y_und, k, y_p)
        y = ring_read(y_und, k, seg_nout[seg]) + d_out[k]
        if not (abs(y) <= bound):
            return k
        y_out[k] = y
        # 2.-8. the controller (ADRC family, or PID / Smith predictor), every Ts
        if hold == 0:
            hold = ns
            if refd:
                rd1 = ref[N + k]
                rd2 = ref[2 * N + k]
            if adrc:
                (u, va, z1, z2, z3, v1, v2, v_lim, z4, u_a, y_hat, d_hat, zeta, z1k, z2k,
                 z3k) = controller_step(f, iflags, P_Phi, P_Gu, P_Gi, P_c, P_g, xi, xin,
                                        y_ring, ua_ring, u_ring, ydd_ring, yh_ring, kc, ref[k],
                                        rd1, rd2, y, z1, z2, z3, v1, v2, v_lim, z4, False, 0.0)
            else:
                (u, va, z1, z2, z3, v1, v2, v_lim, z4, u_a, y_hat, d_hat, zeta, z1k, z2k,
                 z3k) = pid_step(f_pid, i_pid, P_Phi, P_Gu, P_Gi, P_c, P_g, xi, xin, y_ring,
                                 ua_ring, u_ring, ydd_ring, yh_ring, kc, ref[k], rd1, rd2, y,
                                 z1, z2, z3, v1, v2, v_lim, z4, False, 0.0)
            kc += 1
        hold -= 1
        a_va = abs(va)
        if a_va > e_peak:
            e_peak = a_va
        if k > 0:
            e_tv += abs(va - va_last)
        va_last = va
        e_u2 += va * va
        if u != va:
            e_sat += 1
        a_u = abs(u)
        if a_u > c_peak:
            c_peak = a_u
        if k > 0:
            c_tv += abs(u - u_last)
        u_last = u
        c_u2 += u * u
        # 9. actuator
        if hyst != H_OFF:
            w = duhem_step(hmeth, w, v_prev, va, gamma, alpha, beta)
            v_prev = va
        if hyst == H_SERIES:
            up = w
        elif hyst == H_ADDITIVE:
            up = va + w
        else:
            up = va
        up += d_in[k]
        if dstate:
            up += state_disturbance(x, didx, dexp, va, du)
        # 10. plant
        ring_write(u_plant, k, up)
        u_del = ring_read(u_plant, k, seg_nin[seg])
        w_state = w if hyst == H_STATE else 0.0
        finite = plant_advance(seg_Ad, seg_Bd, seg_Ed, seg_P, seg, x, u_del, w_state, xn,
                               tk, dt, work)
        for i in range(n):
            x[i] = xn[i]
        if not finite:
            return k
        if record:
            rec[k, R_Y] = y
            rec[k, R_U] = u
            rec[k, R_UA] = u_a
            rec[k, R_UP] = up
            rec[k, R_Z1] = z1k
            rec[k, R_Z2] = z2k
            rec[k, R_Z3] = z3k
            rec[k, R_YHAT] = y_hat
            rec[k, R_DHAT] = d_hat
            rec[k, R_ZETA] = zeta
            rec[k, R_W] = w
            rec[k, R_USAT] = va
            rec[k, R_R] = ref[k]
            rec[k, R_E] = ref[k] - y
        if not math.isfinite(u):
            return k
    dt = fp[F_DT]
    eff[0] = e_peak
    eff[1] = e_tv
    eff[2] = e_u2 * dt
    eff[3] = e_sat * dt
    eff[4] = c_peak
    eff[5] = c_tv
    eff[6] = c_u2 * dt
    return N


#: control-effort indices :func:`run_loop` writes to ``eff`` (in this order), over the whole
#: run.  The first four are of the limited command ``u_sat``, the signal the plant's
#: actuator receives (after the saturation and rate limits), and are *the* effort of a run
#: everywhere (single runs, batches, tuning, comparisons, reports): ``peak_u = max
#: |u_sat|``; ``tv_u = Σ |Δu_sat|`` (total variation, per sample); ``int_u2 = Σ u_sat² dt``
#: [unit²·s, rectangle rule]; ``sat_time`` = time with ``u ≠ u_sat`` (the limits acted)
#: [s].  ``peak_u_cmd``, ``tv_u_cmd``, ``int_u2_cmd`` are the same sums over the
#: controller's command ``u`` before the limits (equal to the first three without limits).
EFFORT_METRICS = ("peak_u", "tv_u", "int_u2", "sat_time", "peak_u_cmd", "tv_u_cmd",
                  "int_u2_cmd")
NEFF = len(EFFORT_METRICS)


#: locals of the loop and of the controller samples (under their splice prefix) that fix the
#: *structure* of a run: which blocks act and which branch of each.  Numbers (gains,
#: delays, limits) are not among them, so one specialised loop serves every run, batch set
#: and tuning candidate of a structure.
LOOP_FLAGS = ("adrc", "hyst", "hmeth", "dstate")
ADRC_FLAGS = ("td_kind", "nlsef_kind", "law", "eso_in_kind", "peso", "espo_in_kind",
              "tde_kind", "ydd_kind", "sat", "aw", "rate_on", "order", "zoh", "init_out",
              "profile")
PID_FLAGS = ("aw_kind", "smith", "fsp", "sat", "rate_on")


def _plain(v):
    return bool(v) if isinstance(v, (bool, np.bool_)) else int(v)


#: controller flags fixed already at the ``"family"`` level: they choose between
#: different sets of states and code paths (ESO order, its discretisation and start,
#: the reference feedforward) rather than a branch inside one, are rarely varied within
#: a batch, and leaving them out shrinks the loop that has to be compiled by a third
#: (11.8 s → 7.5 s of compilation for the paper's ADRC loop).
FAMILY_FLAGS = ("order", "zoh", "init_out", "profile")

#: the two levels of specialisation.  ``"family"``: the controller family (ADRC or PID)
#: and, for ADRC, :data:`FAMILY_FLAGS`; one loop serves all of the paper's twelve ADRC
#: structures.  ``"structure"``: every flag of :data:`LOOP_FLAGS`, :data:`ADRC_FLAGS` and
#: :data:`PID_FLAGS`; the faster loop (about 6 % fewer ns per step than the family
#: loop) and the smaller one to compile, but one compilation (then cached on disk) per
#: structure.  Both levels also fix the plant's and the predictor's state counts
#: (:func:`dims`); at the family level a run without a predictor takes its family's
#: count (:func:`tdeadrc.sim.build.loop_predictor_states`), so one loop serves them all.
#: :func:`tdeadrc.sim.build.specialisation` chooses per run: the
#: structure's own loop for the only controller of its family in a scenario, the shared
#: family loop when there are several.  Large batches take the structure's loop anyway
#: (see :data:`STRUCTURE_STEPS`).  :data:`SPECIALISE` is the level :func:`structure`
#: takes when it is given none.
SPECIALISE = "family"
SPECIALISE_LEVELS = ("family", "structure")

#: a batch of at least this many steps in all (sets × steps per set) runs the loop
#: specialised for its whole structure whatever level its runs have, with a nonlinear
#: plant's step spliced in (``spliced_plant``): its ~6 % per step (~7 % more for a
#: nonlinear plant) pays for a one-time compilation (cached on disk for the next batch)
#: within a few such batches, and tuning and sweeps run many.
STRUCTURE_STEPS = 20_000_000


def structure(fp: np.ndarray, ip: np.ndarray, level: str | None = None
              ) -> tuple[tuple[str, object], ...]:
    """The structure of a run as ``(local name, value)`` pairs (see :data:`LOOP_FLAGS`).

    ``level`` is one of :data:`SPECIALISE_LEVELS` (default :data:`SPECIALISE`).  The
    controller's flags are taken from the very tuples :func:`controller_settings` and
    :func:`pid_settings` build (run as plain Python here), matched by position to the
    names :func:`controller_step` and :func:`pid_step` unpack them into; only the family
    that runs is included, and the hysteresis method only when hysteresis is on.
    """
    level = SPECIALISE if level is None else level
    if level not in SPECIALISE_LEVELS:
        raise ValueError(f"specialisation level = {level!r}: must be one of "
                         f"{', '.join(SPECIALISE_LEVELS)}")
    # a batch asks for the structure of every set: the flags read ``ip`` and, of ``fp``,
    # only whether the rate limit per sample is finite (a test checks that no other
    # entry of fp changes them)
    key = (level, ip.tobytes(), bool(fp[F_RATE] * fp[F_TS] < math.inf))
    hit = _STRUCTURES.get(key)
    if hit is None:
        if len(_STRUCTURES) >= 512:
            _STRUCTURES.clear()
        hit = _STRUCTURES[key] = _structure(fp, ip, level)
    return hit


_STRUCTURES: dict[tuple, tuple] = {}


def _structure(fp: np.ndarray, ip: np.ndarray, level: str) -> tuple[tuple[str, object], ...]:
    adrc = bool(ip[I_PID] == ADRC)
    if level == "family":
        out = [("adrc", adrc)]
        if adrc:
            out += _controller_flags(controller_step, controller_settings, fp, ip,
                                     FAMILY_FLAGS)
        return tuple(out)
    hyst = int(ip[I_HYST])
    out = [("adrc", adrc), ("hyst", hyst), ("dstate", bool(ip[I_DSTATE] != 0))]
    if hyst != H_OFF:
        out.append(("hmeth", int(ip[I_HMETH])))
    if adrc:
        out += _controller_flags(controller_step, controller_settings, fp, ip, ADRC_FLAGS)
    else:
        out += _controller_flags(pid_step, pid_settings, fp, ip, PID_FLAGS)
    return tuple(out)


def _controller_flags(fn, settings, fp: np.ndarray, ip: np.ndarray,
                      wanted: tuple[str, ...]) -> list[tuple[str, object]]:
    flags = settings.py_func(fp, ip)[1]
    names = unpacked_names(fn, "i")
    return [(_flag_name(fn, n), _plain(v)) for n, v in zip(names, flags) if n in wanted]


def _flag_name(fn, name: str) -> str:
    """The name a flag of ``fn`` (controller_step, pid_step) has in the spliced loop."""
    return f"_{fn.__name__}_{name}"


def _shapes(n: int, m: int) -> dict[str, tuple[int | None, ...]]:
    """The arrays of :func:`_run_loop_template` whose lengths :func:`loop_for` fixes, for
    ``n`` plant and ``m`` predictor states (``None``: a length that stays a run-time
    value, the number of plant segments)."""
    return {"x0": (n,), "x": (n,), "xn": (n,), "work": (None, n),
            "seg_Ad": (None, n, n), "seg_Bd": (None, n), "seg_Ed": (None, n),
            "seg_C": (None, n), "P_Phi": (m, m), "P_Gu": (m,), "P_Gi": (m,), "P_c": (m,),
            "P_g": (m,), "xi": (m,), "xin": (m,)}


def dims(x0: np.ndarray, P_Phi: np.ndarray) -> tuple[int, int]:
    """``(n, m)``: the plant's state count and the predictor's (the lengths of ``x0`` and
    ``P_Phi``), what :func:`loop_for` specialises a loop for besides its structure."""
    return int(x0.shape[0]), int(P_Phi.shape[0])


def loop_for(plant_module=None, structure: tuple | None = None,
             dims: tuple[int, int] | None = None, spliced_plant: bool = False) -> "Callable":
    """The closed loop specialised for a plant and, optionally, a structure and the sizes
    of the plant and predictor states.

    Parameters
    ----------
    plant_module : module, optional
        A generated plant module (:func:`tdeadrc.plants.nonlinear.NonlinearPlant.module`)
        defining ``plant_output`` and ``plant_advance`` (RK4 under a zero-order hold) around
        the plant's compiled ``f`` and ``h``; None for the exact ZOH step of LTI plants.
    structure : tuple, optional
        :func:`structure` of the runs it is for: those flags become compile-time
        constants and the branches they rule out are left out of the compiled code.
        None: the general loop, which reads every flag at run time.
    dims : (int, int), optional
        :func:`dims` of the runs it is for: the state counts become compile-time
        constants, so the loops over the states (plant step, predictor update, outputs)
        have constant trip counts and are unrolled (:func:`tdeadrc.sim.codegen.fix_shapes`);
        the loop refuses arrays of other lengths (``ValueError``).  Only with a
        ``structure``.  None: lengths read at run time.
    spliced_plant : bool
        A nonlinear plant's step spliced into the loop instead of called through its
        compiled functions: about 7 % fewer ns per step, for one compilation of a loop
        per plant (cached); what a large batch takes (:data:`STRUCTURE_STEPS`).  The
        same floats either way.

    Returns
    -------
    function
        Same signature and step order as :data:`run_loop`; written under the compiled-code
        cache, named by the digest of its text, so that another process loads it from the
        cache instead of compiling it.  For a nonlinear plant a :class:`PlantLoop`: the
        loop of the structure and state counts, shared by every nonlinear plant, bound to
        this plant's compiled functions.
    """
    if structure is None:
        dims = None
    spliced_plant = bool(spliced_plant and plant_module is not None)
    key = (None if plant_module is None else plant_module.__name__, structure, dims,
           spliced_plant)
    hit = _LOOPS.get(key)
    if hit is None:
        decorator = "tdeadrc._jit:jit_loop"
        if plant_module is None:
            plant = {"plant_output": lti_output, "plant_advance": lti_advance}
        elif spliced_plant:
            plant = {"plant_output": plant_module.plant_output,
                     "plant_advance": plant_module.plant_advance}
            decorator = plant_module.DECORATOR + "_loop"   # jit_loop or jit_nocache_loop
        else:   # the plant's compiled functions are arguments (tdeadrc.plants.callback)
            plant = {"plant_output": nonlinear_output, "plant_advance": nonlinear_advance}
        pointers = plant_module is not None and not spliced_plant
        hit = splice(_run_loop_template, {"controller_step": controller_step,
                                          "pid_step": pid_step, **plant},
                     "run_loop", decorator, dict(structure) if structure else None,
                     _shapes(*dims) if dims else None,
                     FUNCTION_PARAMS if pointers else ())
        if pointers:
            hit = PlantLoop(hit, (plant_module.c_output, plant_module.c_advance))
        _LOOPS[key] = hit
        _ORIGIN[hit] = (plant_module, structure, dims)
    return hit


class PlantLoop:
    """The closed loop of a nonlinear plant: the loop compiled for a structure and a state
    count, which every nonlinear plant shares, bound to one plant's compiled output and
    step (:mod:`tdeadrc.plants.callback`).

    Called with the arguments of :data:`run_loop`.  A new plant therefore compiles its two
    small functions, not a loop; its parameters, delays and segments are data.
    """

    __slots__ = ("dispatcher", "bound_args")

    def __init__(self, dispatcher: "Callable", plant_fns: tuple) -> None:
        self.dispatcher = dispatcher      # the compiled loop (numba dispatcher)
        self.bound_args = plant_fns       # its first arguments (FUNCTION_PARAMS)

    def __call__(self, *args):
        return self.dispatcher(*self.bound_args, *args)

    @property
    def overloads(self):
        """The compiled loop's compiled versions (see :func:`tdeadrc._jit.compile_once`)."""
        return self.dispatcher.overloads


def restructured(kernel: "Callable", fp: np.ndarray, ip: np.ndarray,
                 level: str | None = None, spliced_plant: bool = False) -> "Callable":
    """The loop of :func:`loop_for` for the same plant (and state counts) as ``kernel``,
    specialised for the structure of the settings ``(fp, ip)`` at ``level`` (see
    :func:`structure`; ``kernel`` itself when that is its structure), with a nonlinear
    plant's step spliced in when ``spliced_plant``."""
    if kernel not in _ORIGIN:
        return kernel
    plant, _, counts = _ORIGIN[kernel]
    return loop_for(plant, structure(fp, ip, level), counts, spliced_plant)


def general_loop(kernel: "Callable") -> "Callable":
    """The general (unspecialised) loop of the plant a loop of :func:`loop_for` is for."""
    return loop_for(_ORIGIN[kernel][0]) if kernel in _ORIGIN else kernel


def common_loop(kernels: "set[Callable] | list[Callable]") -> "Callable":
    """The most specialised loop that runs whatever each of ``kernels`` (loops of
    :func:`loop_for` for one plant) runs: one of them when they are all the same, the loop
    of their common structure with the state counts read at run time when only those
    differ, the loop of their common family (:data:`SPECIALISE_LEVELS`) when their
    structures differ within it, else the plant's general loop.

    Raises
    ------
    ValueError
        When the loops are for different plant models.
    """
    kernels = set(kernels)
    if len(kernels) == 1:
        return next(iter(kernels))
    general = {general_loop(k) for k in kernels}
    if len(general) != 1:
        raise ValueError("the loops are for different plant models")
    # (plant, structure) of each; a loop not made by loop_for counts as its own
    shared = {_ORIGIN[k][:2] if k in _ORIGIN else k for k in kernels}
    if kernels <= _ORIGIN.keys():
        if len(shared) == 1:
            return loop_for(*shared.pop())
        # structures that differ only in flags the family loop reads at run time
        families = {(p, None if s is None else _family_of(s)) for p, s in shared}
        if len(families) == 1:
            plant, fam = families.pop()
            if fam is not None:
                return loop_for(plant, fam)
    return general.pop()


def _family_of(structure: tuple) -> tuple:
    """The ``"family"``-level structure of a structure of either level: its pairs that
    :func:`_structure` also gives at that level, in the same order."""
    keep = {"adrc"} | {_flag_name(controller_step, n) for n in FAMILY_FLAGS}
    return tuple((n, v) for n, v in structure if n in keep)


_LOOPS: dict[tuple, Callable] = {}
#: each loop of loop_for → (plant module, structure, dims) it was made for
_ORIGIN: dict = {}

#: the compiled closed loop of an LTI plant: :func:`_run_loop_template` with the controller
#: sample and the exact ZOH plant step spliced in at the source level (see
#: :mod:`tdeadrc.sim.codegen` for why); reads every flag at run time
run_loop = loop_for()
