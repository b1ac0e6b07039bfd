"""The worker processes of ``tdeadrc reproduce``: report parts run beside the experiments.

:func:`start_parts` starts the last report parts in worker processes (forked on Linux)
while the calling process runs the paper's experiments; a worker first compiles what the
experiments need besides the loop the calling process starts with, and their other loops
(:func:`_warm_up`), so that a new machine compiles them side by side, each once; a
worker done early takes the calling process's last parts (:class:`Parts`).  The workers
leave Ctrl-C to their parent, die with it, and
:func:`stop_workers` ends them at once after an error or an interrupt, removing the
temporary files they were writing.  :class:`Progress` is the progress line every part
prints.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from ..output.files import remove_tmp_files
from ..output.tables import ReportPart
from ..scenario.load import load_scenario
from ..sim.executor import single_blas_thread


class Progress:
    """One line per step on stderr, with the elapsed time since ``t0``."""

    def __init__(self, quiet: bool = False, t0: float | None = None):
        self.quiet = quiet
        self.t0 = time.perf_counter() if t0 is None else t0

    def __call__(self, message: str) -> None:
        if not self.quiet:
            print(f"[{time.perf_counter() - self.t0:6.1f} s] {message}", file=sys.stderr,
                  flush=True)

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.t0


def run_part(ext: str, out: Path, quiet: bool, t0: float | None = None) -> ReportPart:
    """Run one report part given as ``"module:function"`` (also in a worker process)."""
    mod, _, fn = ext.partition(":")
    return getattr(importlib.import_module(mod), fn)(out, Progress(quiet, t0))


class Parts:
    """The report parts of one ``reproduce`` as :func:`start_parts` shared them out:
    :meth:`result` gives part ``i``, run in a worker or in this process.

    A part this process was to run is also offered to the workers, after their own: the
    first process to claim it (one shared flag per part, set under its lock) runs it, so
    a worker that is done early takes this process's last parts instead of idling (from
    an empty cache this process's experiments also draw every figure), and where this
    process gets there first (a filled cache) nothing changes.  Either way the part's
    result is the same: parts are independent of each other and of who runs them.
    """

    def __init__(self, futures: dict[int, Any] | None = None,
                 offered: dict[int, Any] | None = None, claims=None) -> None:
        self.futures = futures or {}      # parts the workers run
        self.offered = offered or {}      # parts of this process also offered to them
        self.claims = claims

    def __bool__(self) -> bool:
        return bool(self.futures)

    def result(self, i: int, ext: str, out: Path, quiet: bool, t0: float) -> ReportPart:
        """Part ``i`` (``ext``, see :func:`run_part`): a worker's result, or run here."""
        if i in self.futures:
            return self.futures[i].result()
        if i in self.offered and not _claim(self.claims, i):
            return self.offered[i].result()      # a worker claimed it first
        return run_part(ext, out, quiet, t0)


_CLAIMS = None     # in a worker: the claim flags of the parts (Parts)


def _claim(claims, i: int) -> bool:
    """Claim part ``i``: whether this process is the first to."""
    with claims.get_lock():
        if claims[i]:
            return False
        claims[i] = 1
        return True


def _run_unclaimed(i: int, ext: str, out: Path, quiet: bool, t0: float) -> ReportPart | None:
    """In a worker: run offered part ``i`` unless the parent (or another worker) has
    claimed it (``None`` then)."""
    return run_part(ext, out, quiet, t0) if _claim(_CLAIMS, i) else None


