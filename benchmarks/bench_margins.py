"""Cost of the default margin analysis: linear model choice, simulated confirmation.

Usage: ``python benchmarks/bench_margins.py [--repeat N] [--tuner-only]``.

First, the margins the tuner computes on every change (the first step of
:func:`tdeadrc.analysis.stability.analysis_stages`: the model choice and the chosen model's
margins, for paper-4.4 TDE-PESO-ADRC and plant-pendulum LADRC), as processor time of the
process (OpenBLAS limited to one thread, as the tuner's server runs it), median and best of
``--repeat`` (at least 15), with the fast margins (the default) and with the dense
reference (``LinearLoop.margins(fast=False)``) in the same run, alternating, and the
frequency points each evaluates; then each model's ``LinearLoop.margins`` alone.  The
numbers depend on the load of the machine, which is printed (1-minute load average).

Then, for each case, the scenario's loop is simulated once first (so the compiled loop is loaded
or compiled before the clock starts, as it is after ``run`` or inside ``compare``); then
reported, best of ``--repeat``:

* ``analyse(scn, name)`` with default arguments (model chosen, simulated confirmation
  where the loop holds a nonlinearity), and its part spent in the simulated searches;
* ``analyse(scn, name, confirm=False)`` (the interactive setting: linear figures only);
* ``compare`` of every controller of the shipped pendulum and friction motor (each
  controller simulated and analysed by default).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import statistics
import time

import tdeadrc
from tdeadrc.analysis.stability import analyse
from tdeadrc.studies.compare import compare

CASES = (("paper-4.4", "TDE-PESO-ADRC"), ("plant-pendulum", "TDE-ADRC"),
         ("plant-pendulum", "LADRC"), ("plant-dc-motor", "TDE-ADRC"))


def _best(fn, repeat: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


TUNER_CASES = (("paper-4.4", "TDE-PESO-ADRC"), ("plant-pendulum", "LADRC"))


@contextlib.contextmanager
def _dense():
    """``LinearLoop.margins`` with ``fast=False`` wherever it is called (the reference)."""
    from tdeadrc.analysis.freqresp import LinearLoop

    fast = LinearLoop.margins
    LinearLoop.margins = lambda self, *a, **k: fast(self, *a, **{**k, "fast": False})
    try:
        yield
    finally:
        LinearLoop.margins = fast


def _cpu_ms(fn, repeat: int, dense: bool) -> list[float]:
    out = []
    for _ in range(repeat):
        with _dense() if dense else contextlib.nullcontext():
            c0 = time.process_time()
            fn()
            out.append(1e3 * (time.process_time() - c0))
    return out


def tuner_margins(repeat: int) -> None:
    """The tuner's first analysis step and each model's margins, fast against dense."""
    from tdeadrc.analysis.freqresp import LinearLoop
    from tdeadrc.analysis.stability import analysis_stages
    from tdeadrc.sim.executor import single_blas_thread

    single_blas_thread()    # as the tuner's server and every CLI command run
    repeat = max(repeat, 15)
    print(f"tuner margins (processor ms, median / best of {repeat}; load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")
    print(f"{'case':<34} {'fast':>15} {'dense':>15}  {'speed-up':>8}")
    for sname, ctrl in TUNER_CASES:
        scn = tdeadrc.load_scenario(sname)
        first = lambda: next(analysis_stages(scn, ctrl))  # noqa: E731
        first()
        fast, dense = [], []
        for _ in range(repeat):     # alternating, so that both see the same load
            fast += _cpu_ms(first, 1, False)
            dense += _cpu_ms(first, 1, True)
        a = first()
        mf, md = statistics.median(fast), statistics.median(dense)
        p95 = sorted(fast)[min(len(fast) - 1, int(math.ceil(0.95 * len(fast))) - 1)]
        print(f"{sname + ' / ' + ctrl + ' step 1':<34} {mf:>7.1f} / {min(fast):>5.1f} "
              f"{md:>7.1f} / {min(dense):>5.1f}  {md / mf:>7.1f}x  ({a.mode} model; fast "
              f"95th percentile {p95:.1f})")
        for mode in ("continuous", "discrete"):
            ll = LinearLoop(scn, ctrl, mode)
            counted = []
            loop = ll.loop
            ll.loop = lambda w, at="input": (counted.append(len(w)), loop(w, at))[1]
            n = []
            for fast_ in (True, False):
                counted.clear()
                ll.margins(fast=fast_)
                n.append(sum(counted))
            ll.loop = loop
            tf = [_cpu_ms(lambda: ll.margins(fast=True), 1, False)[0] for _ in range(repeat)]
            td = [_cpu_ms(lambda: ll.margins(fast=False), 1, False)[0]
                  for _ in range(max(repeat // 3, 5))]
            print(f"  margins, {mode + ' model':<24} {statistics.median(tf):>7.1f} / "
                  f"{min(tf):>5.1f} {statistics.median(td):>7.1f} / {min(td):>5.1f}  "
                  f"{statistics.median(td) / statistics.median(tf):>7.1f}x  "
                  f"(L evaluated at {n[0]} / {n[1]} frequencies)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--tuner-only", action="store_true",
                    help="only the tuner's margins (no simulation, no compile)")
    args = ap.parse_args()
    import warnings

    warnings.simplefilter("ignore")
    tuner_margins(args.repeat)
    if args.tuner_only:
        return
    print(f"{'case':<34} {'default [s]':>11} {'of which sim [s]':>17} "
          f"{'confirm=False [s]':>18}  model / delay source")
    for sname, ctrl in CASES:
        scn = tdeadrc.load_scenario(sname)
        tdeadrc.simulate(scn, ctrl)        # compile or load the loop first
        t_def, a = _best(lambda: analyse(scn, ctrl), args.repeat)
        t_lin, _ = _best(lambda: analyse(scn, ctrl, confirm=False), args.repeat)
        sim = a.simulated.seconds if a.simulated is not None else 0.0
        print(f"{sname + ' / ' + ctrl:<34} {t_def:>11.2f} {sim:>17.2f} {t_lin:>18.2f}  "
              f"{a.mode} / {a.headline['delay_source']}")
    for sname in ("plant-pendulum", "plant-dc-motor"):
        scn = tdeadrc.load_scenario(sname)
        tdeadrc.simulate_all(scn)
        t, _ = _best(lambda: compare(scn), args.repeat)
        print(f"compare {sname} ({len(scn.controllers)} controllers): {t:.2f} s")


if __name__ == "__main__":
    main()
