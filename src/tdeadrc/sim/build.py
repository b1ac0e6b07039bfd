"""From a validated configuration to the arrays the compiled loop reads.

:func:`compile_run` is the only place where a :class:`~tdeadrc.scenario.config.Scenario` and a
:class:`~tdeadrc.scenario.config.Controller` are turned into numbers for :func:`tdeadrc.sim.loop.run_loop`,
so the single-run, batch, tuning and analysis paths all see the same discretisation.

The module is long because it packs every block of every structure (plant schedule,
predictor or Smith model, ESO with its discretisation and initial state, PID, reference
samples and metric settings) into the one layout the loop reads; split, the packing rules
of one run would be spread over several files that must agree index for index.
"""

from __future__ import annotations

import dataclasses
import math
import os
from contextlib import nullcontext
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..blocks import eso as eso_mod
from ..blocks import espo as espo_mod
from ..blocks import hysteresis as hyst_mod
from ..blocks import nlsef as nlsef_mod
from ..blocks import pid as pid_mod
from ..blocks import td as td_mod
from ..blocks import tde as tde_mod
from ..blocks.delay import delay_samples
from ..blocks.disturbance import signal_samples
from ..blocks.espo import PredictorMatrices
from ..blocks.smith import model_matrices
from ..plants.lti import LTIPlant, PlantSchedule, PlantSegment, RecentCache, discretize_segment
from ..scenario.config import PID, ConfigError, Controller, Scenario, Simulation
from . import controller as ctrl_mod
from . import metrics as metrics_mod
from . import loop
from . import status as status_mod
from .limits import (CompileError, _check_finite, _extreme_signal, _failure, _recheck,
                     check_delays, check_memory, run_bytes)


def unset(x: float | None) -> float:
    """A setting the controller does not use (``None``) as the placeholder 0 of ``fp``."""
    return 0.0 if x is None else x


@dataclass
class CompiledRun:
    """Everything :func:`tdeadrc.sim.loop.run_loop` needs for one (scenario, controller) pair."""

    fp: np.ndarray
    ip: np.ndarray
    plant: PlantSchedule
    predictor: PredictorMatrices
    ref: np.ndarray              # r, then dr/dt and d²r/dt² with derivatives = "profile"
    d_in: np.ndarray
    d_out: np.ndarray
    dt: float
    windows: np.ndarray          # (W, 3) windowed indices: t0, t1 [s], kind (metrics.W_*)
    window_names: tuple[str, ...]
    metric_settings: np.ndarray  # layout: tdeadrc.sim.metrics.M_*
    status_settings: np.ndarray  # layout: tdeadrc.sim.status.S_*
    seg_P: np.ndarray            # (S, n_params + 1): parameters and RK4 substeps per segment
    x0: np.ndarray               # (n,) initial plant state
    kernel: Callable = loop.run_loop  # the closed loop specialised for this plant
    noise: np.ndarray | None = None   # (N,) the measurement-noise part of d_out, if any
    level: str = loop.SPECIALISE      # how far `kernel` is specialised (specialisation)
    loop_states: int = 0              # predictor states the loop is compiled for, when
    #                                   more than `predictor` has (loop_predictor_states)

    @property
    def n_steps(self) -> int:
        return int(self.ip[loop.I_N])

    @property
    def bound(self) -> float:
        """The divergence bound on ``|y|`` the loop stops at."""
        return float(self.fp[loop.F_BOUND])

    def kernel_args(self) -> tuple:
        """Positional arguments of :func:`tdeadrc.sim.loop.run_loop` before the outputs."""
        p, q = self.plant, self.predictor
        if self.loop_states > q.Phi.shape[0]:   # a controller without one: inert zeros
            q = _inert_predictor(self.loop_states)
        return (self.fp, self.ip, p.start, p.Ad, p.Bd, p.Ed, p.C, p.n_in, p.n_out,
                q.Phi, q.Gu, q.Gi, q.c, q.g, self.ref, self.d_in, self.d_out, self.seg_P,
                self.x0)


def _inert_predictor(m: int) -> PredictorMatrices:
    """Zero predictor matrices of ``m`` states: what a run without a predictor passes to a
    loop compiled for ``m`` (it reads none of them)."""
    z = np.zeros(m)
    return PredictorMatrices(np.zeros((m, m)), z, z.copy(), z.copy(), z.copy(), z.copy())


def eso_delta(eso) -> float:
    """fal's linear-zone width in ``fp`` (1 for the linear ESO, whose fal exponents are 1
    so that fal(e) = e whatever the width)."""
    return 1.0 if eso.delta is None else eso.delta


#: how messages name the controller's step when it is not the simulation step
TS_NAME = "sample_time Ts"