def _init(parent: int, out: Path, claims=None) -> None:
    """Set up a worker process: it leaves Ctrl-C to the parent and dies with it.

    Ctrl-C reaches every process of the terminal's group; the parent then ends the
    workers itself, so a worker ignores SIGINT (else each would print its own traceback).
    A watchdog thread notices when the parent is gone (the worker is re-parented, even
    after a SIGKILL that runs no cleanup in the parent), removes the temporary files of
    this worker and of the dead parent, and exits, so no orphan keeps computing and
    writing.  The compiled kernels release the GIL, so the watchdog runs during them too.
    """
    global _CLAIMS
    _CLAIMS = claims
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # a forked worker inherits the command line's SIGTERM handler and its wake-up pipe:
    # the parent's terminate() must simply end it, and its signals are not the parent's
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if os.name == "posix":
        signal.set_wakeup_fd(-1)
    single_blas_thread()   # as in the parent: a spawned process starts with the defaults

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.25)
        remove_tmp_files(out, [os.getpid(), parent])
        os._exit(1)

    if os.name == "posix":  # elsewhere a process is not re-parented; getppid stays put
        threading.Thread(target=watch, name="tdeadrc-parent-watch", daemon=True).start()


def _warm_up(experiments: tuple[str, ...]) -> None:
    """In a worker, first: compile what the ``paper-<experiment>`` runs need besides their
    loops, then their closed loops, while this process's parent compiles its first loop
    (:func:`first_loop`).

    The cold path of ``fhan`` that the paper's loops call, Figure 1's hysteresis path, the
    functions every run calls after its loop (indices, status) and the analyses' status
    check are compiled here first, each on the argument types the runs give it, so that
    the parent, busy with the loop meanwhile, later loads them from the cache instead of
    compiling them a second time.  The loops follow, in the reverse of the order the
    experiments need them, through :func:`tdeadrc._jit.compile_once`: a loop is compiled by
    one process and loaded from the cache by the other.  A loop the parent is compiling
    at that moment is left to it (the paper's ADRC structures share one loop,
    :func:`tdeadrc.sim.build.loop_predictor_states`, the parent's first): this process
    goes on with its report part, whose linear analyses need no loop
    (:mod:`tdeadrc.paper.section47`), and loads the loop from the cache when its
    simulations start.  Best effort: an error here shows again, reported, where the
    experiments run.
    """
    import numpy as np

    from .._jit import compile_once
    from ..blocks.han import _fhan_extreme
    from ..blocks.hysteresis import duhem_response
    from ..sim import loop
    from ..sim import status as st
    from ..sim.build import compile_run
    from ..sim.timeresp import metrics_from_output

    try:
        # first what the parent's loop calls (not inlined; reached while the parent types
        # the loop, which then loads it from the cache), then Figure 1's hysteresis path,
        # which the parent draws once that loop is ready
        _fhan_extreme(1.0, 0.0, 1.0, 1.0)
        h = load_scenario("paper-fig1").hysteresis
        duhem_response(np.zeros(2), h.gamma, h.alpha, h.beta, 0.0, h.method)
        scn = load_scenario(f"paper-{experiments[0]}")
        run = compile_run(scn, scn.controllers[0])
        y = np.zeros(run.n_steps)
        metrics_from_output(run, y)
        st.classify_run(y, run.n_steps, run.n_steps, run.dt, run.status_settings)
        d = scn.status   # as tdeadrc.analysis.delaysweep.convergence calls it
        st.classify(y, y.shape[0], run.n_steps, run.dt, 1.0, d.tail_fraction, d.decay_rate,
                    d.growth_rate, d.swing, d.band, d.rest_level)
    except Exception:   # noqa: BLE001 (see the docstring)
        pass
    seen = set()
    try:
        for exp in reversed(experiments):
            scn = load_scenario(f"paper-{exp}")
            for ctrl in reversed(scn.controllers):
                run = compile_run(scn, ctrl)
                if run.kernel not in seen:
                    seen.add(run.kernel)
                    compile_once(run.kernel, (*run.kernel_args(), np.zeros(run.n_steps),
                                              np.zeros((0, loop.NREC)), np.zeros(loop.NEFF)),
                                 wait=False)
    except Exception:   # noqa: BLE001 (see the docstring)
        pass


