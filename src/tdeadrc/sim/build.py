"""From a validated configuration to the arrays the compiled loop reads.

:func:`compile_run` is the only place where a :class:`~tdeadrc.scenario.config.Scenario` and a
:class:`~tdeadrc.scenario.config.Controller` are turned into numbers for :func:`tdeadrc.sim.loop.run_loop`,
so the single-run, batch, tuning and analysis paths all see the same discretisation.
"""

from __future__ import annotations

import math
import os
from contextlib import nullcontext
from dataclasses import dataclass

import numpy as np

from ..blocks import eso as eso_mod
from ..blocks import espo as espo_mod
from ..blocks import hysteresis as hyst_mod
from ..blocks import nlsef as nlsef_mod
from ..blocks import td as td_mod
from ..blocks import tde as tde_mod
from ..blocks.delay import DelayError, delay_samples
from ..blocks.disturbance import signal_samples
from ..blocks.espo import PredictorMatrices
from ..plants.lti import LTIPlant, PlantSchedule, discretize_segment
from ..scenario.config import ConfigError, Controller, Scenario
from . import loop


class CompileError(ValueError):
    """The configuration is valid on its own but cannot be simulated as given."""


class MemoryLimitError(CompileError):
    """A run or batch would need more memory than :func:`memory_limit` allows."""


# ---- memory budget -----------------------------------------------------------------------

#: environment variable overriding the memory budget: bytes, or a number with a unit
#: (``"512M"``, ``"8G"``, ``"1.5T"``); ``"off"`` disables the check
MEMORY_ENV = "TDEADRC_MEMORY_LIMIT"
#: default budget: this fraction of the memory available when a run is checked
MEMORY_FRACTION = 0.8
_UNITS = {"": 1, "b": 1, "k": 1e3, "kb": 1e3, "m": 1e6, "mb": 1e6, "g": 1e9, "gb": 1e9,
          "t": 1e12, "tb": 1e12, "ki": 2**10, "kib": 2**10, "mi": 2**20, "mib": 2**20,
          "gi": 2**30, "gib": 2**30, "ti": 2**40, "tib": 2**40}