def step_name(ns: int) -> str:
    """``"dt"`` for a controller sampling every step, else :data:`TS_NAME` (messages)."""
    return "dt" if ns == 1 else TS_NAME


def sample_time(scn: Scenario, ctrl: Controller) -> tuple[float, int]:
    """``(Ts, Ts/dt)``: the controller's sample time [s] and its number of simulation steps.

    Every discretisation inside the controller (ESO, TD, TDE derivative, PID integrator and
    filter, predictor and Smith model) uses ``Ts``, and its delays are whole numbers of
    ``Ts``; the validated configuration guarantees ``Ts`` is a multiple of ``dt``.
    """
    dt = scn.simulation.dt
    ts = dt if ctrl.sample_time is None else float(ctrl.sample_time)
    return ts, max(1, int(round(ts / dt)))


def time_grid(scn: Scenario) -> np.ndarray:
    """Sample instants ``k dt``, ``k = 0 … round(t_final/dt)`` [s]."""
    dt = scn.simulation.dt
    n = int(round(scn.simulation.t_final / dt)) + 1
    return np.arange(n) * dt


def base_plant(scn: Scenario) -> LTIPlant:
    """The plant's initial realisation with its base delays.

    A nonlinear plant is linearised (exact Jacobians for expressions) at its operating
    point for the reference level (:func:`operating_point`), with its initial
    parameters; raises :class:`CompileError` when there is none.
    """
    p = scn.plant
    if p.kind == "nonlinear":
        nl = p.nonlinear()
        x, u = operating_point(scn)
        try:
            return nl.linearize(x, u)
        except ValueError as e:
            raise CompileError(str(e)) from None
    return p.lti(p.input_delay, p.output_delay, "plant")


def operating_point(scn: Scenario) -> tuple[np.ndarray, float]:
    """``(x*, u*)`` of a nonlinear plant with ``f = 0`` and ``h = r`` (the step amplitude, or
    the final value of another reference: :meth:`Scenario.reference_level`).

    Raises
    ------
    CompileError
        When no operating point is found (the message says so).
    """
    nl = scn.plant.nonlinear()
    try:
        return nl.operating_point(scn.reference_level())
    except ValueError as e:
        raise CompileError(str(e)) from None


def pack_order_n(ctrl: Controller, fp: np.ndarray) -> None:
    """The slots of orders 1 and 3 and of the fal NLSEF (inert values otherwise)."""
    b04, a4 = (0.0, 1.0) if ctrl.is_pid else ctrl.eso.gains4()
    kdd = 0.0 if ctrl.is_pid else ctrl.nlsef.state_gains(ctrl.eso.order)[2]
    na = (1.0, 1.0, 1.0) if ctrl.is_pid else ctrl.nlsef.fal_exponents()
    fp[loop.F_B04], fp[loop.F_A4], fp[loop.F_KDD] = b04, a4, kdd
    fp[loop.F_NA1], fp[loop.F_NA2], fp[loop.F_NA3] = na
    fp[loop.F_NDELTA] = unset(None if ctrl.is_pid else ctrl.nlsef.delta)


def plant_order(scn: Scenario) -> int:
    """Number of plant states."""
    p = scn.plant
    if p.kind == "nonlinear":
        return p.nonlinear().order
    return p.lti(p.input_delay, p.output_delay, "plant").order


def plant_schedule(scn: Scenario, state_index: int = -1) -> PlantSchedule:
    """Segments of the plant: realisation switches and delay changes merged by time."""
    dt = scn.simulation.dt
    rnd = scn.simulation.delay_rounding
    nl = scn.plant.nonlinear() if scn.plant.kind == "nonlinear" else None
    base = base_plant(scn) if nl is None else nl
    models = [(0, base if nl is None else {})]
    for i, sw in enumerate(sorted(scn.plant.switches, key=lambda s: s.t)):
        if nl is not None:  # parameter switches accumulate; the state is kept
            models.append((delay_samples(sw.t, dt, f"plant.switches[{i}].t", rnd),
                           {**models[-1][1], **sw.params}))
            continue
        m = sw.lti(field=f"plant.switches[{i}]")
        if m.order != base.order:
            raise CompileError(f"plant.switches[{i}]: order {m.order} differs from the plant's "
                               f"order {base.order}; the state cannot be carried over")
        models.append((delay_samples(sw.t, dt, f"plant.switches[{i}].t", rnd), m))
    changes = []
    for i, ch in enumerate(sorted(scn.plant.delay_schedule, key=lambda c: c.t)):
        step = delay_samples(ch.t, dt, f"plant.delay_schedule[{i}].t", rnd)
        out = (ch.output_delay if ch.output_delay is not None else
               None if ch.output_delay_scale is None else ch.output_delay_scale * base.output_delay)
        inp = (ch.input_delay if ch.input_delay is not None else
               None if ch.input_delay_scale is None else ch.input_delay_scale * base.input_delay)
        changes.append((step, inp, out, i))
    n_in = delay_samples(base.input_delay, dt, "plant.input_delay", rnd)
    n_out = delay_samples(base.output_delay, dt, "plant.output_delay", rnd)
    events = sorted({0} | {s for s, _ in models} | {c[0] for c in changes})
    segments = []
    for ev in events:
        model = [m for s, m in models if s <= ev][-1]
        for step, inp, out, i in changes:
            if step == ev:
                if inp is not None:
                    n_in = delay_samples(inp, dt, f"plant.delay_schedule[{i}].input_delay", rnd)
                if out is not None:
                    n_out = delay_samples(out, dt, f"plant.delay_schedule[{i}].output_delay", rnd)
        if nl is not None:
            segments.append(_nonlinear_segment(nl, model, ev, n_in, n_out, state_index))
        else:
            segments.append(discretize_segment(model, ev, dt, n_in, n_out, state_index))
    return PlantSchedule.stack(segments)


