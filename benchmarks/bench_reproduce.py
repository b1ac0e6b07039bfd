"""Wall time of ``tdeadrc reproduce``: first run (empty compilation cache) and second run.

The first run uses a fresh numba cache folder, as on a new clone; the second reuses it.

    python benchmarks/bench_reproduce.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time


def run(out: str, cache: str) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "tdeadrc.cli.main", "reproduce", "--quiet", "--out", out],
                   env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cache = os.path.join(tmp, "numba-cache")
        first = run(os.path.join(tmp, "first"), cache)
        second = run(os.path.join(tmp, "second"), cache)
    print(f"tdeadrc reproduce: first run {first:.1f} s (compilation included), "
          f"second run {second:.1f} s")


if __name__ == "__main__":
    main()
