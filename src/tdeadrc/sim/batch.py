"""Batch simulation: many parameter sets of one scenario, run in parallel.

The module is long because the threaded driver and :class:`BatchResult` share the
layout of the inputs and outputs, and the public entry points (in-process and chunked
through an executor) sit next to them; the preparation of the inputs is in
:mod:`tdeadrc.sim.batchprep`.

:func:`simulate_batch` runs ``B`` variants of a scenario's controller, each variant
being the scenario with some numeric fields changed (gains, η, L, ωe, plant delay,
hysteresis, disturbance amplitude …; see :mod:`tdeadrc.scenario.fields`).  Each variant is
compiled by :func:`tdeadrc.sim.build.compile_run`, exactly as a single run is, and
:func:`run_prepared` runs each through the very compiled functions a single run calls
(the closed loop of :func:`tdeadrc.sim.loop.loop_for`, the indices
:func:`tdeadrc.sim.metrics.metric_vector`, the status :func:`tdeadrc.sim.status.classify_run`),
on as many threads as there are cores: those functions release the GIL, so the threads
run side by side, and a batch gives, bit for bit, what running each variant alone gives.
Nothing is compiled for a batch beyond what a single run of the same plant and structure
compiles (no parallel kernel of its own, whose compilation re-optimised the whole loop
inside it, 8–9 s per plant).

Preparation (Python side, :mod:`tdeadrc.sim.batchprep`)
-----------------------------------------------------------
*Slow path*: the raw mapping of the scenario is copied with the fields set, validated
(pydantic) and compiled.  About 0.2–0.3 ms per set.

*Fast path*: fields that only move entries of the packed vectors ``fp``/``ip``
(:data:`FAST_FIELDS`: NLSEF, ESO and law gains, TD, η and L of the TDE, saturation
limits, hysteresis parameters, the state-dependent disturbance gains, the divergence
bound) are patched into a copy of the base run's vectors after validating only the block
that owns them.  A set that also changes slow fields is compiled once per distinct
combination of its slow values, and its fast fields are patched on top.

*Plant path*: the plant's delays and the entries of its gain vectors ``num``, ``B``, ``C``
(:data:`~tdeadrc.sim.batchprep.PLANT_FIELDS`, what a robustness band varies) are set on
the plant alone, validated as that block, and the scenario is compiled with that plant by
the single run's own compiler; the reference and disturbance samples are shared with the
base.  A value the controller derives from such a field (the default ``eso.design_delay``)
sends it to the slow path, unless the batch sets that value itself.  Tests check that
the paths give identical kernel inputs and results, and each set what its single run
gives.

Kernel inputs
-------------
``fp`` and ``ip`` are stacked per set, shape ``(B, NF)`` and ``(B, NI)``.  Every other
array of :meth:`~tdeadrc.sim.build.CompiledRun.kernel_args` (plant segments, predictor
matrices, reference and disturbance samples) and the overshoot windows are
*deduplicated*: each distinct array is stored once and an index matrix
``idx[set, argument]`` points each set at its copy.

Status, diverging or invalid sets
---------------------------------
Each run is classified right after it ends by :func:`tdeadrc.sim.status.classify_run`, the
function :func:`tdeadrc.simulate` uses, so ``status`` needs no kept trajectory.  A run
whose output leaves the divergence bound is a result: its status is diverged, its metrics
are ``NaN`` and ``steps`` tells where it stopped.  An oscillating run (or one diverging by
a growing oscillation) ran to the end: its metrics are computed and its status marks
them.  A set that fails validation or compilation raises
:class:`~tdeadrc.scenario.config.ConfigError` before any run starts, or, with
``on_invalid="mark"`` (what tuning uses), is reported with ``valid = False``, status
:data:`INVALID` and its message in ``errors``.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numba
import numpy as np

from .._jit import compile_once
from ..scenario.config import ConfigError, Controller, Scenario
from ..scenario.fields import resolve_field
from . import loop
from .batchprep import _NA, ARRAY_ARGS, FAST_FIELDS, Prepared, prepare
from .build import time_grid
from .limits import check_memory, n_steps, ring_bytes
from .executor import get_executor
from .metrics import BASE_METRICS, metric_vector
from .status import CONVERGED, DIVERGED, S_TRACK, STATUS_NAMES, classify_run
from .timeresp import _controller, as_scenario

#: status code of a set that failed validation (``on_invalid="mark"``)
INVALID = -1

# ---- running -----------------------------------------------------------------------------

# one batch at a time per process: two concurrent batches (threads of a Dask worker, or a
# user's own threads) would only oversubscribe the cores
_BATCH_LOCK = threading.Lock()


def batch_threads(threads: int | None = None) -> int:
    """Threads a batch runs on: ``threads`` (at least 1, at most numba's thread count
    ``NUMBA_NUM_THREADS``, the CPUs by default), or numba's current setting
    (:func:`numba.get_num_threads`) when None."""
    if threads is None:
        return numba.get_num_threads()
    return max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS))


def batch_bytes(sets: int, n_steps: int, keep: str, threads: int | None = None,
                max_lag: int | None = None) -> int:
    """Estimated memory [B] of running ``sets`` runs of ``n_steps`` samples as one batch.

    Kept trajectories, ``8 B × sets × N`` for ``keep="y"`` and ``NREC`` times that for
    ``"all"`` (whose ``y`` is a view of its first channel), plus the working memory of
    the runs in flight: an output buffer and the ring buffers of each thread.
    """
    n_threads = min(batch_threads(threads), max(sets, 1))
    per = {"none": 0, "y": 1, "all": loop.NREC}[keep]
    lag = n_steps if max_lag is None else min(max_lag, n_steps)
    work = (0 if keep == "y" else n_threads * 8 * n_steps) + n_threads * 7 * ring_bytes(lag)
    return sets * 8 * n_steps * per + work


def _keep_advice(keep: str) -> str:
    out = "use fewer sets (or chunks), shorten simulation.t_final or increase simulation.dt"
    if keep == "all":
        out += ", or keep only y (keep=\"y\")"
    elif keep == "y":
        out += ", or keep no trajectories (keep=\"none\")"
    return out


_REF = ARRAY_ARGS.index("ref")    # the reference among the arrays (windows come last)


def _kernel_args(prep: Prepared, arrays: list[list[np.ndarray]], i: int, y: np.ndarray,
                 rec: np.ndarray, eff: np.ndarray) -> tuple:
    """The arguments of the closed loop for prepared set ``i`` (``arrays``: the
    C-contiguous variants of :attr:`Prepared.variants`), outputs ``y, rec, eff``."""
    a = prep.idx[i]
    return (prep.fp[i], prep.ip[i], *[arrays[j][a[j]] for j in range(_NA - 1)], y, rec, eff)


def _run_set(kernel, prep: Prepared, arrays: list[list[np.ndarray]], i: int, y: np.ndarray,
             rec: np.ndarray, out: np.ndarray, st: np.ndarray) -> int:
    """Set ``i``: its closed loop, then its indices into ``out`` (``NaN`` when the run did
    not complete; the loop itself writes the effort indices at the end of ``out``) and
    ``[status code, step of divergence]`` into ``st``.  Returns the completed steps.

    The three calls are compiled functions that release the GIL, so the threads of a
    batch run them side by side; what is Python here costs microseconds per run.
    """
    args = _kernel_args(prep, arrays, i, y, rec, out[out.shape[0] - loop.NEFF:])
    d = int(kernel(*args))
    a = prep.idx[i]
    ref, windows = arrays[_REF][a[_REF]], arrays[_NA - 1][a[_NA - 1]]
    N = int(prep.ip[i, loop.I_N])
    dt = float(prep.fp[i, loop.F_DT])
    s = prep.ssets[i]
    if d == N:
        metric_vector(y, ref, dt, prep.msets[i], windows, out)
    else:
        out[:] = np.nan
    if s[S_TRACK] != 0.0:   # the reference moves in the judged tail: judge y - r
        e = np.empty(N)
        np.subtract(y[:d], ref[:d], out=e[:d])
        code, k_div = classify_run(e, d, N, dt, s)
    else:
        code, k_div = classify_run(y, d, N, dt, s)
    st[0] = code
    st[1] = k_div
    return d


def run_prepared(prep: Prepared, keep: str = "none", threads: int | None = None,
                 rows: np.ndarray | None = None, n_rows: int | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None,
                            np.ndarray | None]:
    """Run prepared sets, each through the very compiled loop, indices and status
    functions a single run calls, on :func:`batch_threads` threads.

    Returns ``(done, metrics, status, y, rec)``: completed steps ``(B,)``, indices
    ``(B, M)`` (``NaN`` if not completed or undefined), ``[status code, step of
    divergence]`` per set ``(B, 2)`` and, if kept, outputs ``(n_rows, N)`` and every
    channel ``(n_rows, N, NREC)``, prepared set ``i`` in row ``rows[i]`` (default: row
    ``i`` of ``B``; rows no set writes stay zero).  With ``keep="all"`` the outputs are a
    view of channel ``y``.

    The threads take the next set as they finish one (a run that diverges early frees
    its thread early), and every set writes only its own rows, so the results do not
    depend on the thread count or on which thread ran which set.  An interrupt
    (``KeyboardInterrupt``) stops the threads after the runs they are in.

    Raises
    ------
    tdeadrc.sim.build.MemoryLimitError
        Before anything is allocated, when :func:`batch_bytes` exceeds the budget.
    """
    B = prep.fp.shape[0]
    M = len(BASE_METRICS) + len(prep.window_names) + loop.NEFF
    done = np.zeros(B, dtype=np.int64)
    metrics = np.full((B, M), np.nan)
    status = np.zeros((B, 2), dtype=np.int64)
    # "all" records y among its channels: a separate copy would only double the memory
    keep_y = keep == "y"
    keep_rec = keep == "all"
    if (keep_y or keep_rec) and B and prep.n_steps is None:
        raise ConfigError("keeping trajectories needs one run length for every set")
    rows = np.arange(B, dtype=np.int64) if rows is None else np.asarray(rows, dtype=np.int64)
    n_rows = B if n_rows is None else int(n_rows)
    N = prep.n_steps or 0
    n_max = 0
    if B:
        n_max = int(prep.ip[:, loop.I_N].max())
        lags = [int(prep.ip[:, c].max()) for c in (loop.I_ND, loop.I_NL)]
        lags += [int(v.max(initial=0)) for a in (5, 6) for v in prep.variants[a]]
        check_memory(batch_bytes(n_rows if (keep_y or keep_rec) else B, max(N, n_max), keep,
                                 threads, max(lags)),
                     f"a batch of {n_rows} sets of {max(N, n_max)} steps (keep={keep!r})",
                     _keep_advice(keep))
    y_all = np.zeros((n_rows, N)) if keep_y else None
    rec_all = np.zeros((n_rows, N, loop.NREC)) if keep_rec else None
    if keep_rec:
        y_all = rec_all[:, :, loop.R_Y]
    if B == 0:
        return done, metrics, status, y_all, rec_all
    # the compiled loop is specialised for C-contiguous arrays: another layout would
    # compile it again
    arrays = [[np.ascontiguousarray(v) for v in var] for var in prep.variants]
    kernel = prep.kernel
    no_rec = np.zeros((0, loop.NREC))
    # compiled (or loaded) here, once per machine, rather than by the first thread's run
    compile_once(kernel, _kernel_args(
        prep, arrays, 0, y_all[rows[0]] if keep_y else np.zeros(int(prep.ip[0, loop.I_N])),
        rec_all[rows[0]] if keep_rec else no_rec, np.zeros(loop.NEFF)))
    sets = iter(range(B))
    take = threading.Lock()
    stop = threading.Event()

    def work() -> None:
        # each thread reuses one output buffer: a fresh one per run costs page faults
        scratch = None if keep_y else np.zeros(n_max)
        while not stop.is_set():
            with take:
                i = next(sets, None)
            if i is None:
                return
            n = int(prep.ip[i, loop.I_N])
            y = y_all[rows[i]] if keep_y else scratch[:n]
            rec = rec_all[rows[i]] if keep_rec else no_rec
            done[i] = _run_set(kernel, prep, arrays, i, y, rec, metrics[i], status[i])

    errors: list[BaseException] = []

    def guarded() -> None:
        # an exception ends this thread, stops the others and is raised by the caller
        try:
            work()
        except BaseException as exc:
            errors.append(exc)
            stop.set()

    n_threads = min(batch_threads(threads), B)
    with _BATCH_LOCK:
        if n_threads == 1:
            work()
            return done, metrics, status, y_all, rec_all
        pool = [threading.Thread(target=guarded, name=f"tdeadrc-batch-{t}", daemon=True)
                for t in range(n_threads)]
        for t in pool:
            t.start()
        try:
            for t in pool:
                t.join()
        except BaseException:   # an interrupt: the threads end after their current runs
            stop.set()
            for t in pool:
                t.join()
            raise
    if errors:
        raise errors[0]
    return done, metrics, status, y_all, rec_all


# ---- public API --------------------------------------------------------------------------

@dataclass
class BatchResult:
    """Outcome of :func:`simulate_batch`, one row per parameter set (in input order).

    Attributes
    ----------
    fields : tuple of str
        The varied fields, as given.
    paths : tuple of str
        Their dotted paths (aliases expanded).
    values : ndarray, shape (B, P)
        The parameter sets.
    valid : ndarray of bool, shape (B,)
        ``False`` for a set that failed validation or compilation (``on_invalid="mark"``).
    status : ndarray of int, shape (B,)
        Status codes (:data:`tdeadrc.sim.status.CONVERGED`, ``OSCILLATING``, ``DIVERGED``;
        :data:`INVALID` = -1 for an invalid set); :meth:`status_names` gives them as text
        and :attr:`converged` as booleans.
    steps : ndarray of int, shape (B,)
        Completed steps (``n_steps`` unless stopped at the divergence bound; ``-1`` for an
        invalid set).
    diverged_at : ndarray of float, shape (B,)
        Time of divergence [s] (as :attr:`tdeadrc.sim.timeresp.Result.diverged_at`;
        ``NaN`` unless diverged).
    metric_names : tuple of str
        :data:`tdeadrc.sim.metrics.BASE_METRICS`, the overshoot windows, then the
        control-effort indices :data:`tdeadrc.sim.loop.EFFORT_METRICS` (``peak_u``,
        ``tv_u``, ``int_u2``, ``sat_time``: over the whole run, of ``u_sat``, what the
        plant receives; then ``peak_u_cmd``, ``tv_u_cmd``, ``int_u2_cmd`` of the command
        ``u`` before the limits).
    metrics : ndarray, shape (B, M)
        The indices; ``NaN`` for runs stopped at the divergence bound, invalid sets and a
        level never reached.  Computed for oscillating runs: read them with ``status``.
    dt : float
        Simulation step [s].
    n_steps : int or None
        Samples per run when every set has the same length.
    y : ndarray, shape (B, N), optional
        Measured outputs (``keep="y"`` or ``"all"``, then a view of ``signals[:, :, 0]``);
        zero after divergence.
    signals : ndarray, shape (B, N, NREC), optional
        Every channel of :data:`tdeadrc.sim.loop.CHANNELS` (``keep="all"``).
    errors : dict
        Set index → message for invalid sets.
    """

    fields: tuple[str, ...]
    paths: tuple[str, ...]
    values: np.ndarray
    valid: np.ndarray
    status: np.ndarray
    steps: np.ndarray
    diverged_at: np.ndarray
    metric_names: tuple[str, ...]
    metrics: np.ndarray
    dt: float
    n_steps: int | None
    y: np.ndarray | None = None
    signals: np.ndarray | None = None
    errors: dict[int, str] = field(default_factory=dict)

    def __len__(self) -> int:
        return self.values.shape[0]

    def metric(self, name: str) -> np.ndarray:
        """Column ``name`` of :attr:`metrics`, shape ``(B,)``."""
        try:
            return self.metrics[:, self.metric_names.index(name)]
        except ValueError:
            raise KeyError(f"no metric {name!r}; have {list(self.metric_names)}") from None

    @property
    def converged(self) -> np.ndarray:
        """``status == CONVERGED`` (``False`` for invalid sets), shape ``(B,)``."""
        return self.status == CONVERGED

    @property
    def stable(self):
        raise AttributeError("BatchResult.stable was replaced by BatchResult.status (codes), "
                             "status_names() and converged")

    def status_names(self) -> list[str]:
        """Status of each set as text (``"invalid"`` for an invalid set)."""
        return [STATUS_NAMES[c] if c >= 0 else "invalid" for c in self.status.tolist()]

    def counts(self) -> dict[str, int]:
        """How many sets have each status (and how many are invalid)."""
        out = {name: int((self.status == code).sum()) for code, name in enumerate(STATUS_NAMES)}
        out["invalid"] = int((self.status == INVALID).sum())
        return out

    def metrics_dict(self, i: int) -> dict[str, float | None]:
        """Set ``i``'s indices as :attr:`tdeadrc.sim.timeresp.Result.metrics` gives them."""
        return {n: (None if not math.isfinite(v) else float(v))
                for n, v in zip(self.metric_names, self.metrics[i])}

    def t(self) -> np.ndarray:
        """Sample instants [s] of the kept trajectories."""
        return np.arange(self.n_steps or 0) * self.dt

    @classmethod
    def concat(cls, parts: Sequence["BatchResult"]) -> "BatchResult":
        """Join results of consecutive chunks (in order)."""
        first = parts[0]
        errors: dict[int, str] = {}
        offset = 0
        for p in parts:
            errors.update({offset + k: v for k, v in p.errors.items()})
            offset += len(p)
        lengths = {p.n_steps for p in parts if len(p)}
        signals = None if first.signals is None else np.concatenate([p.signals for p in parts])
        return cls(
            fields=first.fields, paths=first.paths,
            values=np.concatenate([p.values for p in parts]),
            valid=np.concatenate([p.valid for p in parts]),
            status=np.concatenate([p.status for p in parts]),
            steps=np.concatenate([p.steps for p in parts]),
            diverged_at=np.concatenate([p.diverged_at for p in parts]),
            metric_names=first.metric_names,
            metrics=np.concatenate([p.metrics for p in parts]),
            dt=first.dt, n_steps=lengths.pop() if len(lengths) == 1 else None,
            # with every channel kept, y stays a view of channel y (no second copy)
            y=None if first.y is None else signals[:, :, loop.R_Y] if signals is not None
            else np.concatenate([p.y for p in parts]),
            signals=signals,
            errors=errors)