def _nonlinear_segment(nl, params: dict, start: int, n_in: int, n_out: int,
                       state_index: int) -> PlantSegment:
    # The loop integrates f itself: the ZOH matrices stay zero (unused) and Ed is the
    # continuous column through which hysteresis placed on a state enters.
    n = nl.order
    e = np.zeros(n)
    if 0 <= state_index < n:
        e[state_index] = 1.0
    return PlantSegment(start, np.zeros((n, n)), np.zeros(n), e, np.zeros(n), n_in, n_out,
                        dict(params))


def predictor(scn: Scenario, ctrl: Controller, sched: PlantSchedule) -> PredictorMatrices:
    """Discrete ESPO of ``ctrl`` (an inert 1-state placeholder when it has none)."""
    if not ctrl.uses_predictor:
        return PredictorMatrices.empty()
    e = ctrl.espo
    dt, ns = sample_time(scn, ctrl)
    if e.kind == "model_free":
        return espo_mod.model_free(ctrl.eso.b0, e.omega_e, dt, e.discretization)
    if e.model is not None:
        return espo_mod.model_based(e.model.lti(field="espo.model"), e.omega_e, dt,
                                    e.discretization)
    if scn.plant.kind == "nonlinear":  # the linearised plant is the nominal model
        return espo_mod.model_based(base_plant(scn), e.omega_e, dt, e.discretization)
    seg0 = sched.segments[0]
    return _model_based(base_plant(scn), e.omega_e, dt, e.discretization,
                        (seg0.Ad, seg0.Bd) if ns == 1 else None)


# Model-based predictors of recent inputs (see _ZOH_CACHE in tdeadrc.plants.lti: a sweep
# builds the same predictor for every set; its matrices depend on these inputs only).
_PRED_CACHE = RecentCache(16)


def _model_based(plant: LTIPlant, omega_e: float, dt: float, discretization: str,
                 plant_zoh: tuple[np.ndarray, np.ndarray] | None) -> PredictorMatrices:
    arrays = [plant.A, plant.B, plant.C] + (list(plant_zoh) if plant_zoh else [])
    key = (tuple((a.shape, a.dtype.str, a.tobytes()) for a in arrays), plant_zoh is None,
           float(omega_e), float(dt), discretization)
    hit = _PRED_CACHE.get(key)
    if hit is None:
        hit = espo_mod.model_based(plant, omega_e, dt, discretization, plant_zoh=plant_zoh)
        _PRED_CACHE.put(key, hit)
    # copies: the caller owns its run's arrays
    return dataclasses.replace(hit, **{f.name: getattr(hit, f.name).copy()
                                       for f in dataclasses.fields(hit)})