def available_memory() -> int | None:
    """Memory available to a new allocation [B]: ``MemAvailable`` of ``/proc/meminfo``,
    else the physical memory; ``None`` if neither can be read."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def memory_limit() -> tuple[float | None, str]:
    """The memory budget [B] of one run or batch and where it comes from.

    :data:`MEMORY_ENV` when set (``"off"``: no limit), else :data:`MEMORY_FRACTION` of
    :func:`available_memory`.
    """
    text = os.environ.get(MEMORY_ENV, "").strip()
    if text:
        if text.lower() in ("off", "none", "inf"):
            return None, f"{MEMORY_ENV}={text}"
        num = text.rstrip("bBkKmMgGtTiI")
        unit = text[len(num):].strip().lower()
        try:
            value = float(num) * _UNITS[unit]
        except (ValueError, KeyError):
            value = math.nan
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{MEMORY_ENV} = {text!r}: expected a size in bytes such as "
                              "2000000000, 512M or 8G, or 'off'")
        return value, f"{MEMORY_ENV}={text}"
    avail = available_memory()
    if avail is None:
        return None, "no limit"
    return MEMORY_FRACTION * avail, (f"{MEMORY_FRACTION:.0%} of the memory available; "
                                     f"set {MEMORY_ENV} to change")


#: estimates below this many bytes pass without looking at the machine's memory
_SMALL = 2**27


def format_bytes(n: float) -> str:
    """``3.52e10`` → ``"35.2 GB"`` (decimal units)."""
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


def check_memory(nbytes: float, what: str, advice: str) -> None:
    """Refuse, before anything is allocated, work estimated at ``nbytes`` above the budget.

    Raises
    ------
    MemoryLimitError
        Naming the estimate, the budget and ``advice`` (the fields to change).
    """
    if nbytes < _SMALL and not os.environ.get(MEMORY_ENV):
        return            # not worth reading /proc for (this runs for every compiled run)
    limit, source = memory_limit()
    if limit is not None and nbytes > limit:
        raise MemoryLimitError(f"{what} would need about {format_bytes(nbytes)} of memory, "
                               f"more than the {format_bytes(limit)} allowed ({source}); "
                               f"{advice}")


def n_steps(scn: Scenario) -> int:
    """Samples of one run, ``round(t_final/dt) + 1``."""
    return int(round(scn.simulation.t_final / scn.simulation.dt)) + 1


def ring_bytes(lag: int) -> int:
    """Size [B] of the ring buffer :func:`tdeadrc.blocks.delay.new_ring` allocates."""
    size = 4
    while size < lag + 3:
        size *= 2
    return 8 * size


#: ring buffers the loop allocates per run (see tdeadrc.sim.loop.run_loop)
_RINGS = 7
#: arrays of N samples alive while a run is compiled and executed: time grid, reference,
#: both disturbances, the output and the temporaries of sampling a disturbance signal
_WORK_ARRAYS = 9


def run_bytes(scn: Scenario, ctrl: Controller | None = None, record: bool = False) -> int:
    """Estimated peak memory [B] of compiling and running one closed loop.

    ``8 B × N`` per working array (:data:`_WORK_ARRAYS`), the ring buffers of the longest
    delay, and with ``record`` the ``N × NREC`` channel table plus the per-channel copies
    :func:`tdeadrc.simulate` returns and their time axis.
    """
    N = n_steps(scn)
    # a delay line longer than the run is refused elsewhere; here it counts as the run
    lag = min(max([tau for _, tau in _delays(scn, ctrl)] + [0.0]) / scn.simulation.dt, N)
    total = 8 * N * _WORK_ARRAYS + _RINGS * ring_bytes(int(lag) + 1)
    if record:
        total += 8 * N * (2 * loop.NREC + 1)
    return total


# ---- checks ------------------------------------------------------------------------------

def _delays(scn: Scenario, ctrl: Controller | None) -> list[tuple[str, float]]:
    """Every transport delay of the run [s], named by its field."""
    p = scn.plant
    out = [("plant.input_delay", p.input_delay), ("plant.output_delay", p.output_delay)]
    for i, ch in enumerate(p.delay_schedule):
        for side, base in (("input", p.input_delay), ("output", p.output_delay)):
            key = f"plant.delay_schedule[{i}].{side}_delay"
            if getattr(ch, f"{side}_delay") is not None:
                out.append((key, getattr(ch, f"{side}_delay")))
            elif getattr(ch, f"{side}_delay_scale") is not None:
                out.append((key + "_scale", getattr(ch, f"{side}_delay_scale") * base))
    if ctrl is not None:
        out.append(("eso.design_delay", ctrl.eso.design_delay))
        if ctrl.uses_tde:
            out.append(("tde.L", ctrl.tde.L))
    return out


def check_delay(field: str, tau: float, t_final: float) -> None:
    """A delay may not exceed the run: its delay line would hold samples never read."""
    if not tau <= t_final:
        raise CompileError(f"{field}: a delay of {tau!r} s is longer than the run "
                           f"(simulation.t_final = {t_final!r} s)")


def check_delays(scn: Scenario, ctrl: Controller | None = None) -> None:
    """:func:`check_delay` for every delay of ``scn`` (and of ``ctrl``)."""
    for field, tau in _delays(scn, ctrl):
        check_delay(field, tau, scn.simulation.t_final)


def _recheck(scn: Scenario) -> None:
    """The cross-section rules of the scenario, again (for a model changed in place since it
    was validated: assignment re-validates only the section assigned to)."""
    where = "simulation"
    try:
        scn.simulation._grid()
        where = "scenario"
        scn._consistency()
    except ValueError as e:
        ctx = getattr(e, "context", None) or {}
        if "rule" in ctx:
            raise ConfigError(f"{ctx['field']} = {ctx['value']!r}: {ctx['rule']}") from None
        raise ConfigError(f"{where}: {e}") from None


def _failure(what: str, e: Exception) -> Exception:
    """An arithmetic or linear-algebra failure while building ``what``, as the error to
    raise: configuration errors as they are, anything else a :class:`CompileError`."""
    if isinstance(e, (CompileError, DelayError, ConfigError)):
        return e
    return CompileError(f"{what}: cannot be discretised as given ({e})")


def _extreme_signal(t_end: float, amplitude: float, offset: float = 0.0, std: float = 0.0,
                    period: float = 1.0, frequency: float = 0.0) -> bool:
    """Could sampling this signal on ``[0, t_end]`` overflow (and make NumPy warn)?"""
    big = 1e300
    return (abs(amplitude) + abs(offset) > big or std > big or t_end / period > big
            or t_end * frequency > big)


#: the configuration field behind each entry of the packed float vector (loop.F_*)
FP_FIELDS = ("simulation.dt", "td.r0", "td.h0", "nlsef.c", "nlsef.r", "nlsef.h1",
             "nlsef.kp (1/h1^2 or omega_c^2)", "nlsef.kd (2c/h1 or 2 omega_c)",
             "eso.beta01", "eso.beta02", "eso.beta03", "eso.a2", "eso.a3", "eso.delta",
             "eso.b0", "law.g0", "law.b0dc", "tde.eta", "hysteresis.gamma",
             "hysteresis.alpha", "hysteresis.beta", "saturation.u_min", "saturation.u_max",
             "disturbance.eq26.exp_cos_gain", "disturbance.eq26.control_gain",
             "simulation.divergence_bound")


def _finite(a: np.ndarray) -> bool:
    return bool(np.isfinite(a).all())


def _check_finite(run: "CompiledRun", scn: Scenario, ctrl: Controller,
                  samples: bool = True) -> None:
    """Refuse non-finite kernel inputs, naming where they come from.

    ``samples``: check the disturbance samples too (needed only when
    :func:`_extreme_signal` says they could overflow).
    """
    p, q = run.plant, run.predictor
    # one pass over the small arrays first: this runs for every compiled set of a batch
    if _finite(np.concatenate((run.fp, p.Ad.ravel(), p.Bd.ravel(), p.Ed.ravel(),
                               q.Phi.ravel(), q.Gu, q.Gi, q.g))) and not samples:
        return
    if not _finite(run.fp):
        i = int(np.flatnonzero(~np.isfinite(run.fp))[0])
        raise CompileError(f"{FP_FIELDS[i]}: the value in force, {run.fp[i]!r}, is not a "
                           "finite number")
    if not (_finite(p.Ad) and _finite(p.Bd) and _finite(p.Ed)):
        s = next(s for s in range(p.start.shape[0])
                 if not (_finite(p.Ad[s]) and _finite(p.Bd[s]) and _finite(p.Ed[s])))
        where = "plant" if s == 0 else f"plant (realisation from t = {p.start[s] * run.dt} s)"
        raise CompileError(f"{where}: e^(A dt) with simulation.dt = {run.dt!r} s is not "
                           "finite; the plant's poles are too fast for this step")
    if not (_finite(q.Phi) and _finite(q.Gu) and _finite(q.Gi) and _finite(q.g)):
        raise CompileError(f"espo.omega_e = {ctrl.espo.omega_e!r}: the predictor's matrices "
                           f"are not finite (simulation.dt = {run.dt!r} s)")
    for name, arr in (("disturbance.input (or disturbance.eq26)", run.d_in),
                      ("disturbance.output", run.d_out)):
        if not _finite(arr):
            raise CompileError(f"{name}: the samples are not finite numbers (amplitude, "
                               "offset or their sum too large)")


@dataclass
class CompiledRun:
    """Everything :func:`tdeadrc.sim.loop.run_loop` needs for one (scenario, controller) pair."""

    fp: np.ndarray
    ip: np.ndarray
    plant: PlantSchedule
    predictor: PredictorMatrices
    ref: np.ndarray
    d_in: np.ndarray
    d_out: np.ndarray
    dt: float
    windows: np.ndarray          # (W, 2) overshoot windows [s]
    window_names: tuple[str, ...]
    metric_settings: np.ndarray  # layout: tdeadrc.sim.metrics.M_*

    @property
    def n_steps(self) -> int:
        return int(self.ip[loop.I_N])

    def kernel_args(self) -> tuple:
        """Positional arguments of :func:`tdeadrc.sim.loop.run_loop` before the outputs."""
        p, q = self.plant, self.predictor
        return (self.fp, self.ip, p.start, p.Ad, p.Bd, p.Ed, p.C, p.n_in, p.n_out,
                q.Phi, q.Gu, q.Gi, q.c, q.g, self.ref, self.d_in, self.d_out)


def time_grid(scn: Scenario) -> np.ndarray:
    """Sample instants ``k dt``, ``k = 0 … round(t_final/dt)`` [s]."""
    dt = scn.simulation.dt
    n = int(round(scn.simulation.t_final / dt)) + 1
    return np.arange(n) * dt


def base_plant(scn: Scenario) -> LTIPlant:
    """The plant's initial realisation with its base delays."""
    p = scn.plant
    return p.lti(p.input_delay, p.output_delay, "plant")


