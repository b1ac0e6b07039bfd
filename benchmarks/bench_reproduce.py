"""Wall time of ``tdeadrc reproduce``: first run (empty compilation cache) and second run.

The first run uses a fresh numba cache folder, as on a new clone; the second reuses it.
Prints wall and CPU time (user + system of the child, all its threads) of each.

    python benchmarks/bench_reproduce.py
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


def run(out: str, cache: str) -> tuple[float, float]:
    """Wall time and CPU time (user + system) of one ``reproduce`` in a child process."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    t0, c0 = time.perf_counter(), _cpu()
    subprocess.run([sys.executable, "-m", "tdeadrc.cli", "reproduce", "--quiet", "--out", out],
                   env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0, _cpu() - c0


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cache = os.path.join(tmp, "numba-cache")
        first = run(os.path.join(tmp, "first"), cache)
        second = run(os.path.join(tmp, "second"), cache)
    # CPU time as well: on a machine shared with other work the wall time says little
    print(f"tdeadrc reproduce: first run {first[0]:.1f} s wall, {first[1]:.1f} s CPU "
          f"(compilation included); second run {second[0]:.1f} s wall, {second[1]:.1f} s CPU")


if __name__ == "__main__":
    main()
