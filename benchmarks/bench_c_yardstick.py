"""C yardstick: the numba closed loop against a hand-written C99 loop of the same run.

Case: TDE-PESO-ADRC in the conditions of Section 4.4 (scenario ``paper-4.4``: series Duhem
hysteresis, perturbation and output-delay change at 20 s, Eq. 26 disturbance), 40 s at
dt = 1 ms (40,001 steps).  ``c_yardstick/loop44.c`` transcribes the kernel
:func:`tdeadrc.sim.loop.run_loop` for that configuration with the same floating-point
operations in the same order; it reads the very arrays :func:`tdeadrc.sim.build.compile_run`
builds (through ctypes), so no number is transcribed.

The script

1. builds the C loop as a shared library (in a temporary directory) in three variants:
   ``O2`` (``-O2 -std=c99 -ffp-contract=off``), ``O3-native`` (``-O3 -march=native``,
   contraction still off) and ``O3-native-fma`` (``-ffp-contract=fast``: the compiler may
   fuse multiplies and adds into FMAs, which rounds once instead of twice);
2. checks each variant's output ``y`` and control-effort indices (which the kernel
   accumulates at every step, and so does the C loop) against the kernel's and prints ``max |Δy|``
   (the contraction-free variants must be bit-identical, also with the Euler hysteresis
   update: the script exits with status 1 otherwise);
3. times one run of the kernel and of each C variant (same process, compilation or cache
   load excluded, outputs preallocated, the contestants taking turns so that load from
   other processes hits them alike) and prints ns/step and the ratio numba/C, and the
   fixed cost of one call (a one-step run); numba contestants: the loop ``compile_run``
   picks for this controller alone (a scenario holding only it, as ``tdeadrc run paper-4.4
   --controller TDE-PESO-ADRC`` makes: every structural flag and the state counts fixed at
   compile time, :func:`tdeadrc.sim.build.specialisation`), the loop it picks when the
   scenario holds the four ADRC structures of Section 4.4 (shared by them, specialised for
   the controller family and the state counts), and the general loop (flags and state
   counts read at run time);
4. times a batch of runs differing only in ``tde.eta``: numba's
   :func:`tdeadrc.simulate_batch` (``keep="none"``, one thread per core) and its kernel alone
   (:func:`tdeadrc.sim.batch.run_prepared` on prepared sets) against C on as many Python
   threads (ctypes releases the GIL).  The numba batch also computes every index of each
   run (ITAE, rise, settling, overshoots) and its status, so C runs the batch twice over:
   its loop alone, and its loop with the same indices and status (``c_yardstick/indices.c``,
   bit-identical to the package's, checked on every set), each with the sets split in
   fixed halves (as two processes would) and with each thread taking the next set (as the
   numba batch does); every ratio is taken against the faster of the two schedules.  The
   cost per run of the package's indices and status is printed, and the time it takes to
   prepare the sets.  "cores busy" is this process's CPU time over the wall time: below
   the thread count, something else had the cores;
5. times the same sets again in slices (100 sets by default), the contestants taking turns
   slice by slice, and prints the median and middle half of the paired ratios and the
   ratio of the summed times.  On a shared machine the load changes within one 2 s batch;
   a pair of slices a fraction of a second apart meets the same load, so these figures
   scatter far less from one process to the next than a best batch of each does.

The default takes about two minutes; ``--quick`` a few seconds.

    python benchmarks/bench_c_yardstick.py [--quick] [--rounds 20] [--batch 1000]
        [--batch-rounds 3] [--slice 100] [--passes 4]
"""

from __future__ import annotations

import argparse
import ctypes
import dataclasses
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import tdeadrc
from tdeadrc.sim import loop
from tdeadrc.sim.build import CompiledRun, compile_run
from tdeadrc.sim.metrics import BASE_METRICS, NM
from tdeadrc.sim.status import NS, S_TRACK
from tdeadrc.sim.timeresp import check_outputs
from tdeadrc.studies.runner import only_controllers

HERE = Path(__file__).resolve().parent
C_SOURCE = HERE / "c_yardstick" / "loop44.c"
#: the indices and status of a run (what the numba batch computes after each loop)
C_INDICES = HERE / "c_yardstick" / "indices.c"