@dataclass
class SmithModel:
    """The internal model of a Smith predictor, continuous, with its delay."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    delay: float          # [s]
    nominal: bool         # the plant's own realisation, no mismatch factor


def smith_model(scn: Scenario, ctrl: Controller) -> SmithModel:
    """``G_m(s) = gain_factor · G(time_factor · s)``, delay ``delay_factor · θ`` (config.Smith).

    A realisation ``(A, B, C)`` of ``G`` becomes ``(A/ts, gain·B/ts, C)``.
    """
    sm = ctrl.smith
    base = base_plant(scn)
    if sm.model is not None:
        m = sm.model.lti(field="smith.model")
    else:
        m = base
    theta = (sm.delay if sm.delay is not None else base.input_delay + base.output_delay)
    theta *= sm.delay_factor
    ts = sm.time_factor
    A = np.asarray(m.A, float) / ts
    B = np.asarray(m.B, float) * (sm.gain_factor / ts)
    nominal = sm.model is None and sm.gain_factor == 1.0 and ts == 1.0
    return SmithModel(A, B, np.asarray(m.C, float), float(theta), nominal)


def _smith_filter(ctrl: Controller, theta: float) -> tuple[float, float]:
    """``(T_f, λ/T_f)`` of the FSP robustness filter (``(0, 0)`` for SP-PID)."""
    if ctrl.structure != "FSP-PID":
        return 0.0, 0.0
    sm = ctrl.smith
    tf = sm.filter_tf if sm.filter_tf is not None else 0.5 * theta
    if not tf > 0.0:
        raise CompileError("smith.filter_tf: the model delay is 0, so the default T_f = θm/2 "
                           "is 0; give filter_tf > 0")
    return tf, sm.filter_lead / tf


def smith_matrices(scn: Scenario, ctrl: Controller, sched: PlantSchedule
                   ) -> tuple[PredictorMatrices, int]:
    """ZOH internal model in the predictor layout, and its delay in samples."""
    sm = smith_model(scn, ctrl)
    seg0 = sched.segments[0]
    ts, ns = sample_time(scn, ctrl)
    n = delay_samples(sm.delay, ts, "smith.delay", scn.simulation.delay_rounding,
                      step_name(ns))
    return model_matrices(sm.A, sm.B, sm.C, ts,
                          (seg0.Ad, seg0.Bd) if sm.nominal and ns == 1 else None), n


def pack_pid(p: PID, dt: float, fp: np.ndarray, ip: np.ndarray) -> None:
    """The PID block's entries of ``fp``/``ip`` (layout ``F_P*``, ``I_PAW``); ``dt`` is the
    controller's sample time ``Ts`` [s]."""
    fp[loop.F_PKP], fp[loop.F_PKI], fp[loop.F_PKD] = p.kp, p.ki, p.kd
    fp[loop.F_PTF], fp[loop.F_PB], fp[loop.F_PC] = p.tf, p.b, p.c
    tt = p.tracking_time()
    fp[loop.F_PAW] = 0.0 if math.isinf(tt) else dt / tt
    ip[loop.I_PAW] = {"back_calculation": pid_mod.BACK_CALCULATION,
                      "clamping": pid_mod.CLAMPING,
                      "none": pid_mod.NO_ANTI_WINDUP}[p.anti_windup]


# Input-disturbance samples of recent (disturbance, time grid) pairs: a batch or a sweep
# compiles the same disturbance for every set (the samples are most of a compile once the
# plant's matrices are reused); the samples are a function of the two, so no number changes.
_DIST_CACHE = RecentCache(4)


def input_disturbance(scn: Scenario, t: np.ndarray) -> np.ndarray:
    """Time-only plant-input disturbance samples (Eq. 26's square wave included)."""
    key = (repr(scn.disturbance.model_dump()), t.shape, t.dtype.str, hash(t.tobytes()))
    hit = _DIST_CACHE.get(key)
    if hit is not None and np.array_equal(hit[0], t):
        return hit[1].copy()   # a copy: the caller owns its run's arrays
    d = _input_disturbance(scn, t)
    _DIST_CACHE.put(key, (t.copy(), d.copy()))
    return d


def _input_disturbance(scn: Scenario, t: np.ndarray) -> np.ndarray:
    d = np.zeros_like(t)
    eq = scn.disturbance.eq26
    if eq.enabled:
        d += signal_samples("square", t, amplitude=eq.square_amplitude, period=eq.square_period)
    for s in scn.disturbance.input:
        d += _signal(s, t)
    return d


def _signal(s, t: np.ndarray) -> np.ndarray:
    return signal_samples(s.kind, t, s.amplitude, s.t_start,
                          np.inf if s.t_end is None else s.t_end, s.period, s.frequency,
                          s.phase, s.offset, s.std, s.seed)


def output_scale(amplitude: float, d_out: np.ndarray) -> float:
    """Scale of the output: the larger of ``|amplitude|`` and the peak output disturbance."""
    peak = float(np.max(np.abs(d_out))) if d_out.size else 0.0
    return max(abs(amplitude), peak)


def divergence_bound(sim: Simulation, scale: float) -> float:
    """Bound on ``|y|``: ``simulation.divergence_bound`` if given, else
    ``divergence_factor × scale`` (see :func:`output_scale`)."""
    if sim.divergence_bound is not None:
        return float(sim.divergence_bound)
    return float(sim.divergence_factor * scale)


