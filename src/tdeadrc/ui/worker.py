"""A thread that runs the newest job submitted to it and drops the ones it overtook.

The tuner gives each tab two of them (simulation, analysis), so that rapid slider moves
never queue up stale work: a job submitted while another runs replaces any job still
waiting, and a running job can ask :meth:`NewestWorker.stale` whether it has been
overtaken and stop early.  A job that must not vanish unseen (a button's action, whose
message says "working…") is given a ``dropped`` callback, called when a newer job
replaces it before it started.
"""

from __future__ import annotations

import threading
import traceback
from typing import Callable


class NewestWorker:
    """One thread running the newest submitted job; older pending jobs are dropped.

    Parameters
    ----------
    on_error : callable, optional
        Receives the exception a job raised (the thread goes on with the next job); by
        default its traceback is printed.
    """

    def __init__(self, on_error: Callable[[BaseException], None] | None = None) -> None:
        self._on_error = on_error
        self._cv = threading.Condition()
        self._job: tuple[int, Callable[[int], None], Callable[[], None] | None] | None = None
        self.seq = 0
        self._thread = threading.Thread(target=self._run, name="tdeadrc-ui-worker",
                                        daemon=True)
        self._thread.start()

    def submit(self, fn: Callable[[int], None],
               dropped: Callable[[], None] | None = None) -> int:
        """Run ``fn(seq)`` next, replacing the job still waiting (whose ``dropped`` callback,
        if it had one, is then called in this thread); returns ``seq``."""
        with self._cv:
            self.seq += 1
            overtaken, self._job = self._job, (self.seq, fn, dropped)
            self._cv.notify()
            seq = self.seq
        if overtaken is not None and overtaken[2] is not None:
            overtaken[2]()
        return seq

    def stale(self, seq: int) -> bool:
        """A newer job has been submitted since ``seq``."""
        return seq != self.seq

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._job is None:
                    self._cv.wait()
                seq, fn, _ = self._job
                self._job = None
            try:
                fn(seq)
            except Exception as e:  # noqa: BLE001  (the server survives; the page shows it)
                if self._on_error is None:
                    traceback.print_exc()
                else:
                    try:
                        self._on_error(e)
                    except Exception:  # noqa: BLE001  (reporting must not end the thread)
                        traceback.print_exc()


__all__ = ["NewestWorker"]
