"""Where batches run: this machine's cores, or a Dask cluster.

An executor knows nothing of what it runs: :func:`tdeadrc.sim.batch.run_batch` asks it how
to cut a batch (:meth:`~LocalExecutor.chunks`) and has it apply one function to every
chunk (:meth:`~LocalExecutor.map`).  :class:`LocalExecutor` takes the whole batch as one
chunk, run in this process on one thread per core.
:class:`DaskExecutor` cuts it into chunks, runs each on a Dask worker (which prepares and
runs it with its own cores) and returns the results in order.  Each set's result depends
on nothing but the set, so both give the same numbers.

The parallelism is the batch's own threads: BLAS (OpenBLAS's threads under NumPy and
SciPy) gains nothing on the project's matrices of a few rows, and its idle threads spin
on the cores the runs need.  :func:`single_blas_thread` keeps it to one thread; the
command line and the reproduction's worker processes call it.

Dask is optional (``pip install tdeadrc[dask]``).  On a cluster, run one worker process
per machine (``dask worker ADDRESS --nworkers 1``): each chunk already uses all cores of
its machine, and a process runs one chunk at a time.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Sequence


def single_blas_thread() -> None:
    """Limit the BLAS libraries loaded in this process (OpenBLAS, MKL) to one thread.

    A matrix exponential of a 3 × 3 system took 8 ms with OpenBLAS's default threads on a
    busy 2-core machine and 0.02 ms with one: the threads woken for a tiny product spin
    and compete with the compiled runs.  Uses ``threadpoolctl``.  Its search for the
    libraries (NumPy's and SciPy's, loaded first) runs once per process: it goes through
    a ctypes callback, and a Ctrl-C or SIGTERM that lands in one is lost (Python reports
    and drops exceptions raised there), so later calls (after a fork, say) only set the
    thread count, with plain foreign calls.
    """
    global _BLAS
    if _BLAS is None:
        import numpy  # noqa: F401
        import scipy.linalg  # noqa: F401
        from threadpoolctl import ThreadpoolController

        _BLAS = ThreadpoolController()
    _BLAS.limit(limits=1, user_api="blas")


_BLAS = None   # threadpoolctl's controller of this process's BLAS libraries


class LocalExecutor:
    """Run batches in this process on all cores (the default)."""

    name = "local"

    def __enter__(self) -> "LocalExecutor":
        return self

    def __exit__(self, *exc) -> None:
        return None

    def close(self) -> None:
        return None

    def chunks(self, n: int, chunk_size: int | None = None) -> list[slice]:
        """The whole batch as one chunk: its threads use every core."""
        return [slice(0, n)]

    def map(self, fn: Callable, shared: Any, args: Sequence[tuple]) -> list:
        """``[fn(shared, *a) for a in args]``, in this process."""
        return [fn(shared, *a) for a in args]

    def describe(self) -> str:
        import numba

        return f"local ({numba.get_num_threads()} threads)"


class DaskExecutor:
    """Run batches on a Dask cluster, in chunks, results gathered in order.

    Parameters
    ----------
    client : dask.distributed.Client or str
        A connected client, or a scheduler address (``"tcp://host:port"``) to connect to;
        a client made here is closed by :meth:`close` (or on leaving a ``with`` block).
    chunk_size : int, optional
        Sets per task; default about four tasks per worker.
    """

    name = "dask"

    def __init__(self, client: Any, chunk_size: int | None = None) -> None:
        try:
            from dask.distributed import Client
        except ImportError as e:  # pragma: no cover - depends on the installation
            raise ImportError("running on a Dask cluster needs dask[distributed]: "
                              "pip install 'tdeadrc[dask]'") from e
        self._own = isinstance(client, str)
        self.client = Client(client) if self._own else client
        self.chunk_size = chunk_size

    def __enter__(self) -> "DaskExecutor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._own and self.client is not None:
            self.client.close()
            self.client = None

    def n_workers(self) -> int:
        return max(1, len(self.client.scheduler_info().get("workers", {})))

    def describe(self) -> str:
        return f"dask {self.client.scheduler.address} ({self.n_workers()} workers)"

    def chunks(self, n: int, chunk_size: int | None = None) -> list[slice]:
        """Consecutive slices covering ``n`` sets."""
        size = chunk_size or self.chunk_size or max(1, math.ceil(n / (4 * self.n_workers())))
        return [slice(a, min(n, a + size)) for a in range(0, n, size)] or [slice(0, 0)]

    def map(self, fn: Callable, shared: Any, args: Sequence[tuple]) -> list:
        """``[fn(shared, *a) for a in args]`` as one task each on the cluster, in order.

        ``shared`` (the scenario) is sent to the cluster once for all tasks.
        """
        # a random key: a content hash would let the release of an earlier batch's copy
        # of the same object race with this batch's tasks
        shared_f = self.client.scatter(shared, broadcast=False, hash=False)
        futures = [self.client.submit(fn, shared_f, *a, pure=False) for a in args]
        return self.client.gather(futures)


def get_executor(spec: Any = None, chunk_size: int | None = None):
    """An executor for ``spec``.

    Parameters
    ----------
    spec : None, "local", str, dask Client, or executor
        ``None`` or ``"local"``: this machine; ``"tcp://…"`` (any other string): the Dask
        scheduler at that address; a ``dask.distributed.Client``; or an executor object
        (returned as is).
    """
    if spec is None or (isinstance(spec, str) and spec == "local"):
        return LocalExecutor()
    if isinstance(spec, (LocalExecutor, DaskExecutor)):
        return _Borrowed(spec)
    if isinstance(spec, str):
        return DaskExecutor(spec, chunk_size)
    if type(spec).__name__ == "Client" and hasattr(spec, "submit"):
        return DaskExecutor(spec, chunk_size)
    raise TypeError(f"executor {spec!r}: expected None, 'local', a Dask scheduler address, "
                    "a dask.distributed.Client or an executor")


class _Borrowed:
    """An executor passed in by the caller: used, never closed here."""

    def __init__(self, ex) -> None:
        self.ex = ex

    def __enter__(self):
        return self.ex

    def __exit__(self, *exc) -> None:
        return None


__all__ = ["DaskExecutor", "LocalExecutor", "get_executor"]
