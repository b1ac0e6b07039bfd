"""Speed of one closed-loop run: compiled kernel against the same loop in pure Python.

Case: TDE-PESO-ADRC in the conditions of Section 4.4 (hysteresis, perturbation at 20 s,
Eq. 26 disturbance), 40 s at dt = 1 ms (40,001 steps).  Prints the median time per run
after warm-up and per step, and the time of one pure-Python run of the same code
(numba disabled in a child process).

    python benchmarks/bench_loop.py [--repeat 200]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

import tdeadrc
from tdeadrc.sim.build import compile_run
from tdeadrc.sim.timeresp import execute

CASES = [("paper-4.4", "TDE-PESO-ADRC"), ("paper-4.4", "ADRC-DI"), ("paper-4.1", "ADRC-DI")]


def time_compiled(scenario: str, controller: str, repeat: int) -> tuple[float, int]:
    scn = tdeadrc.load_scenario(scenario)
    run = compile_run(scn, scn.controller(controller))
    execute(run, record=False)  # warm-up (compilation or cache load)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        execute(run, record=False)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), run.n_steps


def time_pure_python(scenario: str, controller: str) -> float:
    code = ("import time, tdeadrc\n"
            "from tdeadrc.sim.build import compile_run\n"
            "from tdeadrc.sim.timeresp import execute\n"
            f"scn = tdeadrc.load_scenario({scenario!r})\n"
            f"run = compile_run(scn, scn.controller({controller!r}))\n"
            "t0 = time.perf_counter(); execute(run, record=False)\n"
            "print(time.perf_counter() - t0)\n")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--no-python", action="store_true", help="skip the pure-Python run")
    args = ap.parse_args()
    for scenario, controller in CASES:
        med, n = time_compiled(scenario, controller, args.repeat)
        print(f"{scenario} {controller:14s} compiled: {med * 1e3:7.3f} ms/run "
              f"({med / n * 1e9:5.1f} ns/step, {n} steps, median of {args.repeat})")
    if not args.no_python:
        scenario, controller = CASES[0]
        py = time_pure_python(scenario, controller)
        med, _ = time_compiled(scenario, controller, 20)
        print(f"{scenario} {controller:14s} pure Python: {py:7.3f} s/run "
              f"({py / med:,.0f}x the compiled loop)")


if __name__ == "__main__":
    main()