def plant_schedule(scn: Scenario, state_index: int = -1) -> PlantSchedule:
    """Segments of the plant: realisation switches and delay changes merged by time."""
    dt = scn.simulation.dt
    rnd = scn.simulation.delay_rounding
    base = base_plant(scn)
    models = [(0, base)]
    for i, sw in enumerate(sorted(scn.plant.switches, key=lambda s: s.t)):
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
        segments.append(discretize_segment(model, ev, dt, n_in, n_out, state_index))
    return PlantSchedule.stack(segments)


def predictor(scn: Scenario, ctrl: Controller, sched: PlantSchedule) -> PredictorMatrices:
    """Discrete ESPO of ``ctrl`` (an inert 1-state placeholder when it has none)."""
    if not ctrl.uses_predictor:
        return PredictorMatrices.empty()
    e = ctrl.espo
    dt = scn.simulation.dt
    if e.kind == "model_free":
        return espo_mod.model_free(ctrl.eso.b0, e.omega_e, dt, e.discretization)
    if e.model is not None:
        return espo_mod.model_based(e.model.lti(field="espo.model"), e.omega_e, dt,
                                    e.discretization)
    seg0 = sched.segments[0]
    return espo_mod.model_based(base_plant(scn), e.omega_e, dt, e.discretization,
                                plant_zoh=(seg0.Ad, seg0.Bd))