def pack_eso(eso, ts: float, fp: np.ndarray, ip: np.ndarray) -> None:
    """The ESO's discretisation and initial state in ``fp``/``ip`` (``F_EL*``, ``F_Z0*``,
    ``I_ESOD``, ``I_EINIT``); ``ts`` is the controller's sample time [s]."""
    zoh = eso.discretization == "zoh"
    ip[loop.I_ESOD] = eso_mod.ZOH if zoh else eso_mod.EULER
    gains = eso_mod.zoh_gains(eso.order + 1, eso.omega_o, ts) if zoh else ()
    gains = tuple(gains) + (0.0,) * (3 - len(gains))
    fp[loop.F_EL1], fp[loop.F_EL2], fp[loop.F_EL3] = gains
    fp[loop.F_Z01], fp[loop.F_Z02], fp[loop.F_Z03] = eso.initial_state()
    ip[loop.I_EINIT] = int(eso.init == "output")
def reference_array(scn: Scenario, t: np.ndarray) -> np.ndarray:
    """The loop's ``ref`` argument: the samples of ``r`` (shape ``(N,)``), followed by those
    of ``dr/dt`` and ``d²r/dt²`` (shape ``(3N,)``) when ``reference.derivatives =
    "profile"`` (the loop reads them at ``N + k`` and ``2N + k``, see ``I_REFD``)."""
    ref = scn.reference
    if ref.kind == "step":   # the expression of every earlier version (bit-identical runs)
        r = np.where(t >= ref.t_start, ref.amplitude, 0.0)
        if ref.derivatives == "td":
            return r
        return np.concatenate([r, np.zeros_like(t), np.zeros_like(t)])
    r, dr, ddr = ref.samples(t)
    if ref.derivatives == "td":
        return np.ascontiguousarray(r, dtype=float)
    return np.ascontiguousarray(np.concatenate([r, dr, ddr]), dtype=float)


def tracks_error(scn: Scenario) -> bool:
    """Whether the run status judges ``y − r`` instead of ``y``: the reference (other than
    a step, judged on ``y`` as always) still changes in the tail the status looks at."""
    ref = scn.reference
    t_final = scn.simulation.t_final
    return ref.kind != "step" and ref.stop_time() > t_final * (1.0 - scn.status.tail_fraction)


def metric_settings(scn: Scenario) -> np.ndarray:
    """The settings vector of :func:`tdeadrc.sim.metrics.metric_vector` (layout ``M_*``)."""
    m = scn.metrics
    final = (scn.reference.amplitude if scn.reference.kind == "step"
             else scn.reference.final_value(scn.simulation.t_final))
    s = np.zeros(metrics_mod.NM)
    s[metrics_mod.M_HORIZON] = scn.horizon()
    s[metrics_mod.M_FINAL] = final
    s[metrics_mod.M_BAND] = m.band
    s[metrics_mod.M_SETTLE_FROM] = m.settling_from
    s[metrics_mod.M_RISE_LOW] = m.rise_low
    s[metrics_mod.M_RISE_HIGH] = m.rise_high
    s[metrics_mod.M_SETTLE_TO_FINAL] = float(m.settling_reference == "final_value")
    s[metrics_mod.M_SS_T0], s[metrics_mod.M_SS_T1] = scn.steady_state_window()
    s[metrics_mod.M_SINGLE_MOVE] = float(scn.reference.single_move and final != 0.0)
    return s


#: environment variable choosing the loop level of every run: ``family`` or ``structure``
#: (unset or ``auto``: :func:`specialisation`'s own choice)
LOOP_LEVEL_ENV = "TDEADRC_LOOP_LEVEL"


def forced_level() -> str | None:
    """The loop level :data:`LOOP_LEVEL_ENV` imposes on every run (``None``: none).

    ``family`` makes every run take its family's shared loop: one compilation then
    serves every structure of a family, for about 6 % more time per step, which suits
    work that tries many one-controller structures once each (the test suite sets it).
    The numbers are the same bit for bit at every level.

    Raises
    ------
    ConfigError
        A value other than ``family``, ``structure`` or ``auto``.
    """
    raw = os.environ.get(LOOP_LEVEL_ENV, "")
    text = raw.strip().lower()
    if text in ("", "auto"):
        return None
    if text not in loop.SPECIALISE_LEVELS:
        raise ConfigError(f"{LOOP_LEVEL_ENV} = {raw!r}: must be one of "
                          f"{', '.join(loop.SPECIALISE_LEVELS)} or auto")
    return text


