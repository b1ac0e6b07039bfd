"""Shared numba settings for every compiled block.

* ``cache=True``: machine code is cached on disk, so a second process does not compile
  again.
* ``inline="always"``: the blocks are inlined into the closed loop at numba's IR level,
  which removes call and array reference-counting overhead from the hot loop (a 4x speed-up
  measured on the paper's loops).
* ``error_model="numpy"``: no Python-style zero-division checks in the arithmetic.
* ``fastmath`` stays off: results are IEEE-exact and reproducible bit for bit.

Numba validates a cached function only against the modification time of the file that
defines it, not of the functions it inlines.  The cache therefore lives in a folder whose
name is a digest of the whole package's source, so any change to any block starts a fresh
cache instead of silently reusing stale machine code.  ``NUMBA_CACHE_DIR``, when set by
the user, is respected as is.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import time
from pathlib import Path

import numba


def _source_digest(root: Path) -> str:
    h = hashlib.sha256(numba.__version__.encode())
    for path in sorted(root.rglob("*.py")):
        if "__pycache__" in path.parts:  # generated code lives there (sim.codegen)
            continue
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
        return True
    except OSError:
        return False


def _configure_cache() -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    root = Path(__file__).resolve().parent
    name = f"numba-{_source_digest(root)}"
    candidates = [root / "__pycache__" / name,
                  Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "tdeadrc" / name]
    for cand in candidates:
        if _writable(cand):
            numba.config.CACHE_DIR = str(cand)
            _prune_stale(cand)
            return


def _prune_stale(current: Path, idle_s: float = 600.0) -> None:
    # caches of earlier versions of the source are never read again; leave recent ones
    # alone in case another process of that version is still running
    now = time.time()
    for other in current.parent.glob("numba-*"):
        try:
            if other != current and now - other.stat().st_mtime > idle_s:
                shutil.rmtree(other, ignore_errors=True)
        except OSError:
            pass


_configure_cache()

#: decorator for the compiled blocks and the closed loop
jit = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")

__all__ = ["jit"]