def input_disturbance(scn: Scenario, t: np.ndarray) -> np.ndarray:
    """Time-only plant-input disturbance samples (Eq. 26's square wave included)."""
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
    rnd = sim.delay_rounding
    t = time_grid(scn)
    N = t.shape[0]
    hy = scn.hysteresis
    order = base_plant(scn).order
    if hy.enabled and hy.placement == "state" and hy.state_index >= order:
        raise CompileError(f"hysteresis.state_index = {hy.state_index}: the plant has only "
                           f"{order} states")
    eq = scn.disturbance.eq26
    if eq.enabled and eq.state_index >= order:
        raise CompileError(f"disturbance.eq26.state_index = {eq.state_index}: the plant has "
                           f"only {order} states")
    # NumPy's overflow warnings are silenced: a non-finite matrix is refused afterwards
    # with a message of its own (_check_finite)
    what = "plant"
    try:
        with np.errstate(all="ignore"):
            sched = plant_schedule(scn, hy.state_index if hy.placement == "state" else -1)
            what = f"espo (predictor of {ctrl.name})"
            pred = predictor(scn, ctrl, sched)
    except (ArithmeticError, ValueError) as e:
        raise _failure(what, e) from None

    fp = np.zeros(loop.NF)
    ip = np.zeros(loop.NI, dtype=np.int64)
    b01, b02, b03, a2, a3 = ctrl.eso.gains()
    kp, kd = ctrl.nlsef.pd_gains()
    fp[loop.F_DT] = dt
    fp[loop.F_R0] = ctrl.td.r0
    fp[loop.F_H0] = ctrl.td.h0
    fp[loop.F_C] = ctrl.nlsef.c
    fp[loop.F_R] = ctrl.nlsef.r
    fp[loop.F_H1] = ctrl.nlsef.h1
    fp[loop.F_KP] = kp
    fp[loop.F_KD] = kd
    fp[loop.F_B01], fp[loop.F_B02], fp[loop.F_B03] = b01, b02, b03
    fp[loop.F_A2], fp[loop.F_A3] = a2, a3
    fp[loop.F_DELTA] = ctrl.eso.delta
    fp[loop.F_B0] = ctrl.eso.b0
    fp[loop.F_G0] = ctrl.law.g0
    fp[loop.F_B0DC] = ctrl.law.b0dc
    fp[loop.F_ETA] = ctrl.tde.eta
    fp[loop.F_GAMMA], fp[loop.F_ALPHA], fp[loop.F_BETA] = hy.gamma, hy.alpha, hy.beta
    fp[loop.F_UMIN] = ctrl.saturation.u_min
    fp[loop.F_UMAX] = ctrl.saturation.u_max
    fp[loop.F_DEXP] = eq.exp_cos_gain
    fp[loop.F_DU] = eq.control_gain
    fp[loop.F_BOUND] = sim.divergence_bound

    nd = delay_samples(ctrl.eso.design_delay, dt, "eso.design_delay", rnd)
    ip[loop.I_N] = N
    ip[loop.I_ND] = nd
    ip[loop.I_TD] = td_mod.HAN if ctrl.td.kind == "han" else td_mod.NONE
    ip[loop.I_NLSEF] = nlsef_mod.FHAN if ctrl.nlsef.kind == "fhan" else nlsef_mod.LINEAR
    ip[loop.I_LAW] = nlsef_mod.LAW_PAPER if ctrl.law.kind == "paper" else nlsef_mod.LAW_TEXTBOOK
    ip[loop.I_ESO_IN] = eso_mod.INPUT_UA if ctrl.eso.input == "u_A" else eso_mod.INPUT_APPLIED
    ip[loop.I_PESO] = int(ctrl.uses_predictor)
    ip[loop.I_ESPO_IN] = espo_mod.INPUT_UP if ctrl.espo.input == "u_P" else \
        espo_mod.INPUT_APPLIED
    ip[loop.I_NP] = nd
    if ctrl.uses_tde:
        nL = delay_samples(ctrl.tde.L, dt, "tde.L", rnd)
        if ctrl.tde.kind == "classical" and nL < 1:
            raise CompileError(f"tde.L = {ctrl.tde.L!r}: classical time-delay control is "
                               "recursive and needs L >= one step")
        ip[loop.I_NL] = nL
        ip[loop.I_TDE] = tde_mod.PAPER if ctrl.tde.kind == "paper" else tde_mod.CLASSICAL
    ip[loop.I_YDD] = tde_mod.YDD_MEASURED if ctrl.tde.ydd == "measured" else tde_mod.YDD_ESO
    ip[loop.I_HYST] = (loop.H_OFF if not hy.enabled else
                       {"series": loop.H_SERIES, "additive": loop.H_ADDITIVE,
                        "state": loop.H_STATE}[hy.placement])
    ip[loop.I_HMETH] = hyst_mod.EXACT if hy.method == "exact" else hyst_mod.EULER
    ip[loop.I_SAT] = int(ctrl.saturation.enabled)
    ip[loop.I_DSTATE] = int(eq.enabled)
    # unused unless the disturbance is on (then state_index < order, checked above); capped
    # so that any index the configuration accepts fits the int64 vector
    ip[loop.I_DIDX] = min(eq.state_index, order)

    ref = np.where(t >= scn.reference.t_start, scn.reference.amplitude, 0.0)
    quiet = any(_extreme_signal(sim.t_final, s.amplitude, s.offset, s.std, s.period,
                                s.frequency)
                for s in scn.disturbance.input + scn.disturbance.output) or (
        eq.enabled and _extreme_signal(sim.t_final, eq.square_amplitude,
                                       period=eq.square_period))
    d_out = np.zeros_like(t)
    # not silenced unless needed: NumPy's fast sin is twice as slow under errstate
    try:
        with np.errstate(all="ignore") if quiet else nullcontext():
            for s in scn.disturbance.output:
                d_out += _signal(s, t)
            d_in = input_disturbance(scn, t)
    except (ArithmeticError, ValueError) as e:
        raise _failure("disturbance", e) from None
    windows = scn.overshoot_windows()
    m = scn.metrics
    run = CompiledRun(
        fp=fp, ip=ip, plant=sched, predictor=pred, ref=ref,
        d_in=d_in, d_out=d_out, dt=dt,
        windows=np.array(list(windows.values()), dtype=float).reshape(-1, 2),
        window_names=tuple(windows),
        metric_settings=np.array([scn.horizon(), scn.reference.amplitude, m.band,
                                  m.settling_from, m.rise_low, m.rise_high,
                                  float(m.settling_reference == "final_value")]),
    )
    return run, quiet
