"""What a run may ask for, checked before anything is allocated or computed.

A delay line longer than the run, a run or batch whose memory would exceed the budget
(:func:`memory_limit`, overridable with ``TDEADRC_MEMORY_LIMIT``), a setting that makes a
kernel input non-finite: each is refused by :func:`tdeadrc.sim.build.compile_run` (and the
batch and recording paths) with one line naming the field to change, instead of an
out-of-memory kill, a NumPy warning or a column of NaN.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

import numpy as np

from ..blocks.delay import DelayError
from ..errors import InputError
from ..scenario.config import ConfigError, Controller, Scenario
from . import layout

if TYPE_CHECKING:
    from .build import CompiledRun


class CompileError(InputError):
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


#: memory one point of a grid, or one candidate of a population, holds until its result
#: is in the table [B]: the parsed value (a Python float in a list) and its row of the grid
#: table, the batch's per-set parameter row, metrics, status and the tidy record built
#: from them (some 40 numbers and their names' references)
POINT_BYTES = 512


def check_points(points: int, what: str, advice: str, per_point: int = POINT_BYTES) -> None:
    """Refuse a grid, a set of variants or a population of ``points`` before it is built.

    One estimate for every study: ``points × per_point`` bytes against the same budget as
    a run (:func:`check_memory`); ``what`` names the option and its value, e.g.
    ``"--grid nlsef.omega_c=5:20:1000000000"`` or ``"popsize = 10**9 × 2 parameters"``.

    Raises
    ------
    MemoryLimitError
        Naming ``what``, the points, the memory they would need and the budget.
    """
    check_memory(float(points) * per_point, f"{what} ({points:,} points)", advice)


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
    work = _WORK_ARRAYS
    if scn.reference.kind != "step":       # the profile's r, dr/dt, d2r/dt2
        work += 3
    if scn.reference.derivatives == "profile":   # the loop's (3N,) reference
        work += 3
    total = 8 * N * work + _RINGS * ring_bytes(int(lag) + 1)
    if record:
        total += 8 * N * (2 * layout.NREC + 1)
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
    if ctrl is not None and not ctrl.is_pid:
        out.append(("eso.design_delay", ctrl.eso.design_delay))
        if ctrl.uses_tde:
            out.append(("tde.L", ctrl.tde.L))
    if ctrl is not None and ctrl.uses_smith:
        sm = ctrl.smith
        base = sm.delay if sm.delay is not None else p.input_delay + p.output_delay
        out.append(("smith.delay (x smith.delay_factor)", base * sm.delay_factor))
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
        scn._times_in_run()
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


#: the configuration field behind entries of the packed float vector (layout.F_*)
FP_FIELDS = {
    layout.F_DT: "simulation.dt", layout.F_R0: "td.r0", layout.F_H0: "td.h0",
    layout.F_C: "nlsef.c", layout.F_R: "nlsef.r", layout.F_H1: "nlsef.h1",
    layout.F_KP: "nlsef.kp (1/h1^2 or omega_c^2)", layout.F_KD: "nlsef.kd (2c/h1 or 2 omega_c)",
    layout.F_B01: "eso.beta01", layout.F_B02: "eso.beta02", layout.F_B03: "eso.beta03",
    layout.F_A2: "eso.a2", layout.F_A3: "eso.a3", layout.F_DELTA: "eso.delta",
    layout.F_B0: "eso.b0", layout.F_G0: "law.g0", layout.F_B0DC: "law.b0dc",
    layout.F_ETA: "tde.eta", layout.F_GAMMA: "hysteresis.gamma",
    layout.F_ALPHA: "hysteresis.alpha", layout.F_BETA: "hysteresis.beta",
    layout.F_UMIN: "saturation.u_min", layout.F_UMAX: "saturation.u_max",
    layout.F_DEXP: "disturbance.eq26.exp_cos_gain", layout.F_DU: "disturbance.eq26.control_gain",
    layout.F_BOUND: "simulation.divergence_bound (or divergence_factor x output scale)",
    layout.F_PKP: "pid.kp", layout.F_PKI: "pid.ki", layout.F_PKD: "pid.kd", layout.F_PTF: "pid.tf",
    layout.F_PB: "pid.b", layout.F_PC: "pid.c", layout.F_PAW: "pid.tt (dt/tt)",
    layout.F_STF: "smith.filter_time", layout.F_SLR: "smith.filter_lead (ratio to filter_time)",
    layout.F_TS: "sample_time", layout.F_EL1: "eso (ZOH observer gain l1)",
    layout.F_EL2: "eso (ZOH observer gain l2)", layout.F_EL3: "eso (ZOH observer gain l3)",
    layout.F_Z01: "eso.z0[0]", layout.F_Z02: "eso.z0[1]", layout.F_Z03: "eso.z0[2]",
    layout.F_B04: "eso.beta04", layout.F_A4: "eso.a4",
    layout.F_KDD: "nlsef.kdd (3 omega_c at order 3)", layout.F_NA1: "nlsef.alpha1",
    layout.F_NA2: "nlsef.alpha2", layout.F_NA3: "nlsef.alpha3", layout.F_NDELTA: "nlsef.delta",
}


def _finite(a: np.ndarray) -> bool:
    return bool(np.isfinite(a).all())


def _settings(fp: np.ndarray) -> np.ndarray:
    out = fp.copy()
    out[layout.F_RATE] = 0.0        # +inf is "no rate limit"
    return out


def check_settings(fp: np.ndarray) -> None:
    """Refuse a packed float vector (``layout.F_*``) with a non-finite entry, naming its
    field (the batch's fast path packs settings without building a whole run)."""
    bad = ~np.isfinite(_settings(fp))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise CompileError(f"{FP_FIELDS.get(i, f'setting {i}')}: the value in force, "
                           f"{float(fp[i])!r}, must be finite")


def _check_finite(run: "CompiledRun", scn: Scenario, ctrl: Controller,
                  samples: bool = True) -> None:
    """Refuse non-finite kernel inputs, naming where they come from.

    ``samples``: check the disturbance samples too (needed only when
    :func:`_extreme_signal` says they could overflow).
    """
    p, q = run.plant, run.predictor
    fp = _settings(run.fp)
    # one pass over the small arrays first: this runs for every compiled set of a batch
    if _finite(np.concatenate((fp, p.Ad.ravel(), p.Bd.ravel(), p.Ed.ravel(),
                               q.Phi.ravel(), q.Gu, q.Gi, q.g, run.seg_P.ravel(),
                               run.x0))) and not samples:
        return
    check_settings(run.fp)
    if not (_finite(run.seg_P) and _finite(run.x0)):
        raise CompileError("plant.params / plant.x0: the values in force are not all finite")
    if not (_finite(p.Ad) and _finite(p.Bd) and _finite(p.Ed)):
        s = next(s for s in range(p.start.shape[0])
                 if not (_finite(p.Ad[s]) and _finite(p.Bd[s]) and _finite(p.Ed[s])))
        where = "plant" if s == 0 else f"plant (realisation from t = {p.start[s] * run.dt} s)"
        raise CompileError(f"{where}: e^(A dt) with simulation.dt = {run.dt!r} s is not "
                           "finite; the plant's poles are too fast for this step")
    if not (_finite(q.Phi) and _finite(q.Gu) and _finite(q.Gi) and _finite(q.g)):
        what = ("smith (the internal model)" if ctrl.uses_smith else
                f"espo.omega_e = {ctrl.espo.omega_e!r}")
        raise CompileError(f"{what}: the predictor's matrices are not finite "
                           f"(simulation.dt = {run.dt!r} s)")
    for name, arr in (("disturbance.input (or disturbance.eq26)", run.d_in),
                      ("disturbance.output", run.d_out)):
        if not _finite(arr):
            raise CompileError(f"{name}: the samples are not finite numbers (amplitude, "
                               "offset or their sum too large)")
