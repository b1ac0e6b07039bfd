"""Throughput of the batch kernel and its parallel efficiency.

Case: ADRC-DI in the conditions of Section 4.1 (nominal plant, 20 s at dt = 1 ms, 20,001
steps), each set a slightly different ``c`` (the fast path; preparation included).
Prints, for batch sizes 1, 10, 100 and 1000, the best of several repetitions in runs per
second on all cores; then the 1000-set batch on one thread and on all threads, and the
parallel efficiency ``T1 / (n · Tn)``; and, for comparison, one run through the
single-run path.

    python benchmarks/bench_batch.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np

import tdeadrc
from tdeadrc.sim.batch import simulate_batch
from tdeadrc.sim.build import compile_run
from tdeadrc.sim.timeresp import execute


def _best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    scn = tdeadrc.load_scenario("paper-4.1")
    ctrl = "ADRC-DI"
    rng = np.random.default_rng(0)
    cores = numba.config.NUMBA_NUM_THREADS
    print(f"ADRC-DI, paper-4.1, 20 s runs (20,001 steps); {cores} threads")
    simulate_batch(scn, {"c": [0.7645]}, controller=ctrl)           # compile / load cache

    run = compile_run(scn, scn.controller(ctrl))
    t1 = _best(lambda: execute(run, record=False), 20)
    print(f"single-run path: {t1 * 1e3:.3f} ms per run ({t1 / run.n_steps * 1e9:.1f} ns/step), "
          f"{1 / t1:.0f} runs/s on one core")

    print(f"{'batch':>6} {'runs/s':>10} {'ms/batch':>10}")
    for B in (1, 10, 100, 1000):
        params = {"c": 0.7645 + 0.01 * rng.random(B)}
        t = _best(lambda: simulate_batch(scn, params, controller=ctrl), args.repeat)
        print(f"{B:6d} {B / t:10.0f} {t * 1e3:10.2f}")

    params = {"c": 0.7645 + 0.01 * rng.random(1000)}
    tn = {}
    for n in sorted({1, cores}):
        tn[n] = _best(lambda: simulate_batch(scn, params, controller=ctrl, threads=n),
                      args.repeat)
        print(f"1000 sets on {n} thread(s): {tn[n]:.3f} s ({1000 / tn[n]:.0f} runs/s)")
    if cores > 1:
        eff = tn[1] / (cores * tn[cores])
        print(f"parallel efficiency 1 -> {cores} threads: {eff * 100:.1f} %")


if __name__ == "__main__":
    main()