def first_loop(experiment: str) -> None:
    """Compile (or load) the closed loop of the first controller of ``paper-<experiment>``,
    under :func:`tdeadrc._jit.compile_lock`: what the calling process of ``reproduce`` does
    before anything else.

    The loop is the longest compilation of a run from an empty cache and everything after
    Figure 1 waits for it, so it starts at once; Figure 1's hysteresis path and the
    functions around the loop compile meanwhile in the worker (:func:`_warm_up`), which
    then loads this loop from the cache.  With the cache filled it costs a load (some
    milliseconds).  Best effort, as :func:`_warm_up`: an error shows again, reported,
    where the experiment runs.
    """
    import numpy as np

    from .._jit import compile_once
    from ..sim import loop
    from ..sim.build import compile_run

    try:
        scn = load_scenario(f"paper-{experiment}")
        run = compile_run(scn, scn.controllers[0])
        compile_once(run.kernel, (*run.kernel_args(), np.zeros(run.n_steps),
                                  np.zeros((0, loop.NREC)), np.zeros(loop.NEFF)))
    except Exception:   # noqa: BLE001 (see the docstring)
        pass


def stop_workers(pool, out: Path, grace_s: float = 2.0) -> None:
    """End the worker processes now (after an error or an interrupt) and remove the
    temporary files they were writing.

    ``shutdown(cancel_futures=True)`` alone lets a running part finish, which takes
    minutes; the workers are terminated (SIGTERM), then killed if still there after
    ``grace_s``.
    """
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.terminate()   # a process already gone is not signalled
    # the pool's own thread may reap a worker at the same time as this one (it joins the
    # workers of a broken pool), and a join that loses that race returns early with the
    # exit code not yet set: wait on the exit code itself, not on join's return
    deadline = time.monotonic() + grace_s
    for p in procs:
        while p.exitcode is None and time.monotonic() < deadline:
            p.join(min(0.05, max(0.0, deadline - time.monotonic())))
    for p in procs:
        if p.exitcode is None:
            p.kill()
            p.join(1.0)
    remove_tmp_files(out, [p.pid for p in procs if p.pid is not None])


def start_parts(parts: tuple[str, ...], experiments: tuple[str, ...], out: Path, quiet: bool,
                jobs: int) -> tuple[Any, Parts]:
    """Start report parts (``"module:function"``, see :func:`run_part`) in worker
    processes; returns the pool (None for none) and the :class:`Parts`.

    The parts are independent of the paper's experiments and of each other, so with
    ``jobs > 1`` the last ``jobs − 1`` of them run in workers while this process runs the
    experiments and then the remaining parts, which are also offered to the workers
    (the last first) for when one is done before this process gets to them.  On Linux the workers are forked, before
    this process has run anything: they start at once with the modules already imported
    (a spawned worker spends a second importing NumPy, SciPy, numba and matplotlib again)
    and no thread of this process holds anything a fork could leave in a bad state
    (batches use threads only while they run, BLAS is kept to one thread, the command
    line's signal watcher only waits on a pipe, which the worker gives up).  Elsewhere
    they are spawned.
    """
    n = min(jobs - 1, len(parts))
    if n <= 0:
        return None, Parts()
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    # perf_counter is system-wide on Linux, so worker progress shares this process's clock
    t0 = time.perf_counter()
    first = len(parts) - n
    # the workers are started by the submits; an ignored SIGINT is inherited and kept by
    # Python, so a Ctrl-C while a worker is still importing cannot give it a traceback
    ctx = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    claims = ctx.Array("b", len(parts))     # zeros: no part claimed yet
    with _sigint_ignored():
        pool = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_init,
                                   initargs=(os.getpid(), out, claims))
        pool.submit(_warm_up, experiments)
        futures = {i: pool.submit(run_part, parts[i], out, quiet, t0)
                   for i in range(first, len(parts))}
        offered = {i: pool.submit(_run_unclaimed, i, parts[i], out, quiet, t0)
                   for i in reversed(range(first))}
    # OpenBLAS shuts its threads down for a fork and starts them again afterwards with
    # its default count: keep it to one thread here too
    single_blas_thread()
    return pool, Parts(futures, offered, claims)


@contextlib.contextmanager
def _sigint_ignored():
    """Ignore SIGINT inside the block (main thread only; elsewhere nothing changes)."""
    old = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or old is None:
        yield
        return
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


__all__ = ["Parts", "Progress", "first_loop", "run_part", "start_parts", "stop_workers"]
