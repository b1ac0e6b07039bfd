"""Re-tune the paper's six ADRC gains (c, h1, r, g0, b0, b0DC) on the Section 4.1 plant.

The paper found them with MATLAB's genetic algorithm minimising ITAE; here differential
evolution does the search, each generation simulated as one parallel batch.  Prints the
best gains, their ITAE, and the ITAE of the paper's gains in the same simulator.

    python examples/tune_paper_gains.py [--method ga] [--seed 0] [--out tune-paper]
"""

from __future__ import annotations

import argparse

import tdeadrc

BOUNDS = {"c": (0.1, 3.0), "h1": (0.1, 3.0), "r": (1.0, 100.0), "g0": (0.05, 1.0),
          "b0": (0.5, 10.0), "b0dc": (0.5, 2.0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--method", choices=("de", "ga"), default="de")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--maxiter", type=int, default=60, help="generation limit")
    ap.add_argument("--out", default=None, help="write tune.json and convergence.png here")
    args = ap.parse_args()

    scn = tdeadrc.load_scenario("paper-4.1")
    paper = tdeadrc.simulate(scn, "ADRC-DI", record=False).metrics["itae"]
    res = tdeadrc.tune(scn, BOUNDS, controller="ADRC-DI", objective="itae", horizon=20.0,
                       method=args.method, seed=args.seed, maxiter=args.maxiter,
                       progress=True, out=args.out)
    print(f"{res.method.upper()}: {res.stop}, {res.nfev} runs in {res.elapsed_s:.1f} s")
    for name, value in res.best.items():
        print(f"  {name:4s} = {value:.5g}")
    print(f"ITAE {res.objective:.5g} (paper's gains: {paper:.5g})")
    # the product g0*b0dc stays close to 1/b0: the condition for zero steady-state error
    print(f"g0*b0dc = {res.best['g0'] * res.best['b0dc']:.5g}, 1/b0 = {1 / res.best['b0']:.5g}")


if __name__ == "__main__":
    main()
