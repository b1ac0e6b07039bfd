"""Shared numba settings for every compiled block.

* ``cache=True``: machine code is cached on disk, so a second process does not compile
  again.
* ``inline="always"``: a block called from another compiled function is inlined at
  numba's IR level, which removes call and array reference-counting overhead (a 4x
  speed-up measured on the paper's loops).  The closed loops do not rely on it: their
  blocks are spliced in at the source level (:mod:`tdeadrc.sim.codegen`), which gives the
  same code for a fraction of the compilation time.
* ``error_model="numpy"``: no Python-style zero-division checks in the arithmetic.
* ``fastmath`` stays off: results are IEEE-exact and reproducible bit for bit.

Numba validates a cached function only against the modification time of the file that
defines it, not of the functions it inlines.  The cache therefore lives in a folder whose
name is a digest of the whole package's source, so any change to any block starts a fresh
cache instead of silently reusing stale machine code.  ``NUMBA_CACHE_DIR``, when set by
the user, is respected as is.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path
from types import ModuleType
from typing import Iterator

import numba

try:
    import fcntl
except ImportError:   # not POSIX
    fcntl = None


def _source_digest(root: Path) -> str:
    h = hashlib.sha256(numba.__version__.encode())
    for path in sorted(root.rglob("*.py")):
        if "__pycache__" in path.parts:  # generated code lives there (sim.codegen)
            continue
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def package_digest() -> str:
    """Digest of the package's source (and of numba's version): what the compiled-code
    cache folder is named by; for keys of generated code that depends on any block."""
    global _PACKAGE_DIGEST
    if _PACKAGE_DIGEST is None:
        _PACKAGE_DIGEST = _source_digest(Path(__file__).resolve().parent)
    return _PACKAGE_DIGEST


_PACKAGE_DIGEST: str | None = None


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
    name = f"numba-{package_digest()}"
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

#: the same without the disk cache, for code that calls functions numba cannot key by their
#: source (a user's Python plant functions): a cached copy could outlive an edit of them
jit_nocache = numba.njit(cache=False, nogil=True, error_model="numpy", inline="always")

#: for the closed loops and the other functions called once per run (indices, status):
#: not inlined into their callers, so every caller runs the one compiled (and cached) copy
#: (a call per run costs nothing; an inlined copy costs seconds of compilation per
#: caller); the blocks are still inlined into them
jit_loop = numba.njit(cache=True, nogil=True, error_model="numpy")
jit_nocache_loop = numba.njit(cache=False, nogil=True, error_model="numpy")




def cfunc(sig):
    """Decorator compiling a C-callable function of signature ``sig`` (cached on disk, the
    settings of :data:`jit`): a nonlinear plant's output and step, which the closed loop
    receives as arguments (:mod:`tdeadrc.plants.callback`).  Compiled when decorated."""
    return numba.cfunc(sig, nopython=True, cache=True, error_model="numpy")


def cfunc_nocache(sig):
    """:func:`cfunc` without the disk cache (a user's Python plant functions, see
    :data:`jit_nocache`)."""
    return numba.cfunc(sig, nopython=True, cache=False, error_model="numpy")


def generated_dir() -> Path:
    """Folder of generated modules, next to the compiled-code cache."""
    base = Path(numba.config.CACHE_DIR) if numba.config.CACHE_DIR else Path(
        tempfile.gettempdir()) / "tdeadrc-numba"
    path = base / "generated"
    path.mkdir(parents=True, exist_ok=True)
    return path


def load_generated(text: str, stem: str, key: str | None = None) -> ModuleType:
    """Write ``text`` once as module ``_tdeadrc_gen_<stem>_<digest>`` and import it.

    The module is named by the digest of its text, or by ``key`` when given (a digest of
    everything the text is made from, see :func:`find_generated`), so numba's cache of
    the functions it defines is found again by another process that generates it.
    """
    digest = key or hashlib.sha256(text.encode()).hexdigest()[:16]
    found = find_generated(stem, digest)
    if found is not None:
        return found
    path = generated_dir() / f"_tdeadrc_gen_{stem}_{digest}.py"
    tmp = path.with_suffix(f".{os.getpid()}.{threading.get_ident()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return _import_generated(path.stem, path)


def find_generated(stem: str, key: str) -> ModuleType | None:
    """The module :func:`load_generated` wrote under ``key``, or None when there is none
    yet: generating the same text again (source analysis, ~0.3 s for a closed loop) is
    skipped in every process after the first."""
    mod_name = f"_tdeadrc_gen_{stem}_{key}"
    if mod_name in _LOADED:
        return _LOADED[mod_name]
    path = generated_dir() / f"{mod_name}.py"
    return _import_generated(mod_name, path) if path.exists() else None


def _import_generated(mod_name: str, path: Path) -> ModuleType:
    with _LOAD_LOCK:  # threads of a Dask worker may generate the same module at once
        if mod_name in _LOADED:
            return _LOADED[mod_name]
        spec = importlib.util.spec_from_file_location(mod_name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[mod_name] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            sys.modules.pop(mod_name, None)
            raise
        _LOADED[mod_name] = module
    return module


@contextlib.contextmanager
def compile_lock(name: str, wait: bool = True) -> Iterator[bool]:
    """Hold the machine-wide lock of compiling ``name`` (a lock file beside the generated
    modules), waiting for another process that holds it: processes that need one loop at
    once compile it once, the others then load it from the cache.  Where there are no
    file locks (not POSIX) it locks nothing.

    Yields whether this process holds the lock: always ``True`` with ``wait``; without,
    ``False`` at once when another process holds it (nothing is then locked).
    """
    if fcntl is None:
        yield True
        return
    with open(generated_dir() / f".{name}.lock", "a+b") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def compile_once(fn, args: tuple, wait: bool = True) -> bool:
    """Compile (or load from the cache) the cached compiled function ``fn`` for the types
    of ``args`` under :func:`compile_lock`, unless it has a compiled version already.

    Two processes starting the same new loop at once would otherwise both spend its
    compilation (seconds).  Returns whether ``fn`` has a compiled version now.
    ``fn`` may also be a compiled function bound to its first arguments (an object with
    ``dispatcher`` and ``bound_args``, :class:`tdeadrc.sim.loop.PlantLoop`).
    Without ``wait``, a function another process is compiling at that moment is left to
    it (``False``): this process loads it from the cache when it needs it, and meanwhile
    does other work instead of waiting.
    """
    if hasattr(fn, "bound_args"):
        fn, args = fn.dispatcher, (*fn.bound_args, *args)
    if fn.overloads:
        return True
    if type(fn._cache).__name__ == "NullCache":    # not cached: nothing to share
        return False
    sig = tuple(numba.typeof(a) for a in args)
    with compile_lock(f"{fn.py_func.__module__}.{fn.py_func.__qualname__}", wait) as held:
        if not held:
            return False
        fn.compile(sig)
    return True


# one generated module imported at a time (CPython 3.11's parser is not safe for two
# threads compiling at once), re-entrant: a generated module may import another
_LOAD_LOCK = threading.RLock()
_LOADED: dict[str, ModuleType] = {}   # fully executed generated modules


__all__ = ["cfunc", "cfunc_nocache", "compile_lock", "compile_once", "find_generated", "generated_dir", "jit",
           "jit_loop", "jit_nocache", "jit_nocache_loop", "load_generated", "package_digest"]
