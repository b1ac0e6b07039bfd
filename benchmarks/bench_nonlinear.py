"""Nonlinear-plant kernel: compile cost of a new plant, cached load, time per step vs LTI.

Usage: ``python benchmarks/bench_nonlinear.py [--repeat N]``.

* *compile*: a fresh process simulates a pendulum whose expression text is new (a random
  constant in it), so its generated plant module and closed loop are compiled from
  scratch; reported: wall time of the first ``simulate`` call, for the shipped scenario
  (three ADRC controllers: their shared family loop) and for one holding TDE-ADRC alone
  (the loop of its structure, :func:`tdeadrc.sim.build.specialisation`).
* *cached*: another fresh process simulating the same plant loads the compiled loop from
  numba's disk cache; reported: wall time of its first ``simulate`` call (validation and
  code generation included).
* *per step*: the shipped pendulum's TDE-ADRC, 40 s at 1 ms with RK4 (1 substep), against
  the same controller on the pendulum linearised at its operating point (exact ZOH loop);
  best of ``--repeat`` runs of the compiled loop alone, in ns per step, and their ratio;
  beside the other controllers (family loops) and alone (structure loops).
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import time

CHILD = r"""
import sys, time
t0 = time.perf_counter()
import tdeadrc
d = tdeadrc.load_scenario("plant-pendulum").model_dump()
d["plant"]["f"][1] += " + %re-300*t"   # new text (negligible term): a new module
if %r:
    d["controllers"] = [c for c in d["controllers"] if c["name"] == "TDE-ADRC"]
scn = tdeadrc.scenario.config.validate_scenario(d)
t1 = time.perf_counter()
tdeadrc.simulate(scn, "TDE-ADRC", record=False)
print(f"{time.perf_counter() - t1:.3f} {t1 - t0:.3f}")
"""


def _child(tag: float, alone: bool = False) -> tuple[float, float]:
    out = subprocess.run([sys.executable, "-c", CHILD % (tag, alone)], capture_output=True,
                         text=True, env=os.environ, check=True).stdout.split()
    return float(out[0]), float(out[1])


def per_step(repeat: int, alone: bool = False) -> tuple[float, float]:
    import numpy as np

    import tdeadrc
    from tdeadrc.sim import loop
    from tdeadrc.sim.build import base_plant, compile_run

    scn = tdeadrc.load_scenario("plant-pendulum")
    d = scn.model_dump()
    d["simulation"]["t_final"] = 40.0
    if alone:
        d["controllers"] = [c for c in d["controllers"] if c["name"] == "TDE-ADRC"]
    nl = tdeadrc.scenario.config.validate_scenario(d)
    lin = nl.with_plant(base_plant(nl))
    out = []
    for s in (nl, lin):
        run = compile_run(s, s.controller("TDE-ADRC"))
        assert run.level == ("structure" if alone else "family")
        args = run.kernel_args()
        y = np.zeros(run.n_steps)
        rec = np.zeros((0, loop.NREC))
        run.kernel(*args, y, rec, np.zeros(loop.NEFF))
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            done = run.kernel(*args, y, rec, np.zeros(loop.NEFF))
            best = min(best, time.perf_counter() - t0)
        assert done == run.n_steps
        out.append(best / run.n_steps * 1e9)
    return out[0], out[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    for alone, what in ((False, "beside the two other ADRC controllers"),
                        (True, "alone in its scenario")):
        tag = random.random()
        first, imp = _child(tag, alone)
        cached, imp2 = _child(tag, alone)
        print(f"TDE-ADRC {what}:")
        print(f"  new plant: first simulate {first:.2f} s (import {imp:.2f} s)")
        print(f"  same plant, new process: first simulate {cached:.2f} s (import {imp2:.2f} s)")
        ns_nl, ns_lti = per_step(args.repeat, alone)
        print(f"  pendulum TDE-ADRC 40 s @ 1 ms: RK4 {ns_nl:.1f} ns/step, linearised LTI "
              f"(ZOH) {ns_lti:.1f} ns/step, ratio {ns_nl / ns_lti:.2f}")


if __name__ == "__main__":
    main()
