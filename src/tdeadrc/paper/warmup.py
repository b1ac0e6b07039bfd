"""Compile ahead of use: the closed loops and the functions around them that ``reproduce``
(or any shipped scenarios, :func:`warm_up`) needs, into the compiled-code cache.

The setup command (``make``) runs it once after installing, so that the first
``tdeadrc reproduce`` on a new machine loads its compiled code instead of compiling it
(the cache is keyed by the package's source, see :mod:`tdeadrc._jit`: an edit of the
package starts a cold cache again, and the first run pays the compilation as before)::

    python -m tdeadrc.paper.warmup

Each scenario is simulated once per controller (the numbers are thrown away), which
compiles its loop, the indices and the status classification (also the analyses' own
entry to it); a loop already in the cache is loaded, so a second warm-up takes seconds.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from ..analysis.stability import convergence
from ..blocks.hysteresis import duhem_response
from ..scenario.config import Scenario
from ..scenario.load import load_scenario
from ..sim.timeresp import simulate

#: the scenarios whose runs ``reproduce`` makes
REPRODUCE_SCENARIOS = ("paper-fig1", "paper-4.1", "paper-4.2", "paper-4.3", "paper-4.4",
                       "paper-4.6")


def warm_up(names: tuple[str, ...] | list[str] = REPRODUCE_SCENARIOS,
            progress: Callable[[str], None] | None = None) -> int:
    """Simulate every controller of the shipped scenarios ``names`` once; returns the
    number of runs.  ``progress`` receives one line per scenario."""
    t0 = time.perf_counter()
    runs = 0
    for i, name in enumerate(names):
        scn = load_scenario(name)
        if not isinstance(scn, Scenario):      # the hysteresis loop of Fig. 1
            h = scn.hysteresis
            duhem_response(np.zeros(2), h.gamma, h.alpha, h.beta, 0.0, h.method)
            if progress is not None:
                progress(f"compiling: {i + 1}/{len(names)} {name}")
            continue
        for ctrl in scn.controllers:
            res = simulate(scn, ctrl.name, record=False)
            runs += 1
        convergence(res)      # the status check of the analyses (compiled on its own)
        if progress is not None:
            progress(f"compiling: {i + 1}/{len(names)} {name} "
                     f"({time.perf_counter() - t0:.0f} s)")
    return runs


def main() -> int:
    """Warm up the runs of ``reproduce``, one progress line per scenario."""
    names = list(REPRODUCE_SCENARIOS)
    print(f"tdeadrc: compiling the closed loops of reproduce into the cache (once per "
          f"install; {len(names)} scenarios)", flush=True)
    warm_up(names, lambda line: print("  " + line, flush=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
