"""Figures drawn once per distinct input: a cache of PNG files keyed by what they show.

Drawing is the dearest part of re-running a report: matplotlib lays out every tick label
and text of every axes, a quarter of a second per figure, while the simulations behind a
figure take milliseconds.  A figure function decorated with :func:`cached_figure` is called
as usual the first time; the file it writes is kept in a folder next to the
compiled-code cache, named by a digest of

* every argument of the call except the output path (arrays by their bytes; dataclasses,
  pydantic models and plain objects field by field),
* the function's name, the package's source (its digest, so any change of a plotting
  function or of anything it calls starts afresh), the versions of matplotlib and NumPy,
  matplotlib's settings (``rcParams``) and the font file it would use.

A later call with the same digest copies the kept file instead of drawing: the bytes are
the ones a new drawing writes (Agg renders the same pixels for the same figure, and
matplotlib's PNG metadata holds no date).  An argument the digest cannot describe exactly
(an object of a compiled type, a lambda) makes that call draw as before; nothing is ever
reused on a guess.  ``TDEADRC_FIGURE_CACHE=0`` in the environment turns the cache off.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import inspect
import os
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .files import atomic_write

#: files kept at most; the least recently used go first
MAX_FILES = 400
ENV = "TDEADRC_FIGURE_CACHE"


class Unhashable(TypeError):
    """An argument the digest cannot describe exactly."""


def _feed(h, obj: Any, seen: dict[int, tuple[int, Any]]) -> None:
    if obj is None or isinstance(obj, (bool, str, bytes)):
        h.update(f"{type(obj).__name__}:{len(obj) if isinstance(obj, (str, bytes)) else ''}:"
                 .encode())
        h.update(obj if isinstance(obj, bytes) else repr(obj).encode())
        return
    if isinstance(obj, (int, float, complex, np.generic)) and not isinstance(obj, np.void):
        # repr of a float is exact (it reads back to the same double)
        h.update(f"{type(obj).__name__}:{obj!r};".encode())
        return
    if isinstance(obj, enum.Enum):
        h.update(f"enum:{type(obj).__qualname__}.{obj.name};".encode())
        return
    if isinstance(obj, Path):
        h.update(f"path:{obj.as_posix()};".encode())
        return
    key = id(obj)
    if key in seen:                     # a shared or cyclic reference: name it by position
        h.update(f"ref:{seen[key][0]};".encode())
        return
    # the object is kept with its number: a temporary freed during the walk could
    # otherwise hand its id to another object, which would then pass for a reference
    seen[key] = (len(seen), obj)
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            h.update(f"objarray:{obj.shape};".encode())
            for v in obj.reshape(-1):
                _feed(h, v, seen)
            return
        h.update(f"array:{obj.dtype.str}:{obj.shape};".encode())
        h.update(np.ascontiguousarray(obj).data)
        return
    if isinstance(obj, (list, tuple)):
        h.update(f"{type(obj).__name__}:{len(obj)};".encode())
        for v in obj:
            _feed(h, v, seen)
        return
    if isinstance(obj, (set, frozenset)):
        # order of a set is not reproducible across processes: sort the items' digests
        parts = sorted(digest(v) for v in obj)
        h.update(f"set:{len(parts)};{','.join(parts)};".encode())
        return
    if isinstance(obj, dict):
        h.update(f"dict:{len(obj)};".encode())
        for k, v in obj.items():        # insertion order: it is the order things are drawn
            _feed(h, k, seen)
            _feed(h, v, seen)
        return
    cls = type(obj)
    name = f"{cls.__module__}.{cls.__qualname__}"
    if hasattr(cls, "model_fields") and hasattr(obj, "__pydantic_fields_set__"):
        # a pydantic model: every field (excluded ones too), private and extra attributes
        h.update(f"model:{name};".encode())
        for part in ("__dict__", "__pydantic_private__", "__pydantic_extra__"):
            h.update(f"{part}=".encode())
            value = getattr(obj, part, None)
            _feed(h, dict(sorted(value.items())) if isinstance(value, dict) else value, seen)
        return
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        h.update(f"dataclass:{name};".encode())
        for f in dataclasses.fields(obj):
            h.update(f"{f.name}=".encode())
            _feed(h, getattr(obj, f.name), seen)
        return
    if inspect.isfunction(obj) or hasattr(obj, "py_func"):
        fn = getattr(obj, "py_func", obj)
        if fn.__name__ == "<lambda>" or fn.__closure__:
            raise Unhashable(f"cannot describe {fn.__qualname__} exactly")
        # its code is part of the package's source digest (or of the user's, not known)
        if not (fn.__module__ or "").startswith("tdeadrc."):
            raise Unhashable(f"function {fn.__qualname__} of {fn.__module__}")
        h.update(f"function:{fn.__module__}.{fn.__qualname__};".encode())
        return
    state = getattr(obj, "__dict__", None)
    if state is None or hasattr(cls, "__slots__") or cls.__module__ == "builtins":
        raise Unhashable(f"cannot describe a {name} exactly")
    h.update(f"object:{name};".encode())
    for k in sorted(state):
        h.update(f"{k}=".encode())
        _feed(h, state[k], seen)


def digest(obj: Any) -> str:
    """Hex digest of ``obj``'s whole content (see the module docstring).

    Raises
    ------
    Unhashable
        When some part of ``obj`` cannot be described exactly.
    """
    h = hashlib.blake2b(digest_size=20)
    _feed(h, obj, {})
    return h.hexdigest()


def _environment() -> str:
    # read at every call (about 1 ms): a figure drawn after a change of rcParams must not
    # be taken for one drawn before it
    import matplotlib
    from matplotlib import font_manager

    from .._jit import package_digest

    params = sorted((k, repr(v)) for k, v in matplotlib.rcParams.items())
    try:
        font = font_manager.findfont(font_manager.FontProperties())
        font += f"@{os.stat(font).st_mtime_ns}"
    except (OSError, ValueError, RuntimeError):
        font = "?"
    return digest((package_digest(), matplotlib.__version__, np.__version__, params, font))


def cache_dir() -> Path | None:
    """Folder of the kept figures (next to the compiled-code cache), or ``None`` when the
    cache is off (``TDEADRC_FIGURE_CACHE=0``) or no folder is writable."""
    if os.environ.get(ENV, "1").strip().lower() in ("0", "no", "off", "false"):
        return None
    from .. import _jit

    try:
        path = _jit.generated_dir().parent / "figures"
        path.mkdir(parents=True, exist_ok=True)
        return path
    except OSError:
        return None


def _prune(folder: Path) -> None:
    try:
        files = [(f.stat().st_mtime, f) for f in folder.iterdir() if not f.name.startswith(".")]
    except OSError:
        return
    if len(files) <= MAX_FILES:
        return
    files.sort()
    for _, f in files[:len(files) - MAX_FILES]:
        try:
            f.unlink()
        except OSError:
            pass


def cached_figure(fn: Callable[..., Path]) -> Callable[..., Path]:
    """Decorator for a function that draws a figure into its ``path`` argument and returns
    the path: an identical call (see the module docstring) copies the file kept from the
    first instead of drawing again.  The result is the same file either way."""
    sig = inspect.signature(fn)
    if "path" not in sig.parameters:
        raise TypeError(f"{fn.__qualname__}: a cached figure function needs a 'path' "
                        "parameter")

    @functools.wraps(fn)
    def wrapper(*args, **kwargs) -> Path:
        folder = cache_dir()
        if folder is None:
            return fn(*args, **kwargs)
        bound = sig.bind(*args, **kwargs)
        bound.apply_defaults()
        arguments = dict(bound.arguments)
        path = Path(arguments.pop("path"))
        try:
            key = digest((f"{fn.__module__}.{fn.__qualname__}", path.suffix, arguments,
                          _environment()))
        except Unhashable:
            return fn(*args, **kwargs)
        kept = folder / f"{key}{path.suffix}"
        try:
            data = kept.read_bytes()
        except OSError:
            data = None
        if data is not None:
            atomic_write(path, lambda f: f.write(data), binary=True)
            try:
                os.utime(kept)          # recently used: pruned last
            except OSError:
                pass
            return path
        out = fn(*args, **kwargs)
        try:
            drawn = Path(out).read_bytes()
            atomic_write(kept, lambda f: f.write(drawn), binary=True)
            _prune(folder)
        except OSError:
            pass                        # a full disk costs the next run a drawing, no more
        return out

    wrapper.uncached = fn               # type: ignore[attr-defined]
    return wrapper


__all__ = ["MAX_FILES", "Unhashable", "cache_dir", "cached_figure", "digest"]
