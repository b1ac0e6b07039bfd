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
The setup command warms every shipped scenario, not only those of ``reproduce``, and the
real-time controller's compiled sample functions (:func:`warm_up_realtime`), which
:class:`~tdeadrc.deploy.realtime.RealTimeController`, ``tdeadrc export`` and its replay
check run for any scenario: three long compilations (about two minutes of CPU time
together, measured on a 2-core machine) that their first use would otherwise pay.
"""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Callable

import numpy as np

from ..analysis.stability import convergence
from ..blocks.hysteresis import duhem_response
from ..scenario.config import Scenario
from ..scenario.load import load_scenario, shipped_names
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


def warm_up_realtime(parts: tuple[str, ...] = ("step", "run", "statespace"),
                     progress: Callable[[str], None] | None = None) -> None:
    """Compile the real-time controller's functions: one guarded sample (``"step"``,
    :meth:`~tdeadrc.deploy.realtime.RealTimeController.step`), a run over arrays
    (``"run"``, :meth:`~tdeadrc.deploy.realtime.RealTimeController.run`) and the bare
    sample that the state-space export probes (``"statespace"``,
    :func:`~tdeadrc.deploy.export.to_statespace`).  They take the same argument types for
    every scenario and controller, so one compilation each serves all."""
    from ..deploy.export import to_statespace
    from ..deploy.realtime import RealTimeController

    t0 = time.perf_counter()
    scn = load_scenario("fopdt")
    rt = RealTimeController(scn, "LADRC")
    if "step" in parts:
        rt.step(1.0, 0.0)
    if "run" in parts:
        rt.run(np.ones(2), np.zeros(2))
    if "statespace" in parts:
        to_statespace(scn, "LADRC")
    if progress is not None:
        progress(f"compiling: the real-time controller's {', '.join(parts)} "
                 f"({time.perf_counter() - t0:.0f} s)")


def _show(line: str) -> None:
    print("  " + line, flush=True)


def warm_up_second() -> None:
    """What the second process of :func:`main` runs: the real-time controller's step and
    run."""
    warm_up_realtime(("step", "run"), _show)


def main() -> int:
    """Warm up every shipped scenario's runs (those of ``reproduce`` first) and the
    real-time controller, one progress line per scenario.  The real-time controller's
    step and run compile in a second process meanwhile (:func:`warm_up_second`): each is a
    long compilation of its own, and a second core shortens the wait."""
    names = list(REPRODUCE_SCENARIOS) + [n for n in shipped_names()
                                         if n not in REPRODUCE_SCENARIOS]
    print(f"tdeadrc: compiling the closed loops of the {len(names)} shipped scenarios and the "
          f"real-time controller into the cache (once per install)", flush=True)
    other = subprocess.Popen([sys.executable, "-c", "from tdeadrc.paper.warmup import "
                              "warm_up_second; warm_up_second()"])
    try:
        warm_up(names, _show)
        warm_up_realtime(("statespace",), _show)
    finally:
        rc = other.wait()
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