SCENARIO = "paper-4.4"
CONTROLLER = "TDE-PESO-ADRC"

#: compiler flags per variant (`-lm` is appended); ``exact`` says whether the variant must
#: reproduce the kernel bit for bit
VARIANTS: dict[str, tuple[list[str], bool]] = {
    "O2": (["-O2", "-std=c99", "-ffp-contract=off"], True),
    "O3-native": (["-O3", "-march=native", "-std=c99", "-ffp-contract=off"], True),
    "O3-native-fma": (["-O3", "-march=native", "-std=c99", "-ffp-contract=fast"], False),
}

_dbl = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
_i64 = np.ctypeslib.ndpointer(dtype=np.int64, flags="C_CONTIGUOUS")
_c64 = ctypes.c_int64

# loop44_run(fp, ip, S, n, m, seg_start, seg_Ad, seg_Bd, seg_Ed, seg_C, seg_nin, seg_nout,
#            P_Phi, P_Gu, P_Gi, P_c, P_g, ref, d_in, d_out, y_out, eff)
_RUN_ARGTYPES = [_dbl, _i64, _c64, _c64, _c64, _i64, _dbl, _dbl, _dbl, _dbl, _i64, _i64,
                 _dbl, _dbl, _dbl, _dbl, _dbl, _dbl, _dbl, _dbl, _dbl, _dbl]


def compiler() -> str | None:
    """The C compiler to use: ``$CC`` if set, else ``cc`` on the ``PATH`` (or ``None``)."""
    cc = os.environ.get("CC", "cc")
    return shutil.which(cc)


def build_library(flags: list[str], outdir: str | Path, name: str = "libloop44") -> Path:
    """Compile ``loop44.c`` and ``indices.c`` with ``flags`` into a shared library in
    ``outdir``.

    Raises
    ------
    RuntimeError
        No C compiler, or the compilation failed (its diagnostics in the message).
    """
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set CC or put cc on the PATH)")
    out = Path(outdir) / f"{name}.so"
    cmd = [cc, *flags, "-shared", "-fPIC", str(C_SOURCE), str(C_INDICES), "-o", str(out),
           "-lm"]
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    return out


def _ptr(a: np.ndarray) -> ctypes.c_void_p:
    return ctypes.c_void_p(a.ctypes.data)