def _numbers(name: str, v: Any) -> np.ndarray:
    """``v`` as a float array; a string or another non-number is refused, naming ``name``."""
    try:
        # an array is checked by its dtype; anything else element by element (NumPy would
        # read True as 1.0 and "0.5" as a string array)
        arr = v if isinstance(v, np.ndarray) else np.asarray(v, dtype=object)
        if arr.dtype == object:
            for x in arr.reshape(-1):
                if isinstance(x, (bool, np.bool_)) or not isinstance(
                        x, (int, float, np.integer, np.floating)):
                    if isinstance(x, (list, tuple, np.ndarray)):
                        raise ValueError("ragged")
                    x = x.item() if isinstance(x, np.generic) else x
                    raise ConfigError(f"{name} = {x!r}: must be a number")
        elif arr.dtype.kind not in "fiu":
            x = arr.reshape(-1)[0].item() if arr.size else arr.dtype
            raise ConfigError(f"{name} = {x!r}: must be a number")
        return arr.astype(float)
    except ValueError as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(f"{name}: rows of different lengths, not a table of numbers"
                          ) from None


def _as_table(params: Mapping[str, Sequence[float]] | None, fields: Sequence[str] | None,
              values: Any) -> tuple[list[str], np.ndarray]:
    if params is not None:
        if fields is not None or values is not None:
            raise TypeError("give params, or fields and values, not both")
        if not isinstance(params, Mapping):
            raise ConfigError(f"params: expected a mapping field -> values, not "
                              f"{type(params).__name__}")
        names = [str(n) for n in params]
        cols = []
        for n in params:
            col = _numbers(f"params[{n!r}]", params[n])
            if col.ndim > 1:
                raise ConfigError(f"params[{n!r}]: expected one value per set (a 1-D "
                                  f"sequence), got an array of shape {col.shape}")
            cols.append(col.reshape(-1))
        lengths = {c.shape[0] for c in cols}
        if len(lengths) > 1:
            raise ConfigError(f"the parameter columns have different lengths "
                              f"({dict(zip(names, (c.shape[0] for c in cols)))})")
        n = lengths.pop() if lengths else 0
        table = np.column_stack(cols) if cols else np.zeros((n, 0))
        return names, table.reshape(n, len(names))
    if isinstance(fields, str):
        fields = [fields]
    names = list(fields or [])
    table = _numbers("values", values if values is not None else np.zeros((0, len(names))))
    if table.ndim == 1:
        table = table.reshape(-1, len(names)) if names else table.reshape(-1, 0)
    if table.ndim != 2 or table.shape[1] != len(names):
        raise ConfigError(f"values must have shape (sets, {len(names)}), got {table.shape}")
    return names, table