def specialisation(scn: Scenario, ctrl: Controller) -> str:
    """How far the loop of ``ctrl``'s runs on ``scn`` is specialised: a level of
    :data:`tdeadrc.sim.loop.SPECIALISE_LEVELS`.

    ``"structure"`` (every structural flag a compile-time constant) when ``ctrl`` is the
    only controller of its family (ADRC or PID) in the scenario: that loop is both the
    faster one per step and the quicker one to compile (about 5 s against about 7 s for
    the Section 4.4 TDE-PESO-ADRC loop, measured on a 2-core machine).  ``"family"``
    (:data:`tdeadrc.sim.loop.SPECIALISE`) when the scenario holds other controllers of the
    same family: they then share one loop, compiled once, instead of one each.  The
    numbers are the same bit for bit at either level; only the time differs.
    :data:`LOOP_LEVEL_ENV` overrides the choice (:func:`forced_level`).
    """
    forced = forced_level()
    if forced is not None:
        return forced
    shared = any(c.name != ctrl.name and c.is_pid == ctrl.is_pid for c in scn.controllers)
    return loop.SPECIALISE if shared else "structure"


def predictor_states(scn: Scenario, ctrl: Controller) -> int | None:
    """Number of states of ``ctrl``'s predictor (ESPO) or Smith internal model, what
    :func:`predictor` and :func:`smith_matrices` build (``None``: it has neither).

    A model-based ESPO augments its nominal model (the plant's realisation unless
    ``espo.model`` is given) by one disturbance state; the model-free one is the third-order
    observer of ``b0/s²``; the Smith model has its model's states.
    """
    if ctrl.uses_predictor:
        e = ctrl.espo
        if e.kind == "model_free":
            return 3
        return 1 + (e.model.lti(field="espo.model").order if e.model is not None
                    else plant_order(scn))
    if ctrl.uses_smith:
        m = ctrl.smith.model
        return m.lti(field="smith.model").order if m is not None else plant_order(scn)
    return None


def loop_predictor_states(scn: Scenario, ctrl: Controller, level: str) -> int | None:
    """Predictor states of the loop that runs ``ctrl`` on ``scn`` at ``level``, when ``ctrl``
    has no predictor or Smith model of its own (``None`` otherwise: its own count).

    The loop of a ``"family"`` level (:func:`specialisation`) is shared by the controllers
    of one family in the scenario, but it is also specialised for the predictor's state
    count (:func:`tdeadrc.sim.loop.dims`).  A controller without a predictor reads its
    predictor arrays nowhere (every use sits under the run-time flag that says it has
    one), so it runs the loop of its family's first controller that has one, given inert
    zeros of that size (:meth:`CompiledRun.kernel_args`): in the paper's scenarios the
    four ADRC structures then share one compiled loop instead of two, for the same numbers
    bit for bit.  ``"structure"``: its own 1-state placeholder, as before.
    """
    if predictor_states(scn, ctrl) is not None or level != loop.SPECIALISE:
        return None
    for c in scn.controllers:
        if c.is_pid == ctrl.is_pid and c.name != ctrl.name:
            m = predictor_states(scn, c)
            if m is not None:
                return m
    return None


def compile_run(scn: Scenario, ctrl: Controller) -> CompiledRun:
    """Pack ``(scn, ctrl)`` for the compiled loop; raises :class:`CompileError` or
    :class:`~tdeadrc.blocks.delay.DelayError` before any simulation if it cannot be run.

    Refused before anything is allocated: a delay longer than the run, a run whose
    working memory (:func:`run_bytes`) exceeds the budget (:class:`MemoryLimitError`).
    Every number handed to the loop is checked to be finite.
    """
    _recheck(scn)
    check_delays(scn, ctrl)
    check_memory(run_bytes(scn, ctrl), f"a run of {ctrl.name}",
                 "shorten simulation.t_final or increase simulation.dt")
    run, extreme = _compile(scn, ctrl)
    _check_finite(run, scn, ctrl, samples=extreme)
    return run


