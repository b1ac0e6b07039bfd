"""Wall time of ``tdeadrc reproduce``: first run (empty compilation cache) and second run.

The first run uses a fresh numba cache folder, as on a new clone; the second reuses it.
Prints wall and CPU time (user + system of the child, all its threads) of each, and the
machine's load average before and after: on a machine shared with other work the wall
time says little, the CPU time more.

The figure cache lives next to the compiled-code cache (:mod:`tdeadrc.output.figcache`),
so the first run also draws every figure that the second copies.  ``--draw-figures``
turns the figure cache off in both runs: the difference is then compilation alone.

``--after-install`` measures what a user sees after installing: from the empty cache, the
install step's warm-up (``python -m tdeadrc.paper.warmup``, which ``make`` runs once), then
the first and the second ``reproduce``.

    python benchmarks/bench_reproduce.py [--draw-figures] [--after-install]
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed(args: list[str], cache: str, draw: bool = False) -> tuple[float, float]:
    """Wall time and CPU time (user + system) of ``python args`` in a child process on the
    compiled-code cache ``cache`` (``draw``: with the figure cache off)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    if draw:
        env["TDEADRC_FIGURE_CACHE"] = "0"
    t0, c0 = time.perf_counter(), _cpu()
    subprocess.run([sys.executable, *args], env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0, _cpu() - c0


def run(out: str, cache: str, draw: bool = False) -> tuple[float, float]:
    """Wall time and CPU time of one ``reproduce`` (see :func:`_timed`)."""
    return _timed(["-m", "tdeadrc.cli", "reproduce", "--quiet", "--out", out], cache, draw)


def _load() -> str:
    try:
        return "/".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:     # not available on this system
        return "?"


def main() -> None:
    load0 = _load()
    draw = "--draw-figures" in sys.argv[1:]
    install = "--after-install" in sys.argv[1:]
    with tempfile.TemporaryDirectory() as tmp:
        cache = os.path.join(tmp, "numba-cache")
        if install:
            warm = _timed(["-m", "tdeadrc.paper.warmup"], cache, draw)
            print(f"install step (python -m tdeadrc.paper.warmup): {warm[0]:.1f} s wall, "
                  f"{warm[1]:.1f} s CPU")
        first = run(os.path.join(tmp, "first"), cache, draw)
        second = run(os.path.join(tmp, "second"), cache, draw)
    # CPU time as well: on a machine shared with other work the wall time says little
    print(f"tdeadrc reproduce: first run {first[0]:.1f} s wall, {first[1]:.1f} s CPU "
          + ("(after the install step); " if install else "(compilation included); ")
          + f"second run {second[0]:.1f} s wall, {second[1]:.1f} s CPU; "
          f"ratio {first[0] / second[0]:.2f} wall, {first[1] / second[1]:.2f} CPU"
          + (" (figures drawn in both)" if draw else "")
          + f"; load average (1/5/15 min) {load0} before, {_load()} after")


if __name__ == "__main__":
    main()