class CLoop:
    """ctypes front end of one build of ``loop44.c``.

    Parameters
    ----------
    path : path-like
        The shared library from :func:`build_library`.
    """

    def __init__(self, path: str | Path) -> None:
        self.lib = ctypes.CDLL(str(path))
        self.lib.loop44_run.restype = ctypes.c_int64
        self.lib.loop44_run.argtypes = _RUN_ARGTYPES
        self.lib.loop44_many.restype = None
        self.lib.loop44_many.argtypes = None          # raw pointers, see many()
        self.lib.indices44_metrics.restype = None
        self.lib.indices44_metrics.argtypes = [_dbl, _c64, _dbl, ctypes.c_double, _dbl, _dbl,
                                               _c64, _dbl]
        self.lib.indices44_status.restype = ctypes.c_int64
        self.lib.indices44_status.argtypes = [_dbl, _c64, _c64, ctypes.c_double, _dbl, _i64]
        self.lib.indices44_layout.restype = ctypes.c_int64
        if self.lib.indices44_layout() != (len(BASE_METRICS) * 100 + NM) * 100 + NS:
            raise RuntimeError("indices.c and tdeadrc.sim.metrics / status have different "
                               "settings layouts")
        nf, ni = ctypes.c_int64(), ctypes.c_int64()
        self.lib.loop44_layout.restype = ctypes.c_int64
        neff = self.lib.loop44_layout(ctypes.byref(nf), ctypes.byref(ni))
        if neff != loop.NEFF:
            raise RuntimeError(f"loop44.c writes {neff} effort indices; the kernel writes "
                               f"{loop.NEFF} (tdeadrc.sim.loop.EFFORT_METRICS)")
        if (nf.value, ni.value) != (loop.NF, loop.NI):
            raise RuntimeError(f"loop44.c has NF={nf.value}, NI={ni.value}; the kernel has "
                               f"NF={loop.NF}, NI={loop.NI}: the parameter layouts differ")

    @staticmethod
    def _arrays(run: CompiledRun) -> tuple:
        a = run.kernel_args()
        S, n = a[3].shape[0], a[3].shape[1]
        m = a[9].shape[0]
        for arr in a:
            if not arr.flags.c_contiguous:
                raise ValueError("kernel arguments must be C-contiguous")
        return a[:2] + (S, n, m) + a[2:-2]   # seg_P, x0: nonlinear plants only

    def run(self, run: CompiledRun, y: np.ndarray | None = None,
            eff: np.ndarray | None = None) -> tuple[int, np.ndarray]:
        """One run; returns ``(steps completed, y)`` like :func:`tdeadrc.sim.timeresp.execute`.

        ``eff`` (``loop.NEFF`` floats), if given, receives the control-effort indices.
        """
        if y is None:
            y = np.zeros(run.n_steps)
        if y.shape[0] < run.n_steps:
            raise ValueError(f"y has {y.shape[0]} samples; the run needs {run.n_steps}")
        if eff is None:
            eff = np.zeros(loop.NEFF)
        # the C loop writes NEFF effort indices through a pointer, unchecked
        check_outputs(run.n_steps, y, np.zeros((0, loop.NREC)), eff)
        done = self.lib.loop44_run(*self._arrays(run), y, eff)
        if done < 0:
            raise ValueError(f"loop44.c does not transcribe this configuration (code {done}); "
                             f"it covers {SCENARIO} / {CONTROLLER} and its hysteresis method")
        return int(done), y

    def indices(self, y: np.ndarray, ref: np.ndarray, dt: float, settings: np.ndarray,
                windows: np.ndarray) -> np.ndarray:
        """The indices of one output ``y`` (as :func:`tdeadrc.sim.metrics.metric_vector`,
        without the control-effort entries the loop writes)."""
        windows = np.ascontiguousarray(windows, dtype=np.float64).reshape(-1, 3)
        out = np.full(len(BASE_METRICS) + windows.shape[0], -1.0)
        self.lib.indices44_metrics(np.ascontiguousarray(y, dtype=np.float64), y.shape[0],
                                   np.ascontiguousarray(ref, dtype=np.float64), dt,
                                   np.ascontiguousarray(settings, dtype=np.float64),
                                   windows, windows.shape[0], out)
        return out

    def classify(self, y: np.ndarray, n_done: int, n_total: int, dt: float,
                 settings: np.ndarray) -> tuple[int, int]:
        """``(code, k_div)`` of one output, as :func:`tdeadrc.sim.status.classify_run`."""
        st = np.full(2, -7, dtype=np.int64)
        rc = self.lib.indices44_status(np.ascontiguousarray(y, dtype=np.float64), n_done,
                                       n_total, dt,
                                       np.ascontiguousarray(settings, dtype=np.float64), st)
        if rc < 0:
            raise ValueError("indices.c does not transcribe the tracking-error status")
        return int(st[0]), int(st[1])

    def raw_call(self, run: CompiledRun, y: np.ndarray):
        """A zero-argument callable doing one run with pre-converted pointers (for timing).

        The arrays must stay alive while the callable is used.
        """
        self._eff = np.zeros(loop.NEFF)
        args = [(_ptr(v) if isinstance(v, np.ndarray) else ctypes.c_int64(v))
                for v in self._arrays(run)] + [_ptr(y), _ptr(self._eff)]
        fn = ctypes.CFUNCTYPE(ctypes.c_int64, *([ctypes.c_void_p] * 2 + [ctypes.c_int64] * 3
                                               + [ctypes.c_void_p] * 17))(
            ctypes.cast(self.lib.loop44_run, ctypes.c_void_p).value)
        return lambda: fn(*args)

    def many(self, run: CompiledRun, etas: np.ndarray, threads: int = 1,
             schedule: str = "halves", indices: bool = False
             ) -> tuple[np.ndarray, np.ndarray]:
        """Runs differing only in ``η``, on ``threads`` Python threads.

        ``schedule="halves"`` gives each thread a fixed, contiguous share of the sets (what
        ``threads`` separate processes would do); ``"next"`` lets every thread take the
        next set as it finishes one (a shared atomic counter), as the numba batch does.
        Returns ``(done, y_last)`` per set (the step count and the last output sample);
        the sets' control-effort indices are left in ``self.eff`` (``(B, loop.NEFF)``).
        With ``indices`` every run also gets what the numba batch computes after its
        loop, in C: its indices in ``self.metrics`` (``(B, 6 + W)``, the order of
        :attr:`tdeadrc.BatchResult.metric_names` without the effort entries) and its
        ``[status code, step of divergence]`` in ``self.status`` (``(B, 2)``).
        """
        if schedule not in ("halves", "next"):
            raise ValueError(f"schedule = {schedule!r}: must be 'halves' or 'next'")
        if indices and run.status_settings[S_TRACK] != 0.0:
            raise ValueError("indices.c does not transcribe the tracking-error status")
        etas = np.ascontiguousarray(etas, dtype=np.float64)
        B = etas.shape[0]
        done = np.zeros(B, dtype=np.int64)
        y_last = np.zeros(B)
        self.eff = eff = np.zeros((B, loop.NEFF))
        base = [(_ptr(v) if isinstance(v, np.ndarray) else ctypes.c_int64(v))
                for v in self._arrays(run)]
        bounds = np.linspace(0, B, threads + 1).astype(int)
        scratch = [np.zeros(run.n_steps) for _ in range(threads)]
        counter = np.zeros(1, dtype=np.int64)
        windows = np.ascontiguousarray(run.windows, dtype=np.float64).reshape(-1, 3)
        nw = windows.shape[0]
        self.metrics = mets = np.full((B, len(BASE_METRICS) + nw), np.nan)
        self.status = stat = np.zeros((B, 2), dtype=np.int64)
        ms = np.ascontiguousarray(run.metric_settings, dtype=np.float64)
        ss = np.ascontiguousarray(run.status_settings, dtype=np.float64)
        settings = [_ptr(ms), _ptr(windows), ctypes.c_int64(nw), _ptr(ss)]

        def outputs(lo: int, hi: int) -> list:
            if not indices:
                return [None, None]
            return [_ptr(mets[lo:hi]), _ptr(stat[lo:hi])]

        def work(t: int) -> None:
            if schedule == "next":
                self.lib.loop44_many(ctypes.c_int64(B), _ptr(etas), _ptr(counter), *base,
                                     _ptr(scratch[t]), _ptr(done), _ptr(y_last), _ptr(eff),
                                     *settings, *outputs(0, B))
                return
            lo, hi = bounds[t], bounds[t + 1]
            self.lib.loop44_many(ctypes.c_int64(hi - lo), _ptr(etas[lo:hi]), None, *base,
                                 _ptr(scratch[t]), _ptr(done[lo:hi]), _ptr(y_last[lo:hi]),
                                 _ptr(eff[lo:hi]), *settings, *outputs(lo, hi))

        if threads == 1:
            work(0)
        else:
            pool = [threading.Thread(target=work, args=(t,)) for t in range(threads)]
            for th in pool:
                th.start()
            for th in pool:
                th.join()
        return done, y_last


