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
   threads (ctypes releases the GIL), each running its share of the sets in one call.
   The numba batch also computes every index of each run (ITAE, rise, settling,
   overshoots) and its status; their cost per run is printed, and the time it takes to
   prepare the sets.  "cores busy" is this process's CPU time over the wall time: below
   the thread count, something else had the cores.

The default takes about half a minute; ``--quick`` a few seconds.

    python benchmarks/bench_c_yardstick.py [--quick] [--rounds 20] [--batch 1000]
"""

from __future__ import annotations

import argparse
import ctypes
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

import tdeadrc
from tdeadrc.sim import loop
from tdeadrc.sim.build import CompiledRun, compile_run
from tdeadrc.studies.runner import only_controllers

HERE = Path(__file__).resolve().parent
C_SOURCE = HERE / "c_yardstick" / "loop44.c"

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
    """Compile ``loop44.c`` with ``flags`` into a shared library in ``outdir``.

    Raises
    ------
    RuntimeError
        No C compiler, or the compilation failed (its diagnostics in the message).
    """
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set CC or put cc on the PATH)")
    out = Path(outdir) / f"{name}.so"
    cmd = [cc, *flags, "-shared", "-fPIC", str(C_SOURCE), "-o", str(out), "-lm"]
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
        nf, ni = ctypes.c_int64(), ctypes.c_int64()
        self.lib.loop44_layout(ctypes.byref(nf), ctypes.byref(ni))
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
        done = self.lib.loop44_run(*self._arrays(run), y, eff)
        if done < 0:
            raise ValueError(f"loop44.c does not transcribe this configuration (code {done}); "
                             f"it covers {SCENARIO} / {CONTROLLER} and its hysteresis method")
        return int(done), y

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

    def many(self, run: CompiledRun, etas: np.ndarray, threads: int = 1
             ) -> tuple[np.ndarray, np.ndarray]:
        """Runs differing only in ``η``, split over ``threads`` Python threads.

        Returns ``(done, y_last)`` per set (the step count and the last output sample);
        the sets' control-effort indices are left in ``self.eff`` (``(B, loop.NEFF)``).
        """
        etas = np.ascontiguousarray(etas, dtype=np.float64)
        B = etas.shape[0]
        done = np.zeros(B, dtype=np.int64)
        y_last = np.zeros(B)
        self.eff = eff = np.zeros((B, loop.NEFF))
        base = [(_ptr(v) if isinstance(v, np.ndarray) else ctypes.c_int64(v))
                for v in self._arrays(run)]
        bounds = np.linspace(0, B, threads + 1).astype(int)
        scratch = [np.zeros(run.n_steps) for _ in range(threads)]

        def work(t: int) -> None:
            lo, hi = bounds[t], bounds[t + 1]
            self.lib.loop44_many(ctypes.c_int64(hi - lo), _ptr(etas[lo:hi]), *base,
                                 _ptr(scratch[t]), _ptr(done[lo:hi]), _ptr(y_last[lo:hi]),
                                 _ptr(eff[lo:hi]))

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


def best_interleaved(calls: dict[str, object], rounds: int, inner: int
                     ) -> dict[str, tuple[float, float]]:
    """Best ``(wall, cpu)`` time of each callable over ``rounds`` rounds of ``inner`` calls.

    The contestants take turns round by round, so a burst of load from another process
    on a shared machine hits all of them alike instead of spoiling one contestant's
    whole series.  ``cpu / wall`` tells how many cores a call really kept busy.
    """
    best = {k: (float("inf"), 0.0) for k in calls}
    for _ in range(rounds):
        for k, fn in calls.items():
            best[k] = min(best[k], _best(fn, inner))
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="a few seconds: fewer rounds, a 100-set batch")
    ap.add_argument("--rounds", type=int, default=None,
                    help="interleaved timing rounds of the single run (5 calls each)")
    ap.add_argument("--batch", type=int, default=None, help="sets in the batch comparison")
    ap.add_argument("--batch-rounds", type=int, default=None,
                    help="interleaved timing rounds of the batch (1 call each)")
    ap.add_argument("--threads", type=int, default=None,
                    help="threads for both batches (default: numba's thread count)")
    args = ap.parse_args(argv)
    import numba

    from tdeadrc.sim.batch import prepare, run_prepared, simulate_batch
    from tdeadrc.scenario.fields import resolve_field
    from tdeadrc.sim.metrics import BASE_METRICS, metric_vector
    from tdeadrc.sim.status import classify_run

    rounds = args.rounds or (3 if args.quick else 20)
    B = args.batch or (100 if args.quick else 1000)
    brounds = args.batch_rounds or (1 if args.quick else 3)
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
        bcalls.update({f"C {name}": (lambda lib=libs[name]: lib.many(run, etas, threads))
                       for name in ("O2", "O3-native")})
        bb = best_interleaved(bcalls, brounds, 1)
        bbest = {k: v[0] for k, v in bb.items()}
        notes = {"numba simulate_batch": "preparation + loops + metrics",
                 "numba kernel only": "loops + metrics, sets prepared"}
        for k, (t, cpu) in bb.items():
            print(f"  {k:22s} {t:7.3f} s  {B / t:7.1f} runs/s  cores busy {cpu / t:4.2f}   "
                  + (notes[k] if k in notes else
                     f"C faster by {bbest['numba simulate_batch'] / t:.2f}x (simulate_batch),"
                     f" {bbest['numba kernel only'] / t:.2f}x (kernel)"))
        print("  throughput numba/C O2: " + ", ".join(
            f"{k} {bbest['C O2'] / bbest[k]:.2f}" for k in bbest if k.startswith("numba")))
        # what the numba batch does on top of the loop: the indices of every run
        out = np.empty(len(BASE_METRICS) + run.windows.shape[0])
        windows = np.ascontiguousarray(run.windows, dtype=float)
        metric_vector(y_nb, run.ref, run.dt, run.metric_settings, windows, out)
        t_met, _ = _best(lambda: metric_vector(y_nb, run.ref, run.dt, run.metric_settings,
                                               windows, out), 50)
        t_st, _ = _best(lambda: classify_run(y_nb, N, N, run.dt, run.status_settings), 50)
        field = [resolve_field(scn, ctrl, "eta")]
        t_prep, _ = _best(lambda: prepare(scn, ctrl, field, etas.reshape(-1, 1)), 3)
        print(f"  (ideal: {threads} x one single run = {threads / t_nb:.1f} runs/s numba, "
              f"{threads / best['C O2']:.1f} runs/s C O2)")
        # what the numba batch does that the C batch does not, so that the gap reads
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
