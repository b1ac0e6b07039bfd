"""Cost of one real-time controller sample called from Python (and from compiled code).

Prints µs per ``RealTimeController.step`` call for the paper's four structures and for
LADRC, and ns per sample of ``run`` (the compiled loop over a whole trace).
"""

from __future__ import annotations

import time

import numpy as np

import tdeadrc


def main() -> None:
    scn = tdeadrc.load_scenario("paper-4.4")
    cases = [(scn, c.name) for c in scn.controllers]
    for scn_, name in cases:
        ctrl = tdeadrc.realtime(scn_, name)
        ctrl.step(1.0, 0.0)                       # compile / load
        n = 20000
        best = np.inf
        for _ in range(3):
            ctrl.reset()
            t0 = time.perf_counter()
            for k in range(n):
                ctrl.step(1.0, 1e-4 * k)
            best = min(best, time.perf_counter() - t0)
        r = np.ones(200000)
        y = np.linspace(0.0, 1.0, r.shape[0])
        ctrl.reset()
        ctrl.run(r[:10], y[:10])
        ctrl.reset()
        t0 = time.perf_counter()
        ctrl.run(r, y)
        per = (time.perf_counter() - t0) / r.shape[0]
        print(f"{name:15s} step() from Python {best / n * 1e6:6.2f} us/call   "
              f"run() {per * 1e9:6.1f} ns/sample")


if __name__ == "__main__":
    main()