def numba_run(run: CompiledRun, y: np.ndarray | None = None,
              eff: np.ndarray | None = None) -> tuple[int, np.ndarray]:
    """One run of the loop ``compile_run`` picked into a preallocated ``y`` (nothing recorded);
    ``eff``, if given, receives the control-effort indices."""
    if y is None:
        y = np.zeros(run.n_steps)
    rec = np.zeros((0, loop.NREC))
    eff = np.zeros(loop.NEFF) if eff is None else eff
    check_outputs(run.n_steps, y, rec, eff)     # the loop writes without bounds checks
    return int(run.kernel(*run.kernel_args(), y, rec, eff)), y


def load_run(overrides: list[str] | tuple[str, ...] = ()) -> CompiledRun:
    """The compiled Section 4.4 TDE-PESO-ADRC run (with optional scenario overrides)."""
    scn = tdeadrc.load_scenario(SCENARIO, overrides=list(overrides))
    return compile_run(scn, scn.controller(CONTROLLER))


def max_abs_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b))) if a.size else 0.0


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _best(fn, repeat: int) -> tuple[float, float]:
    """Best wall time of ``repeat`` calls and the CPU time of this process during it."""
    best = (float("inf"), 0.0)
    for _ in range(repeat):
        c0 = _cpu()
        t0 = time.perf_counter()
        fn()
        t = time.perf_counter() - t0
        if t < best[0]:
            best = (t, _cpu() - c0)
    return best


