"""The tuner's newest-job worker: overtaken jobs are dropped, never queued, and a job
with a ``dropped`` callback says it was (a button's action must not vanish unseen)."""

import threading

from tdeadrc.ui.worker import NewestWorker


def test_a_waiting_job_is_replaced_and_its_dropped_callback_called():
    w = NewestWorker()
    release, started = threading.Event(), threading.Event()
    ran: list[str] = []
    dropped: list[str] = []

    def blocker(seq):
        started.set()
        release.wait(10)
        ran.append("blocker")

    w.submit(blocker)
    assert started.wait(10)
    # two jobs submitted while the first runs: only the newest runs
    w.submit(lambda seq: ran.append("action"), dropped=lambda: dropped.append("action"))
    done = threading.Event()
    last = w.submit(lambda seq: (ran.append(f"newest {seq}"), done.set()))
    release.set()
    assert done.wait(10)
    assert ran == ["blocker", f"newest {last}"]
    assert dropped == ["action"]
    assert w.stale(last - 1) and not w.stale(last)


def test_a_job_that_started_is_not_reported_dropped():
    w = NewestWorker()
    release, started = threading.Event(), threading.Event()
    dropped: list[int] = []

    def action(seq):
        started.set()
        release.wait(10)

    w.submit(action, dropped=lambda: dropped.append(1))
    assert started.wait(10)
    done = threading.Event()
    w.submit(lambda seq: done.set())
    release.set()
    assert done.wait(10)
    assert dropped == []
