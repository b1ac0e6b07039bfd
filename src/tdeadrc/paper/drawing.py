"""The figures of ``tdeadrc reproduce`` drawn in a process of their own.

Drawing a figure (matplotlib lays out and renders every text and line) costs a few tenths
of a second of CPU time, and a reproduction draws two dozen of them: on a new machine, or
whenever the figure cache (:mod:`tdeadrc.output.figcache`) has nothing kept, that was
seconds on the path of the experiments, whose numbers never depend on a figure.  A
:class:`Drawer` instead hands every figure that has to be drawn to a drawing process,
forked beside the workers of :mod:`tdeadrc.paper.workers` (and ended like them), and
goes on with the next experiment; a figure kept in the cache is still copied at once,
where it is asked for.  :meth:`Drawer.wait` collects the drawings at the end (an error in
one is raised there, as it would have been where it was asked for).

The figures are the same files either way: the drawing process runs the same function on
the same arguments (pickled), with the same matplotlib settings (it is forked, or spawned
with the same package), and writes each file atomically, so that an interrupted run keeps
the figures finished.  Report parts (:data:`tdeadrc.paper.reproduce.REPORT_EXTENSIONS`)
draw through :func:`draw`, which uses the process's drawer when there is one and draws on
the spot otherwise (in a worker process, or outside ``reproduce``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, Callable

from .workers import _init, _sigint_ignored, stop_workers


def _prepare() -> None:
    """In the drawing process, while the experiments start: load pyplot and the font
    that the first figure would otherwise wait for."""
    import matplotlib.pyplot  # noqa: F401
    from matplotlib import font_manager

    font_manager.findfont(font_manager.FontProperties())


def _will_draw() -> bool:
    """Whether figures will be drawn rather than copied: the figure cache is off or holds
    nothing yet (a new machine, or a new version of the package)."""
    from ..output.figcache import cache_dir

    folder = cache_dir()
    try:
        return folder is None or not any(f.suffix == ".png" for f in folder.iterdir())
    except OSError:
        return True


def _draw(fn: Callable[..., Path], args: tuple, kwargs: dict) -> Path:
    """In the drawing process: draw one figure (keeping it in the figure cache)."""
    return fn(*args, **kwargs)


class Drawer:
    """Draws figures in a process of its own (``processes = 0``: here, at once).

    Parameters
    ----------
    out : Path
        The output folder (its temporary files are removed when the drawing process is
        ended early, as for the workers).
    processes : int
        0 or 1: whether to start the drawing process.
    """

    def __init__(self, out: Path, processes: int = 1) -> None:
        self.out = Path(out)
        self.pool = None
        self._pending: list[Any] = []
        self._pid = os.getpid()
        if processes > 0:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            with _sigint_ignored():
                self.pool = ProcessPoolExecutor(
                    max_workers=1, initializer=_init, initargs=(os.getpid(), self.out),
                    mp_context=multiprocessing.get_context(
                        "fork" if sys.platform.startswith("linux") else "spawn"))
                # started now, while this process has done nothing yet (see start_parts)
                self._pending.append(self.pool.submit(_prepare if _will_draw() else os.getpid))

    def draw(self, fn: Callable[..., Path], *args, **kwargs) -> Path:
        """Write the figure ``fn(*args, **kwargs)`` (a function of
        :func:`tdeadrc.output.figcache.cached_figure`); returns its path at once.

        A figure kept in the figure cache is copied now; any other is drawn by the drawing
        process (or here, without one), and is there after :meth:`wait`.  A function of
        another kind (not known to depend on its arguments alone) is called here.  A
        drawing that failed meanwhile raises its error now, so that a run stops at the
        next figure rather than at its end.
        """
        copy = getattr(fn, "copy_kept", None)
        if copy is None or self.pool is None or os.getpid() != self._pid:
            return fn(*args, **kwargs)
        done = copy(*args, **kwargs)
        if done is not None:
            return done
        self._raise_failed()
        path = _path_of(fn, args, kwargs)
        self._pending.append(self.pool.submit(_draw, fn, args, kwargs))
        return path

    def _raise_failed(self) -> None:
        for f in self._pending:
            if f.done() and f.exception() is not None:
                raise f.exception()

    def wait(self) -> None:
        """Wait for every figure handed to the drawing process, then end it; raises the
        first drawing's error, if any (after the others have finished)."""
        error = None
        for f in self._pending:
            try:
                f.result()
            except Exception as e:  # noqa: BLE001 (raised below, once all are done)
                error = error or e
        self._pending.clear()
        if self.pool is not None:
            self.pool.shutdown()
            self.pool = None
        if error is not None:
            raise error

    def stop(self) -> None:
        """End the drawing process now (after an error or an interrupt): the figures
        finished are kept, the one being written is not."""
        if self.pool is not None:
            stop_workers(self.pool, self.out)
            self.pool = None
        self._pending.clear()


def _path_of(fn: Callable[..., Path], args: tuple, kwargs: dict) -> Path:
    import inspect

    bound = inspect.signature(getattr(fn, "uncached", fn)).bind(*args, **kwargs)
    return Path(bound.arguments["path"])


#: the drawer of this process's reproduction, while one runs (see :func:`draw`)
_ACTIVE: list[Drawer] = []


def draw(fn: Callable[..., Path], *args, **kwargs) -> Path:
    """``fn(*args, **kwargs)`` through the drawer of the reproduction running in this
    process (:class:`Drawer`), or at once when there is none."""
    for d in _ACTIVE:
        if d._pid == os.getpid():
            return d.draw(fn, *args, **kwargs)
    return fn(*args, **kwargs)


__all__ = ["Drawer", "draw"]