def interleaved(calls: dict[str, object], rounds: int, inner: int
                ) -> dict[str, list[tuple[float, float]]]:
    """Best ``(wall, cpu)`` time of each callable in each of ``rounds`` rounds of
    ``inner`` calls: ``{name: [round 0, round 1, ...]}``.

    The contestants take turns round by round, so a burst of load from another process
    on a shared machine hits all of them alike instead of spoiling one contestant's
    whole series; every other round runs them in reverse order, so that none always
    runs right after the same neighbour.  ``cpu / wall`` tells how many cores a call
    really kept busy.
    """
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in calls}
    for r in range(rounds):
        _take_turns(calls, r, inner, times)
    return times


def _take_turns(calls: dict[str, object], r: int, inner: int,
                times: dict[str, list[tuple[float, float]]]) -> None:
    # round r: each contestant once, in reverse order every other round
    for k in (list(calls) if r % 2 == 0 else list(calls)[::-1]):
        times[k].append(_best(calls[k], inner))


def best_interleaved(calls: dict[str, object], rounds: int, inner: int
                     ) -> dict[str, tuple[float, float]]:
    """Best ``(wall, cpu)`` time of each callable over :func:`interleaved` rounds."""
    return {k: min(v) for k, v in interleaved(calls, rounds, inner).items()}


def sliced(calls: dict[str, object], B: int, size: int, passes: int
           ) -> dict[str, list[tuple[float, float]]]:
    """:func:`interleaved` over slices: ``calls[k](sl)`` runs the sets ``sl`` of a batch of
    ``B``; ``passes`` passes over the batch in slices of ``size`` sets, each slice a round
    in which the contestants take turns (alternating order)."""
    slices = [slice(lo, min(lo + size, B)) for lo in range(0, B, size)]
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in calls}
    for r, sl in enumerate(slices * passes):
        _take_turns({k: (lambda fn=fn: fn(sl)) for k, fn in calls.items()}, r, 1, times)
    return times


