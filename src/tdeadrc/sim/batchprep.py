"""Preparing a batch: from parameter sets to stacked kernel inputs.

*Slow path*: the raw mapping of the scenario is copied with the fields set, validated
(pydantic) and compiled by :func:`tdeadrc.sim.build.compile_run`, exactly as a single run.
*Fast path*: fields that only move entries of the packed vectors ``fp``/``ip``
(:data:`FAST_FIELDS`) are patched into a copy of the base run's vectors after validating
only the block that owns them.  *Plant path*: the plant's delays and gain coefficients
(:data:`PLANT_FIELDS`, what a robustness band varies) are set on the plant alone, which is
validated as a block; the scenario is copied with that plant (nothing else of it can change)
and compiled by the same :func:`~tdeadrc.sim.build.compile_run` a single run uses (its
cross-section rules, delay and memory checks included), so the plant's matrices and delay
lines are exactly a single run's, and the arrays a plant cannot change (reference,
disturbance samples, metric windows) are taken from the base instead of being compared
again.  Every other kernel array is deduplicated into stacks with an index matrix (see
:mod:`tdeadrc.sim.batch`).

The module is long because the three paths meet in one loop over the sets: a set may
take all three at once (slow fields compiled once per combination, the plant set on that
base, fast fields patched on top), sharing the base cache and the deduplication; split,
that order would be spread over modules that must agree on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from pydantic import ValidationError

from ..blocks import tde as tde_mod
from ..blocks.delay import DelayError, delay_samples
from ..scenario.config import (
    ESO,
    NLSEF,
    PID,
    TD,
    TDE,
    ConfigError,
    Controller,
    Eq26,
    Hysteresis,
    Law,
    Saturation,
    Scenario,
    Simulation,
    format_errors,
    validate_scenario,
)
from ..scenario.fields import FieldRef, set_raw
from . import loop
from .build import (
    CompiledRun,
    CompileError,
    compile_run,
    divergence_bound,
    eso_delta,
    output_scale,
    pack_eso,
    pack_pid,
    sample_time,
    step_name,
    unset,
)
from .limits import MemoryLimitError, check_delay, check_settings
from .metrics import NM
from .status import NS

#: positions of the deduplicated arrays in the index matrix (kernel_args order, then windows)
ARRAY_ARGS = ("seg_start", "seg_Ad", "seg_Bd", "seg_Ed", "seg_C", "seg_nin", "seg_nout",
              "P_Phi", "P_Gu", "P_Gi", "P_c", "P_g", "ref", "d_in", "d_out", "seg_P", "x0",
              "windows")
_NA = len(ARRAY_ARGS)

def _arrays_of(run: CompiledRun) -> tuple[np.ndarray, ...]:
    args = run.kernel_args()
    return tuple(args[2:]) + (np.ascontiguousarray(run.windows, dtype=float),)


# ---- fast path ---------------------------------------------------------------------------

def _pack_td(m: TD, fp, ip, ctx) -> None:
    fp[loop.F_R0] = unset(m.r0)
    fp[loop.F_H0] = unset(m.h0)


def _pack_nlsef(m: NLSEF, fp, ip, ctx) -> None:
    kp, kd = m.pd_gains(ctx.order)
    fp[loop.F_C] = unset(m.c)
    fp[loop.F_R] = unset(m.r)
    fp[loop.F_H1] = unset(m.h1)
    fp[loop.F_KP] = kp
    fp[loop.F_KD] = kd
    fp[loop.F_KDD] = m.state_gains(ctx.order)[2]
    fp[loop.F_NA1], fp[loop.F_NA2], fp[loop.F_NA3] = m.fal_exponents()
    fp[loop.F_NDELTA] = unset(m.delta)


def _pack_eso(m: ESO, fp, ip, ctx) -> None:
    b01, b02, b03, a2, a3 = m.gains()
    fp[loop.F_B01], fp[loop.F_B02], fp[loop.F_B03] = b01, b02, b03
    fp[loop.F_A2], fp[loop.F_A3] = a2, a3
    fp[loop.F_B04], fp[loop.F_A4] = m.gains4()
    fp[loop.F_DELTA] = eso_delta(m)
    fp[loop.F_B0] = m.b0
    check_delay("eso.design_delay", m.design_delay, ctx.t_final)
    nd = delay_samples(m.design_delay, ctx.ts, "eso.design_delay", ctx.rounding,
                       step_name(ctx.ns))
    ip[loop.I_ND] = nd
    ip[loop.I_NP] = nd
    pack_eso(m, ctx.ts, fp, ip)


def _pack_law(m: Law, fp, ip, ctx) -> None:
    fp[loop.F_G0] = unset(m.g0)
    fp[loop.F_B0DC] = unset(m.b0dc)


def _pack_tde(m: TDE, fp, ip, ctx) -> None:
    if ctx.uses_tde:
        fp[loop.F_ETA] = m.eta
        check_delay("tde.L", m.L, ctx.t_final)
        nL = delay_samples(m.L, ctx.ts, "tde.L", ctx.rounding, step_name(ctx.ns))
        if m.kind == "classical" and nL < 1:
            raise CompileError(f"tde.L = {m.L!r}: classical time-delay control is "
                               "recursive and needs L >= one step")
        ip[loop.I_NL] = nL
        ip[loop.I_TDE] = tde_mod.PAPER if m.kind == "paper" else tde_mod.CLASSICAL


def _pack_sat(m: Saturation, fp, ip, ctx) -> None:
    fp[loop.F_UMIN] = m.u_min
    fp[loop.F_UMAX] = m.u_max
    fp[loop.F_RATE] = math.inf if m.rate_max is None else m.rate_max


def _pack_pid(m: PID, fp, ip, ctx) -> None:
    pack_pid(m, ctx.ts, fp, ip)


def _pack_hyst(m: Hysteresis, fp, ip, ctx) -> None:
    fp[loop.F_GAMMA], fp[loop.F_ALPHA], fp[loop.F_BETA] = m.gamma, m.alpha, m.beta


def _pack_eq26(m: Eq26, fp, ip, ctx) -> None:
    fp[loop.F_DEXP] = m.exp_cos_gain
    fp[loop.F_DU] = m.control_gain


def _pack_sim(m: Simulation, fp, ip, ctx) -> None:
    fp[loop.F_BOUND] = divergence_bound(m, ctx.scale)


#: block → (model class, packer, fields the packer may take from a changed block)
_FAST_BLOCKS: dict[tuple[str, ...], tuple[type, Any, tuple[str, ...]]] = {
    ("td",): (TD, _pack_td, ("r0", "h0")),
    ("nlsef",): (NLSEF, _pack_nlsef, ("c", "h1", "r", "kp", "kd", "kdd", "alpha1", "alpha2",
                                      "alpha3", "delta")),
    ("eso",): (ESO, _pack_eso, ("beta01", "beta02", "beta03", "beta04", "a2", "a3", "a4",
                                "delta", "b0", "design_delay")),
    ("law",): (Law, _pack_law, ("g0", "b0dc")),
    ("tde",): (TDE, _pack_tde, ("eta", "L")),
    ("saturation",): (Saturation, _pack_sat, ("u_min", "u_max", "rate_max")),
    ("pid",): (PID, _pack_pid, ("kp", "ki", "kd", "tf", "b", "c", "tt")),
    ("hysteresis",): (Hysteresis, _pack_hyst, ("gamma", "alpha", "beta")),
    ("disturbance", "eq26"): (Eq26, _pack_eq26, ("exp_cos_gain", "control_gain")),
    ("simulation",): (Simulation, _pack_sim, ("divergence_bound", "divergence_factor")),
}

#: dotted paths the fast path patches directly (controller blocks relative to the
#: controller under study); any other numeric field takes the slow path, and so do these
#: when the controller derives a value from them, or derived them (the bandwidths
#: ``omega_c``, ``omega_o`` only set other gains, so they always take the slow path)
FAST_FIELDS: tuple[str, ...] = tuple(".".join(b + (f,)) for b, (_, _, fs) in _FAST_BLOCKS.items()
                                     for f in fs)


def _fast_block(ref: FieldRef, ctrl: Controller) -> tuple[str, ...] | None:
    """The block the fast path patches for ``ref``, or ``None`` if it needs the slow path."""
    if ref.controller_block is not None:
        block, name = ref.controller_block
        derived = ctrl.derived()
        if f"{block}.{name}" in derived or any(f"{block}.{name}" in src for _, src in
                                               derived.values()):
            return None          # derived, or other defaults follow it: validate it all
        if ctrl.uses_predictor and ctrl.espo.kind == "model_free" and (block, name) == (
                "eso", "b0"):
            return None          # the model-free predictor's matrices depend on b0
        key: tuple[str, ...] = (block,)
    elif ref.scenario_block is not None:
        key, name = ref.scenario_block[:-1], ref.scenario_block[-1]
    else:
        return None
    spec = _FAST_BLOCKS.get(key)
    if spec is None or name not in spec[2]:
        return None
    return key


#: plant fields set on the plant alone (the plant path); ``num``, ``B`` and ``C`` stand for
#: their entries (``plant.num.0``).  A field takes it unless the controller derives a value
#: from it that the batch does not set itself (the default ``eso.design_delay`` follows
#: the plant's delays: varied without it, the slow path derives it again for every set)
PLANT_FIELDS: tuple[str, ...] = ("plant.input_delay", "plant.output_delay", "plant.num",
                                 "plant.B", "plant.C")


def _plant_field(ref: FieldRef, ctrl: Controller, paths: set[str]) -> bool:
    """``ref`` takes the plant path in a batch that sets the fields ``paths``."""
    keys = ref.keys
    if len(keys) < 2 or keys[0] != "plant" or f"plant.{keys[1]}" not in PLANT_FIELDS:
        return False
    if keys[1] in ("input_delay", "output_delay"):
        shape_ok = len(keys) == 2
    else:           # one entry of a vector
        shape_ok = len(keys) == 3 and isinstance(keys[2], int)
    return shape_ok and _held(ref.path, ctrl, paths)


def _held(path: str, ctrl: Controller, paths: set[str]) -> bool:
    """Every value ``ctrl`` derives from ``path`` (or from the vector holding it: a source
    ``plant.num`` for ``plant.num.0``) is set by the batch itself."""
    return all(d in paths for d, (_, src) in ctrl.derived().items()
               if any(path == s or path.startswith(s + ".") for s in src))


def _ref_path(ref: FieldRef) -> str:
    """The controller-relative (``eso.design_delay``) or scenario path of ``ref``."""
    if ref.controller_block is not None:
        return ".".join(ref.controller_block)
    return ref.path


def _plant_run(s_i: Scenario, c_i: Controller, raw_plant: dict, refs: Sequence[FieldRef],
               cols: Sequence[int], row: np.ndarray) -> tuple[Scenario, CompiledRun]:
    """The variant of ``s_i`` whose plant has the plant-path fields of ``row`` set, compiled."""
    data = {"plant": raw_plant}
    for j in cols:
        data = set_raw(data, refs[j].keys, _coerce(refs[j], row[j]))
    try:
        plant = type(s_i.plant).model_validate(data["plant"])
    except ValidationError as e:
        raise ConfigError(_block_errors(e, ("plant",))) from None
    paths = {refs[j].path for j in cols}
    if not all(_held(p, c_i, set()) for p in paths):
        # the set's controller derives a value from the plant (cannot happen when the
        # columns were chosen by _plant_field; guarded so that it never runs wrongly)
        raise AssertionError("plant path with a derived controller value")
    s_v = s_i.model_copy(update={"plant": plant})
    return s_v, compile_run(s_v, c_i)


def _block_errors(err: ValidationError, key: tuple[str, ...]) -> str:
    prefix = ".".join(key)
    lines = []
    for ln in format_errors(err, "").splitlines()[1:]:
        ln = ln.strip()
        lines.append(prefix + (ln[len("(top level)"):] if ln.startswith("(top level)")
                               else "." + ln))
    return "; ".join(lines)


@dataclass(frozen=True)
class _Ctx:
    dt: float
    rounding: str
    uses_tde: bool
    scale: float        # output scale of the divergence bound (build.output_scale)
    t_final: float
    order: int = 2
    ts: float = 0.0     # the controller's sample time Ts [s] (its delays' and gains' step)
    ns: int = 1         # Ts in simulation steps


def _block_model(scn: Scenario, ctrl: Controller, key: tuple[str, ...]):
    node: Any = ctrl if key[0] in ("td", "nlsef", "eso", "law", "tde", "saturation",
                                   "pid") else scn
    for k in key:
        node = getattr(node, k)
    return node


# ---- preparation -------------------------------------------------------------------------

# Compiled base runs of recent (scenario, controller) pairs.  Tuning sends the same scenario
# every generation; compiling it once saves the matrix exponentials (and the BLAS worker
# threads they wake, which then spin on the cores the kernel needs for ~0.1 s).  An entry
# holds the scenario itself (so its id cannot be reused) and its dump (so a scenario
# changed in place since is compiled again).
_BASE_CACHE: dict[tuple[int, int], tuple[Scenario, dict, CompiledRun]] = {}
_BASE_CACHE_SIZE = 8


def _base_run(scn: Scenario, ctrl: Controller) -> CompiledRun:
    key = (id(scn), id(ctrl))
    dump = scn.model_dump()
    hit = _BASE_CACHE.get(key)
    if hit is not None and hit[0] is scn and hit[1] == dump:
        return hit[2]
    run = compile_run(scn, ctrl)
    if len(_BASE_CACHE) >= _BASE_CACHE_SIZE:
        # the oldest entry; list() is one step, and another thread may have taken it
        for old in list(_BASE_CACHE)[:1]:
            _BASE_CACHE.pop(old, None)
    _BASE_CACHE[key] = (scn, dump, run)
    return run


@dataclass
class Prepared:
    """Kernel inputs of a batch (one entry per valid set), before grouping by shape."""

    fp: np.ndarray                       # (B, NF)
    ip: np.ndarray                       # (B, NI) int64
    msets: np.ndarray                    # (B, NM)
    ssets: np.ndarray                    # (B, NS) status settings
    idx: np.ndarray                      # (B, NA) int64 into `variants`
    variants: list[list[np.ndarray]]     # per array argument: its distinct arrays
    window_names: tuple[str, ...]
    dt: float
    n_steps: int | None                  # common run length, None if it varies
    kernel: Any = loop.run_loop          # the closed loop of the batch's plant


def _same_bytes(x: np.ndarray, y: np.ndarray) -> bool:
    """``x`` and ``y`` (C-contiguous) hold the same bytes: bit for bit, so ``-0.0`` and
    ``0.0`` stay apart (what a single run would be handed), without copying either."""
    if x.shape != y.shape or x.dtype != y.dtype:
        return False
    if x.size == 0:
        return True
    return memoryview(x).cast("B") == memoryview(y).cast("B")


class _Dedup:
    """Distinct arrays per kernel argument, compared byte for byte."""

    def __init__(self) -> None:
        self.variants: list[list[np.ndarray]] = [[] for _ in range(_NA)]
        self._keys: list[dict] = [{} for _ in range(_NA)]

    def add(self, arrays: Sequence[np.ndarray], known: dict[int, int] | None = None
            ) -> np.ndarray:
        """Indices of ``arrays`` in the stacks; ``known``: slot → index of an array known
        to be equal to one already added (not compared again)."""
        out = np.empty(_NA, dtype=np.int64)
        for a, arr in enumerate(arrays):
            if known and a in known:
                out[a] = known[a]
                continue
            arr = np.ascontiguousarray(arr)
            key = (arr.shape, arr.dtype.str, hash(arr.tobytes()))
            hit = self._keys[a].get(key)
            if hit is None or not _same_bytes(self.variants[a][hit], arr):
                hit = len(self.variants[a])
                self.variants[a].append(arr)
                self._keys[a][key] = hit
            out[a] = hit
        return out


#: kernel arrays a plant-path variant shares with its base (the plant cannot change them)
_PLANT_FREE = tuple(ARRAY_ARGS.index(k) for k in ("ref", "d_in", "d_out", "windows"))


def _describe(refs: Sequence[FieldRef], row: Sequence[Any]) -> str:
    return ", ".join(f"{r.name}={float(v)!r}" for r, v in zip(refs, row))


def _coerce(ref: FieldRef, v: float) -> Any:
    v = float(v)
    if ref.integer and v.is_integer():
        return int(v)
    return v


def prepare(scn: Scenario, ctrl: Controller, refs: Sequence[FieldRef], values: np.ndarray,
            on_invalid: str = "raise", fast: bool = True, offset: int = 0
            ) -> tuple[Prepared, np.ndarray, dict[int, str]]:
    """Compile every parameter set into stacked kernel inputs.

    Parameters
    ----------
    scn, ctrl : Scenario, Controller
        Base scenario and the controller under study (one of ``scn.controllers``).
    refs : sequence of FieldRef
        The varied fields (:func:`tdeadrc.scenario.fields.resolve_field`).
    values : ndarray, shape (B, P)
        One row per set, one column per field.
    on_invalid : {"raise", "mark"}
        A set that fails validation or compilation raises :class:`ConfigError`
        (default) or is left out and reported.
    fast : bool
        Use the fast path for :data:`FAST_FIELDS` (``False`` compiles every set fully;
        the two give identical inputs).
    offset : int
        Number of the first set in messages (a chunk's position in its batch).

    Returns
    -------
    prepared : Prepared
        Inputs of the valid sets, in order.
    valid : ndarray of bool, shape (B,)
    errors : dict
        Set index → message for the invalid sets.
    """
    B = values.shape[0]
    ci = next(i for i, c in enumerate(scn.controllers) if c is ctrl)
    fast_keys = [(_fast_block(r, ctrl) if fast else None) for r in refs]
    paths = {_ref_path(r) for r in refs}
    plant_cols = [j for j, k in enumerate(fast_keys)
                  if fast and k is None and _plant_field(refs[j], ctrl, paths)]
    slow_cols = [j for j, k in enumerate(fast_keys) if k is None and j not in plant_cols]
    fast_cols = [j for j, k in enumerate(fast_keys) if k is not None]
    raw = scn.given() if slow_cols else None
    # blocks touched by the fast columns, each with the columns that set its fields
    blocks: dict[tuple[str, ...], list[int]] = {}
    for j in fast_cols:
        blocks.setdefault(fast_keys[j], []).append(j)

    dedup = _Dedup()
    fp_rows, ip_rows, ms_rows, ss_rows, idx_rows = [], [], [], [], []
    valid = np.zeros(B, dtype=bool)
    errors: dict[int, str] = {}
    base_cache: dict[tuple, tuple[Any, ...] | str] = {}
    window_names: tuple[str, ...] | None = None
    n_steps: set[int] = set()
    kernels: set = set()

    plant_cache: dict[tuple, tuple[Any, ...] | str] = {}
    raw_plants: dict[tuple, dict] = {}

    def _plant_variant(base: tuple, skey: tuple, row: np.ndarray) -> tuple[Any, ...] | str:
        # the base with the plant-path fields of `row` set: recompiled with that plant,
        # the arrays a plant cannot change shared with the base
        pkey = skey + tuple(float(row[j]) for j in plant_cols)
        hit = plant_cache.get(pkey)
        if hit is not None:
            return hit
        s_b, c_b, _, b_idx, ctx_b, _, _ = base
        raw_plant = raw_plants.get(skey)
        if raw_plant is None:
            raw_plant = raw_plants[skey] = s_b.plant.model_dump(exclude_unset=True)
        try:
            s_v, run = _plant_run(s_b, c_b, raw_plant, refs, plant_cols, row)
            out: tuple[Any, ...] | str = (
                s_v, c_b, run, dedup.add(_arrays_of(run), {a: int(b_idx[a])
                                                            for a in _PLANT_FREE}),
                ctx_b, np.array(run.metric_settings, dtype=float),
                np.array(run.status_settings, dtype=float))
        except MemoryLimitError:
            raise
        except (ConfigError, CompileError, DelayError, ValueError, ArithmeticError) as e:
            out = str(e)
        plant_cache[pkey] = out
        return out

    def fail(i: int, msg: str) -> None:
        text = f"parameter set {i + offset} ({_describe(refs, values[i])}): {msg}"
        if on_invalid == "raise":
            raise ConfigError(text)
        errors[i] = text

    for i in range(B):
        row = values[i]
        skey = tuple(float(row[j]) for j in slow_cols)
        base = base_cache.get(skey)
        if base is None:
            try:
                if slow_cols:
                    data = raw
                    for j in slow_cols:
                        data = set_raw(data, refs[j].keys, _coerce(refs[j], row[j]))
                    s_i = validate_scenario(data, "", warn=False)
                    c_i = s_i.controllers[ci]
                    run = compile_run(s_i, c_i)
                else:
                    s_i, c_i = scn, ctrl
                    run = _base_run(scn, ctrl)
                # a slow field may be the step or the rounding rule: take them from
                # this variant
                ctx = _Ctx(s_i.simulation.dt, s_i.simulation.delay_rounding, c_i.uses_tde,
                           output_scale(s_i.reference_scale(), run.d_out),
                           s_i.simulation.t_final, c_i.eso.order, *sample_time(s_i, c_i))
                base = (s_i, c_i, run, dedup.add(_arrays_of(run)), ctx,
                        np.array(run.metric_settings, dtype=float),
                        np.array(run.status_settings, dtype=float))
            except MemoryLimitError:
                raise            # about the batch as a whole, not this set
            except (ConfigError, CompileError, DelayError, ValueError, ArithmeticError) as e:
                base = str(e)
            base_cache[skey] = base
        if isinstance(base, str):
            fail(i, base)
            continue
        if plant_cols:
            base = _plant_variant(base, skey, row)
            if isinstance(base, str):
                fail(i, base)
                continue
        s_i, c_i, run, arr_idx, ctx, ms_row, ss_row = base
        fp = run.fp.copy()
        ip = run.ip.copy()
        try:
            for key, cols in blocks.items():
                model_cls, packer, _ = _FAST_BLOCKS[key]
                block = _block_model(s_i, c_i, key)
                upd = {refs[j].path.rsplit(".", 1)[-1] if refs[j].controller_block is None
                       else refs[j].controller_block[1]: _coerce(refs[j], row[j])
                       for j in cols}
                try:
                    m = model_cls.model_validate({**block.model_dump(), **upd})
                except ValidationError as e:
                    raise ConfigError(_block_errors(e, key)) from None
                packer(m, fp, ip, ctx)
            check_settings(fp)
        except (ConfigError, CompileError, DelayError, ValueError, ArithmeticError) as e:
            fail(i, str(e))
            continue
        if window_names is None:
            window_names = run.window_names
        elif run.window_names != window_names:
            raise ConfigError("the sets of a batch must share their metric windows "
                              f"(set {i} has {run.window_names}, not {window_names})")
        valid[i] = True
        fp_rows.append(fp)
        ip_rows.append(ip)
        ms_rows.append(ms_row)
        ss_rows.append(ss_row)
        idx_rows.append(arr_idx)
        n_steps.add(run.n_steps)
        # the fast path may change a flag of the structure (a finite rate limit, say)
        kernels.add(run.kernel if not blocks else loop.restructured(run.kernel, fp, ip,
                                                                     run.level))

    if window_names is None:
        window_names = tuple(scn.window_metrics())
    nv = len(fp_rows)
    prep = Prepared(
        fp=np.array(fp_rows, dtype=float).reshape(nv, loop.NF),
        ip=np.array(ip_rows, dtype=np.int64).reshape(nv, loop.NI),
        msets=np.array(ms_rows, dtype=float).reshape(nv, NM),
        ssets=np.array(ss_rows, dtype=float).reshape(nv, NS),
        idx=np.array(idx_rows, dtype=np.int64).reshape(nv, _NA),
        variants=dedup.variants, window_names=window_names, dt=scn.simulation.dt,
        n_steps=n_steps.pop() if len(n_steps) == 1 else None,
        kernel=kernels.pop() if len(kernels) == 1 else loop.run_loop)
    if kernels:
        # sets of several structures or state counts: the plant's loop that reads what
        # differs at run time (the varied fields cannot change the plant's functions)
        try:
            prep.kernel = loop.common_loop(kernels)
        except ValueError:
            raise ConfigError("the sets of a batch must share one plant model") from None
    elif nv and int(prep.ip[:, loop.I_N].sum()) >= loop.STRUCTURE_STEPS:
        # a large batch of one structure: the loop specialised for all of it
        full = {loop.structure(prep.fp[i], prep.ip[i], "structure") for i in range(nv)}
        if len(full) == 1:
            prep.kernel = loop.restructured(prep.kernel, prep.fp[0], prep.ip[0], "structure",
                                            spliced_plant=True)
    return prep, valid, errors