def run_chunk(scn: Scenario, controller: str, names: Sequence[str], values: np.ndarray,
              keep: str = "none", on_invalid: str = "raise", fast: bool = True,
              threads: int | None = None, offset: int = 0) -> BatchResult:
    """Run one chunk of a batch in this process (the unit of work sent to an executor).

    ``offset`` is the index of the chunk's first set in the whole batch (for messages).
    """
    ctrl = scn.controller(controller)
    refs = [resolve_field(scn, ctrl, n) for n in names]
    prep, valid, errors = prepare(scn, ctrl, refs, values, on_invalid, fast, offset)
    B = values.shape[0]
    done, met, st, y, rec = run_prepared(prep, keep, threads, rows=np.flatnonzero(valid),
                                         n_rows=B)
    steps = np.full(B, -1, dtype=np.int64)
    metrics = np.full((B, met.shape[1]), np.nan)
    status = np.full(B, INVALID, dtype=np.int64)
    diverged_at = np.full(B, np.nan)
    steps[valid] = done
    metrics[valid] = met
    status[valid] = st[:, 0]
    diverged_at[valid] = np.where(st[:, 0] == DIVERGED, st[:, 1] * prep.dt, np.nan)
    n_steps = prep.n_steps
    if n_steps is None:
        n_steps = int(round(scn.simulation.t_final / scn.simulation.dt)) + 1 if not (
            valid.any()) else None
    return BatchResult(tuple(names), tuple(r.path for r in refs), values, valid, status,
                       steps, diverged_at,
                       BASE_METRICS + prep.window_names + loop.EFFORT_METRICS, metrics,
                       prep.dt, n_steps, y, rec, errors)


