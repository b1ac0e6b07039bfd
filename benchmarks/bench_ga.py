"""The paper's GA step in full: MATLAB-default GA on the six ADRC gains (Section 4.1).

ADRC-DI on the nominal plant, ITAE over 20 s, population 200, elite 10, crossover fraction
0.8, at most 600 generations or until the stall stop (50 generations, tolerance 1e-6):
up to 120,000 runs of 20 s.  Prints the wall time, the number of runs, the best ITAE and
the ITAE of the paper's own gains in this simulator.

    python benchmarks/bench_ga.py [--seed 0] [--method ga|de] [--dask tcp://host:port]
"""

from __future__ import annotations

import argparse
import time

import tdeadrc
from tdeadrc.studies.tune import tune

BOUNDS = {"c": (0.1, 3.0), "h1": (0.1, 3.0), "r": (1.0, 100.0), "g0": (0.05, 1.0),
          "b0": (0.5, 10.0), "b0dc": (0.5, 2.0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--method", choices=("ga", "de"), default="ga")
    ap.add_argument("--dask", default=None, help="scheduler address (default: local cores)")
    ap.add_argument("--out", default=None, help="write tune.json and convergence.png here")
    args = ap.parse_args()
    scn = tdeadrc.load_scenario("paper-4.1")
    paper = tdeadrc.simulate(scn, "ADRC-DI", record=False).metrics["itae"]
    tdeadrc.simulate_batch(scn, {"c": [0.7645]}, controller="ADRC-DI")   # compile / cache
    t0 = time.perf_counter()
    res = tune(scn, BOUNDS, controller="ADRC-DI", objective="itae", horizon=20.0,
               method=args.method, seed=args.seed, executor=args.dask, progress=True,
               out=args.out)
    wall = time.perf_counter() - t0
    print(f"{args.method.upper()} seed {args.seed}: {res.stop} after {res.generations} "
          f"generations, {res.nfev} runs in {wall:.1f} s ({res.nfev / wall:.0f} runs/s)")
    print("best: " + ", ".join(f"{k}={v:.6g}" for k, v in res.best.items()))
    print(f"best ITAE {res.objective:.6g}; the paper's gains give {paper:.6g} here")
    print(f"replayed objective equal: {res.replay() == res.objective}")


if __name__ == "__main__":
    main()