def round_ratios(times: dict[str, list[tuple[float, float]]], num: str,
                 den: Sequence[str]) -> np.ndarray:
    """Throughput of ``num`` over the fastest of ``den``, round by round: the time of the
    fastest ``den`` contestant in round ``r`` over ``num``'s time in that round.

    Pairing within a round compares runs that met the same load; the spread over the
    rounds is the measurement's own.
    """
    return np.array([min(times[d][r][0] for d in den) / times[num][r][0]
                     for r in range(len(times[num]))])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="a few seconds: fewer rounds, a 100-set batch")
    ap.add_argument("--rounds", type=int, default=None,
                    help="interleaved timing rounds of the single run (5 calls each)")
    ap.add_argument("--batch", type=int, default=None, help="sets in the batch comparison")
    ap.add_argument("--batch-rounds", type=int, default=None,
                    help="interleaved timing rounds of the batch (1 call each)")
    ap.add_argument("--slice", type=int, default=None,
                    help="sets per slice in the paired-slice comparison")
    ap.add_argument("--passes", type=int, default=None,
                    help="passes over the batch in the paired-slice comparison")
    ap.add_argument("--threads", type=int, default=None,
                    help="threads for both batches (default: numba's thread count)")
    args = ap.parse_args(argv)
    import numba

    from tdeadrc.sim.batch import prepare, run_prepared, simulate_batch
    from tdeadrc.scenario.fields import resolve_field
    from tdeadrc.sim.metrics import metric_vector
    from tdeadrc.sim.status import classify_run

    rounds = args.rounds or (3 if args.quick else 20)
    B = args.batch or (100 if args.quick else 1000)
    brounds = args.batch_rounds or (1 if args.quick else 3)
    size = args.slice or (25 if args.quick else 100)
    passes = args.passes or (1 if args.quick else 4)
    threads = args.threads or numba.config.NUMBA_NUM_THREADS

    run = load_run()
    N = run.n_steps
    print(f"{SCENARIO} {CONTROLLER}: {N} steps of {run.dt} s; {threads} thread(s) for batches")

    t0 = time.perf_counter()
    eff_nb = np.zeros(loop.NEFF)
    done_nb, y_nb = numba_run(run, eff=eff_nb)          # compile or load the cache
    print(f"numba first call (compile / cache load): {time.perf_counter() - t0:.2f} s")
    assert done_nb == N, "the reference run diverged"

    failures = []
    with tempfile.TemporaryDirectory(prefix="tdeadrc-cyard-") as tmp:
        libs = {name: CLoop(build_library(flags, tmp, f"libloop44_{name}"))
                for name, (flags, _) in VARIANTS.items()}

        # -- accuracy --------------------------------------------------------------------
        print("\naccuracy against the numba kernel (y over the whole run)")
        for name, (flags, exact) in VARIANTS.items():
            eff_c = np.zeros(loop.NEFF)
            done_c, y_c = libs[name].run(run, eff=eff_c)
            d = max_abs_diff(y_c[:done_c], y_nb[:done_c])
            # the control-effort indices too: the C loop accumulates what the kernel does
            same = (done_c == done_nb and np.array_equal(y_c, y_nb)
                    and np.array_equal(eff_c, eff_nb))
            print(f"  {name:14s} max|dy| = {d:.3e}  {'bit-identical' if same else 'differs'}"
                  f"  ({' '.join(flags)})")
            if exact and not same:
                failures.append(f"{name}: not bit-identical (max|dy| = {d:.3e})")
        r_eu = load_run(["hysteresis.method=euler"])
        _, y_eu = numba_run(r_eu)
        _, y_euc = libs["O2"].run(r_eu)
        same = np.array_equal(y_eu, y_euc)
        print(f"  O2 with hysteresis.method=euler: max|dy| = {max_abs_diff(y_eu, y_euc):.3e}"
              f"  {'bit-identical' if same else 'differs'}")
        if not same:
            failures.append("O2 / euler hysteresis: not bit-identical")

        # -- one run ---------------------------------------------------------------------
        y = np.zeros(N)
        rec = np.zeros((0, loop.NREC))
        kargs = run.kernel_args()
        # the loop compile_run gives this controller alone (as `tdeadrc run --controller`
        # runs it: every structural flag fixed), the one it gives it beside the other three
        # (the family's shared loop), and the general loop; the same arrays for all three
        scn4 = tdeadrc.load_scenario(SCENARIO)
        alone = compile_run(only_controllers(scn4, [CONTROLLER]), scn4.controller(CONTROLLER))
        assert alone.level == "structure" and run.level == "family"
        assert np.array_equal(alone.fp, run.fp) and np.array_equal(alone.ip, run.ip)
        kernels = {"numba": alone.kernel,
                   "numba family": run.kernel,
                   "numba general": loop.general_loop(run.kernel)}
        for kern in kernels.values():
            kern(*kargs, y, rec, np.zeros(loop.NEFF))     # compile / load
            assert np.array_equal(y, y_nb)
        calls = {k: (lambda kern=kern: kern(*kargs, y, rec, np.zeros(loop.NEFF)))
                 for k, kern in kernels.items()}
        calls.update({f"C {name}": lib.raw_call(run, y) for name, lib in libs.items()})
        best = {k: v[0] for k, v in best_interleaved(calls, rounds, 5).items()}
        # fixed cost of a call (dispatch, argument unboxing, allocations): a one-step run
        ip1 = run.ip.copy()
        ip1[loop.I_N] = 1
        run1 = CompiledRun(**{**run.__dict__, "ip": ip1})
        kargs1 = run1.kernel_args()
        calls1 = {k: (lambda kern=kern: kern(*kargs1, y, rec, np.zeros(loop.NEFF)))
                  for k, kern in kernels.items()}
        calls1.update({f"C {name}": lib.raw_call(run1, y) for name, lib in libs.items()})
        best1 = {k: v[0] for k, v in best_interleaved(calls1, 3, 100).items()}
        print(f"\none {N}-step run, best of {rounds} interleaved rounds of 5 (same process)")
        t_nb = best["numba"]
        for k, t in best.items():
            ratio = (f"   numba/C = {t_nb / t:.2f}" if k.startswith("C ") else
                     f"   /C O2 = {t / best['C O2']:.2f}")
            print(f"  {k:16s} {t * 1e3:7.3f} ms/run  {t / N * 1e9:6.1f} ns/step"
                  f"   (per-call overhead {best1[k] * 1e6:5.1f} us){ratio}")

        # -- batch -----------------------------------------------------------------------
        scn = tdeadrc.load_scenario(SCENARIO)
        eta0 = float(run.fp[loop.F_ETA])
        etas = eta0 * (1.0 + 1e-6 * np.arange(B) / B)    # nearly equal, all distinct
        t0 = time.perf_counter()
        simulate_batch(scn, {"eta": etas[:2]}, controller=CONTROLLER, keep="none",
                       threads=threads)
        print(f"\nbatch of {B} runs (tde.eta varied), best of {brounds} interleaved "
              f"round(s), {threads} thread(s)")
        print(f"  numba batch first call (compile / cache load): "
              f"{time.perf_counter() - t0:.2f} s")
        ctrl = scn.controller(CONTROLLER)
        prep, _, _ = prepare(scn, ctrl, [resolve_field(scn, ctrl, "eta")], etas.reshape(-1, 1))
        # past loop.STRUCTURE_STEPS steps in all a batch runs the structure's own loop,
        # whatever else the scenario holds (so does the default batch of 1,000)
        which = {v: k for k, v in kernels.items()}.get(prep.kernel, "?")
        print(f"  numba batch loop: {which!r}")
        assert (prep.kernel is alone.kernel) == (B * N >= loop.STRUCTURE_STEPS)
        run_prepared(prep, "none", threads)    # compile / load its batch kernel
        bcalls = {
            "numba simulate_batch": lambda: simulate_batch(
                scn, {"eta": etas}, controller=CONTROLLER, keep="none", threads=threads),
            "numba kernel only": lambda: run_prepared(prep, "none", threads),
        }
        # C in fixed halves (two processes of half the batch each) and taking the next set
        # (the numba batch's schedule, the fairer of the two to C on a loaded machine),
        # each with the loop alone and with the loop, the indices and the status of every
        # run (indices.c: the job the numba batch does); ratios are taken against the
        # faster schedule of each
        c_sets = {"C O2 halves": ("halves", False), "C O2 next set": ("next", False),
                  "C O2 halves +indices": ("halves", True),
                  "C O2 next +indices": ("next", True)}
        bcalls.update({k: (lambda sch=sch, ind=ind: libs["O2"].many(run, etas, threads, sch,
                                                                    ind))
                       for k, (sch, ind) in c_sets.items()})
        bt = interleaved(bcalls, brounds, 1)
        bb = {k: min(v) for k, v in bt.items()}
        bbest = {k: v[0] for k, v in bb.items()}
        notes = {"numba simulate_batch": "preparation + loops + indices + status",
                 "numba kernel only": "loops + indices + status, sets prepared"}
        for k, (t, cpu) in bb.items():
            print(f"  {k:22s} {t:7.3f} s  {B / t:7.1f} runs/s  cores busy {cpu / t:4.2f}   "
                  + (notes[k] if k in notes else
                     f"C faster by {bbest['numba simulate_batch'] / t:.2f}x (simulate_batch),"
                     f" {bbest['numba kernel only'] / t:.2f}x (kernel)"))
        against = {"C's loop alone": ("C O2 halves", "C O2 next set"),
                   "C doing the same job (loop + indices + status)": (
                       "C O2 halves +indices", "C O2 next +indices")}
        for what, c_o2 in against.items():
            c_best = min(bbest[k] for k in c_o2)
            print(f"  throughput numba/C O2, against {what}:")
            print("    best round of each: " + ", ".join(
                f"{k} {c_best / bbest[k]:.3f}" for k in bbest if k.startswith("numba")))
            for k in ("numba simulate_batch", "numba kernel only"):
                r = round_ratios(bt, k, c_o2)
                print(f"    {k}, round by round: median {np.median(r):.3f}, "
                      f"range {r.min():.3f}-{r.max():.3f} over {r.size} round(s)")
        # what the numba batch does on top of the loop: the indices of every run
        out = np.empty(len(BASE_METRICS) + run.windows.shape[0])
        windows = np.ascontiguousarray(run.windows, dtype=float)
        metric_vector(y_nb, run.ref, run.dt, run.metric_settings, windows, out)
        t_met, _ = _best(lambda: metric_vector(y_nb, run.ref, run.dt, run.metric_settings,
                                               windows, out), 50)
        t_st, _ = _best(lambda: classify_run(y_nb, N, N, run.dt, run.status_settings), 50)
        field = [resolve_field(scn, ctrl, "eta")]
        t_prep, _ = _best(lambda: prepare(scn, ctrl, field, etas.reshape(-1, 1)), 3)
        # the same sets in slices, taking turns slice by slice (see the module docstring)
        subs = {}
        for lo in range(0, B, size):
            sl = slice(lo, min(lo + size, B))
            subs[lo] = dataclasses.replace(prep, fp=prep.fp[sl], ip=prep.ip[sl],
                                           msets=prep.msets[sl], ssets=prep.ssets[sl],
                                           idx=prep.idx[sl])
        scalls = {"numba kernel only": lambda sl: run_prepared(subs[sl.start], "none", threads),
                  "C loop": lambda sl: libs["O2"].many(run, etas[sl], threads, "next"),
                  "C loop +indices": lambda sl: libs["O2"].many(run, etas[sl], threads, "next",
                                                                True)}
        st = sliced(scalls, B, size, passes)
        print(f"  paired slices: the {B} sets in slices of {size}, {passes} pass(es), "
              f"{len(st['C loop'])} rounds (C taking the next set)")
        for c, what in (("C loop", "C O2 loop alone"),
                        ("C loop +indices", "C O2 doing the same job (+indices, status)")):
            r = round_ratios(st, "numba kernel only", (c,))
            total = sum(w for w, _ in st[c]) / sum(w for w, _ in st["numba kernel only"])
            print(f"    numba kernel only / {what}: median {np.median(r):.3f} (middle half "
                  f"{np.percentile(r, 25):.3f}-{np.percentile(r, 75):.3f}), "
                  f"summed times {total:.3f}")
        print(f"  (ideal: {threads} x one single run = {threads / t_nb:.1f} runs/s numba, "
              f"{threads / best['C O2']:.1f} runs/s C O2)")
        # what the numba batch does on top of its loops (as the C batch with +indices does)
        print(f"  numba batch work beyond the loop: indices {t_met * 1e3:.3f} ms/run "
              f"({t_met / t_nb * 100:.1f} % of a run), status {t_st * 1e3:.3f} ms/run "
              f"({t_st / t_nb * 100:.1f} %), preparing the {B} sets {t_prep * 1e3:.1f} ms "
              f"on one thread ({t_prep / bbest['numba simulate_batch'] * 100:.1f} % of "
              f"simulate_batch)")
        res = simulate_batch(scn, {"eta": etas}, controller=CONTROLLER, keep="none",
                             threads=threads)
        if "diverged" in res.status_names():
            failures.append("numba batch: a set diverged")
        # the batch runs are the same runs: check a few against single kernel runs
        done_b, y_last = libs["O2"].many(run, etas, threads)
        done_n, y_last_n = libs["O2"].many(run, etas, threads, "next", indices=True)
        if not (np.array_equal(done_b, done_n) and np.array_equal(y_last, y_last_n)):
            failures.append("C batch: the two schedules give different runs")
        # the C batch's indices and status are the numba batch's, bit for bit
        nb_met = res.metrics[:, :libs["O2"].metrics.shape[1]]
        if not (np.array_equal(libs["O2"].metrics, nb_met, equal_nan=True)
                and np.array_equal(libs["O2"].status[:, 0], res.status)):
            failures.append("C batch indices or status differ from the numba batch's")
        else:
            print("  C batch indices and status: bit-identical to the numba batch's "
                  f"({B} sets)")
        for i in sorted({0, B // 2, B - 1}):
            fp = run.fp.copy()
            fp[loop.F_ETA] = etas[i]
            d, yi = numba_run(CompiledRun(**{**run.__dict__, "fp": fp}))
            if done_b[i] != d or y_last[i] != yi[d - 1]:
                failures.append(f"C batch set {i} differs from the kernel")

    if failures:
        print("\nFAILED: " + "; ".join(failures))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
