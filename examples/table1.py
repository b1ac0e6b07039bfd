"""Table 1 (Section 4.1): our four controllers against the paper's numbers.

    python examples/table1.py
"""

import tdeadrc
from tdeadrc.paper import tables as paper

scn = tdeadrc.load_scenario("paper-4.1")
print(f"{'controller':15s} {'metric':14s} {'ours':>9s} {'paper':>9s}")
for name, res in tdeadrc.simulate_all(scn, record=False).items():
    for metric in ("itae", "rise_time", "settling_time", "overshoot"):
        theirs = paper.paper_value("4.1", name, metric)
        print(f"{name:15s} {metric:14s} {res.metrics[metric]:9.4f} "
              f"{theirs if theirs is not None else '–':>9}")