def simulate_batch(scenario: Scenario, params: Mapping[str, Sequence[float]] | None = None,
                   *, fields: Sequence[str] | None = None, values: Any = None,
                   controller: str | Controller | None = None, keep: str = "none",
                   on_invalid: str = "raise", executor: Any = None,
                   chunk_size: int | None = None, threads: int | None = None,
                   fast: bool = True) -> BatchResult:
    """Simulate many parameter sets of one controller in parallel.

    Parameters
    ----------
    scenario : Scenario
        Validated base scenario.
    params : mapping of str to array-like, optional
        Field name (alias or dotted path, see :mod:`tdeadrc.scenario.fields`) → one value per set.
    fields, values : optional
        Alternative to ``params``: field names and a ``(sets, fields)`` array.
    controller : str or Controller, optional
        Controller under study (may be omitted when the scenario has one).
    keep : {"none", "y", "all"}
        Keep no trajectories (default), the measured output, or every channel.  Memory is
        ``8 B × sets × samples`` for ``"y"`` and ``NREC`` = 11 times that for ``"all"``
        (its ``y`` is a view of the first channel); a batch above the budget of
        :func:`tdeadrc.sim.build.memory_limit` is refused before it starts.
    on_invalid : {"raise", "mark"}
        What to do with a set that fails validation or compilation.
    executor : optional
        ``None``/``"local"`` (this machine's cores), a ``dask.distributed.Client``, a
        scheduler address ``"tcp://host:port"`` or an executor of
        :mod:`tdeadrc.sim.executor`.
    chunk_size : int, optional
        Sets per task on a Dask cluster (default: about four tasks per worker).
    threads : int, optional
        Threads of the batch, ``>= 1`` (default: numba's thread count, all cores unless
        set; more than ``NUMBA_NUM_THREADS`` are capped at that number).
    fast : bool
        Patch :data:`FAST_FIELDS` directly instead of compiling every set.

    Returns
    -------
    BatchResult
        Identical, set by set, to :func:`tdeadrc.simulate` on each variant.

    Raises
    ------
    ConfigError
        Unknown or non-numeric field, or (``on_invalid="raise"``) a set that does not
        validate, before any run starts.
    """
    if keep not in ("none", "y", "all"):
        raise ConfigError(f"keep = {keep!r}: must be 'none', 'y' or 'all'")
    if on_invalid not in ("raise", "mark"):
        raise ConfigError(f"on_invalid = {on_invalid!r}: must be 'raise' or 'mark'")
    for name, n in (("threads", threads), ("chunk_size", chunk_size)):
        if n is not None and (isinstance(n, bool) or not isinstance(n, (int, np.integer))
                              or n < 1):
            raise ConfigError(f"{name} = {n!r}: must be a whole number >= 1")
    scenario = as_scenario(scenario)
    ctrl = _controller(scenario, controller)
    if not any(c is ctrl for c in scenario.controllers):
        scenario = scenario.model_copy(update={"controllers": [ctrl]})
        ctrl = scenario.controllers[0]
    names, table = _as_table(params, fields, values)
    for n in names:
        resolve_field(scenario, ctrl, n)          # refuse bad names before any work
    with get_executor(executor) as ex:
        return run_batch(ex, scenario, ctrl.name, names, table, keep=keep,
                         on_invalid=on_invalid, fast=fast, threads=threads,
                         chunk_size=chunk_size)


