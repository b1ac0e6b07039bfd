"""Cost of the default margin analysis: linear model choice, simulated confirmation.

Usage: ``python benchmarks/bench_margins.py [--repeat N]``.

For each case the scenario's loop is simulated once first (so the compiled loop is loaded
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    import warnings

    warnings.simplefilter("ignore")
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