def _compile(scn: Scenario, ctrl: Controller) -> tuple[CompiledRun, bool]:
    """The run, and whether its disturbance samples could have overflowed."""
    sim = scn.simulation
    dt = sim.dt
    ts, ns = sample_time(scn, ctrl)
    rnd = sim.delay_rounding
    t = time_grid(scn)
    N = t.shape[0]
    hy = scn.hysteresis
    order = plant_order(scn)
    if hy.enabled and hy.placement == "state" and hy.state_index >= order:
        raise CompileError(f"hysteresis.state_index = {hy.state_index}: the plant has only "
                           f"{order} states")
    eq = scn.disturbance.eq26
    if eq.enabled and eq.state_index >= order:
        raise CompileError(f"disturbance.eq26.state_index = {eq.state_index}: the plant has "
                           f"only {order} states")
    # NumPy's overflow warnings are silenced: a non-finite matrix is refused afterwards
    # with a message of its own (limits._check_finite)
    what = "plant"
    n_smith = 0
    try:
        with np.errstate(all="ignore"):
            sched = plant_schedule(scn, hy.state_index if hy.placement == "state" else -1)
            what = f"espo (predictor of {ctrl.name})"
            pred = predictor(scn, ctrl, sched)
            if ctrl.uses_smith:
                what = f"smith (internal model of {ctrl.name})"
                pred, n_smith = smith_matrices(scn, ctrl, sched)
    except (ArithmeticError, ValueError) as e:
        raise _failure(what, e) from None

    fp = np.zeros(loop.NF)
    ip = np.zeros(loop.NI, dtype=np.int64)
    if ctrl.is_pid:   # no ESO, NLSEF, TD or ADRC law: their slots stay inert
        b01 = b02 = b03 = kp = kd = 0.0
        a2 = a3 = 1.0
    else:
        b01, b02, b03, a2, a3 = ctrl.eso.gains()
        kp, kd = ctrl.nlsef.pd_gains(ctrl.eso.order)
    pack_order_n(ctrl, fp)
    fp[loop.F_DT] = dt
    fp[loop.F_TS] = ts
    ip[loop.I_NS] = ns
    fp[loop.F_R0] = unset(ctrl.td.r0)
    fp[loop.F_H0] = unset(ctrl.td.h0)
    fp[loop.F_C] = unset(ctrl.nlsef.c)
    fp[loop.F_R] = unset(ctrl.nlsef.r)
    fp[loop.F_H1] = unset(ctrl.nlsef.h1)
    fp[loop.F_KP] = kp
    fp[loop.F_KD] = kd
    fp[loop.F_B01], fp[loop.F_B02], fp[loop.F_B03] = b01, b02, b03
    fp[loop.F_A2], fp[loop.F_A3] = a2, a3
    fp[loop.F_DELTA] = eso_delta(ctrl.eso)
    fp[loop.F_B0] = 1.0 if ctrl.eso.b0 is None else ctrl.eso.b0
    fp[loop.F_G0] = unset(ctrl.law.g0)
    fp[loop.F_B0DC] = unset(ctrl.law.b0dc)
    fp[loop.F_ETA] = ctrl.tde.eta if ctrl.uses_tde else 0.0
    fp[loop.F_GAMMA], fp[loop.F_ALPHA], fp[loop.F_BETA] = hy.gamma, hy.alpha, hy.beta
    fp[loop.F_UMIN] = ctrl.saturation.u_min
    fp[loop.F_UMAX] = ctrl.saturation.u_max
    fp[loop.F_RATE] = math.inf if ctrl.saturation.rate_max is None else ctrl.saturation.rate_max
    fp[loop.F_DEXP] = eq.exp_cos_gain
    fp[loop.F_DU] = eq.control_gain

    nd = 0 if ctrl.is_pid else delay_samples(ctrl.eso.design_delay, ts, "eso.design_delay",
                                             rnd, step_name(ns))
    ip[loop.I_N] = N
    ip[loop.I_ND] = nd
    ip[loop.I_TD] = td_mod.HAN if ctrl.td.kind == "han" else td_mod.NONE
    ip[loop.I_NLSEF] = {"fhan": nlsef_mod.FHAN, "linear": nlsef_mod.LINEAR,
                        "fal": nlsef_mod.FAL}[ctrl.nlsef.kind]
    ip[loop.I_LAW] = nlsef_mod.LAW_PAPER if ctrl.law.kind == "paper" else nlsef_mod.LAW_TEXTBOOK
    ip[loop.I_ESO_IN] = eso_mod.INPUT_UA if ctrl.eso.input == "u_A" else eso_mod.INPUT_APPLIED
    ip[loop.I_PESO] = int(ctrl.uses_predictor)
    ip[loop.I_ESPO_IN] = (espo_mod.INPUT_APPLIED if ctrl.uses_predictor and
                          ctrl.espo.input == "applied" else espo_mod.INPUT_UP)
    ip[loop.I_NP] = nd
    if ctrl.uses_tde:
        nL = delay_samples(ctrl.tde.L, ts, "tde.L", rnd, step_name(ns))
        if ctrl.tde.kind == "classical" and nL < 1:
            raise CompileError(f"tde.L = {ctrl.tde.L!r}: classical time-delay control is "
                               "recursive and needs L >= one step")
        ip[loop.I_NL] = nL
        ip[loop.I_TDE] = tde_mod.PAPER if ctrl.tde.kind == "paper" else tde_mod.CLASSICAL
    ip[loop.I_YDD] = (tde_mod.YDD_ESO if ctrl.uses_tde and ctrl.tde.ydd == "eso" else
                      tde_mod.YDD_MEASURED)
    ip[loop.I_HYST] = (loop.H_OFF if not hy.enabled else
                       {"series": loop.H_SERIES, "additive": loop.H_ADDITIVE,
                        "state": loop.H_STATE}[hy.placement])
    ip[loop.I_HMETH] = hyst_mod.EXACT if hy.method == "exact" else hyst_mod.EULER
    ip[loop.I_SAT] = int(ctrl.saturation.enabled)
    ip[loop.I_AW] = int(ctrl.saturation.observers == "applied")
    ip[loop.I_DSTATE] = int(eq.enabled)
    # unused unless the disturbance is on (then state_index < order, checked above); capped
    # so that any index the configuration accepts fits the int64 vector
    ip[loop.I_DIDX] = min(eq.state_index, order)
    ip[loop.I_ORDER] = ctrl.eso.order
    pack_pid(ctrl.pid, ts, fp, ip)   # always, so a batch's fast path packs the same
    if not ctrl.is_pid:
        pack_eso(ctrl.eso, ts, fp, ip)
    if ctrl.is_pid:
        ip[loop.I_PID] = {"PID": ctrl_mod.PID, "SP-PID": ctrl_mod.SMITH,
                          "FSP-PID": ctrl_mod.FSP}[ctrl.structure]
        ip[loop.I_SN] = n_smith
        if ctrl.uses_smith:
            fp[loop.F_STF], fp[loop.F_SLR] = _smith_filter(ctrl, smith_model(scn, ctrl).delay)

    ref = reference_array(scn, t)
    ip[loop.I_REFD] = int(scn.reference.derivatives == "profile")
    quiet = any(_extreme_signal(sim.t_final, s.amplitude, s.offset, s.std, s.period,
                                s.frequency)
                for s in scn.disturbance.input + scn.disturbance.output) or (
        eq.enabled and _extreme_signal(sim.t_final, eq.square_amplitude,
                                       period=eq.square_period))
    d_out = np.zeros_like(t)
    noise = None
    # not silenced unless needed: NumPy's fast sin is twice as slow under errstate
    try:
        with np.errstate(all="ignore") if quiet else nullcontext():
            for s in scn.disturbance.output:
                sig = _signal(s, t)
                d_out += sig
                if s.kind == "noise":
                    noise = sig if noise is None else noise + sig
            d_in = input_disturbance(scn, t)
    except (ArithmeticError, ValueError) as e:
        raise _failure("disturbance", e) from None
    fp[loop.F_BOUND] = divergence_bound(sim, output_scale(scn.reference_scale(), d_out))
    st = scn.status
    windows = scn.window_metrics()
    S = sched.start.shape[0]
    if scn.plant.kind == "nonlinear":
        nl = scn.plant.nonlinear()
        seg_P = nl.param_table([seg.params for seg in sched.segments])
        x0 = np.ascontiguousarray(nl.x0, dtype=float)
        module = nl.module()
    else:
        seg_P = np.zeros((S, 1))
        x0 = np.zeros(order)
        if scn.plant.x0 is not None:
            if len(scn.plant.x0) != order:
                raise CompileError(f"plant.x0 = {scn.plant.x0!r}: needs {order} values, one "
                                   "per state of the plant's realisation")
            x0 = np.array(scn.plant.x0, dtype=float)
        module = None
    # the loop compiled for this plant, this structure (flags fixed, dead branches out)
    # and these state counts (constant trip counts)
    level = specialisation(scn, ctrl)
    shared_m = loop_predictor_states(scn, ctrl, level)
    counts = loop.dims(x0, pred.Phi) if shared_m is None else (int(x0.shape[0]), shared_m)
    kernel = loop.loop_for(module, loop.structure(fp, ip, level), counts)
    run = CompiledRun(
        fp=fp, ip=ip, plant=sched, predictor=pred, ref=ref,
        d_in=d_in, d_out=d_out, dt=dt,
        windows=np.array(list(windows.values()), dtype=float).reshape(-1, 3),
        window_names=tuple(windows),
        metric_settings=metric_settings(scn),
        status_settings=status_mod.settings_vector(scn.reference_scale(), st.tail_fraction,
                                                   st.decay_rate, st.growth_rate, st.swing,
                                                   st.band, st.rest_level,
                                                   track=tracks_error(scn)),
        seg_P=seg_P, x0=x0, kernel=kernel, noise=noise, level=level,
        loop_states=shared_m or 0,
    )
    return run, quiet