def run_batch(ex, scn: Scenario, controller: str, names: Sequence[str], values: np.ndarray,
              *, keep: str = "none", on_invalid: str = "raise", fast: bool = True,
              threads: int | None = None, chunk_size: int | None = None) -> BatchResult:
    """Run a batch on executor ``ex`` (:mod:`tdeadrc.sim.executor`): cut into the chunks
    it asks for, each run by :func:`run_chunk`, joined in order.

    The kept trajectories of the whole batch end up here: they are checked against the
    memory budget (:func:`batch_bytes`) before any set is prepared.
    """
    if keep != "none":
        B, N = values.shape[0], n_steps(scn)
        check_memory(batch_bytes(B, N, keep, threads), f"a batch of {B} sets of {N} steps "
                     f"(keep={keep!r})", _keep_advice(keep))
    parts = ex.chunks(values.shape[0], chunk_size)
    results = ex.map(run_chunk, scn, [(controller, list(names), np.ascontiguousarray(values[s]),
                                      keep, on_invalid, fast, threads, s.start)
                                     for s in parts])
    return results[0] if len(results) == 1 else BatchResult.concat(results)


def kernel_inputs(scenario: Scenario, controller: str | Controller | None,
                  params: Mapping[str, Sequence[float]], fast: bool = True
                  ) -> list[tuple[np.ndarray, ...]]:
    """Per-set kernel inputs ``(fp, ip, msets, ssets, arrays...)`` as the batch would feed them.

    For checking that the fast path and full compilation agree; not needed to run.
    """
    ctrl = _controller(scenario, controller)
    names, table = _as_table(params, None, None)
    refs = [resolve_field(scenario, ctrl, n) for n in names]
    prep, _, _ = prepare(scenario, ctrl, refs, table, "raise", fast)
    out = []
    for i in range(prep.fp.shape[0]):
        arrays = tuple(prep.variants[a][prep.idx[i, a]] for a in range(_NA))
        out.append((prep.fp[i], prep.ip[i], prep.msets[i], prep.ssets[i]) + arrays)
    return out


__all__ = ["ARRAY_ARGS", "BatchResult", "FAST_FIELDS", "INVALID", "kernel_inputs", "prepare",
           "run_batch", "run_chunk", "run_prepared", "simulate_batch", "time_grid"]
