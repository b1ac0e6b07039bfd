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


def _first_step(scn, name):
    """The first step of the page's analysis: the report without its wall times, and the
    loop's frequency response."""
    from tdeadrc.ui.session import Design

    an = next(Design.analyse_stages(scn, name))
    rep = {k: v for k, v in an.report.items() if k != "seconds"}
    return rep, an.loop


def test_a_simulation_beside_an_analysis_leaves_both_bit_identical():
    # the page simulates a change while the analysis thread computes the margins of the
    # same change (the simulation takes no compute lock); both must give, bit for bit,
    # what they give alone.  The thread switch interval is made short so that the two
    # threads interleave inside the numerical libraries many times per call.
    import sys

    import numpy as np

    from tdeadrc import load_scenario, simulate

    scn = load_scenario("plant-pendulum")
    name = "LADRC"
    ref_sim = simulate(scn, name, record=True).signals
    ref_rep, ref_loop = _first_step(scn, name)
    rounds = 4
    sims, steps, errors = [], [], []
    analysing = threading.Event()
    analysing.set()

    def run(fn, out):
        # the analyses run `rounds` times; the simulations as long as they do (at least
        # `rounds` times), so that every analysis has simulations beside it
        try:
            while len(out) < rounds or (out is sims and analysing.is_set()
                                         and len(out) < 500):
                out.append(fn())
        except Exception as e:  # noqa: BLE001  (reported by the assertion below)
            errors.append(e)
        finally:
            if out is steps:
                analysing.clear()

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-5)
    try:
        ts = [threading.Thread(target=run, args=(lambda: simulate(scn, name, record=True)
                                                  .signals, sims)),
              threading.Thread(target=run, args=(lambda: _first_step(scn, name), steps))]
        for t in ts:
            t.start()
        for t in ts:
            t.join(120)
    finally:
        sys.setswitchinterval(old)
    assert not errors, errors
    assert len(steps) == rounds and len(sims) > rounds
    for sig in sims:
        assert sorted(sig) == sorted(ref_sim)
        assert all(np.array_equal(sig[k], ref_sim[k], equal_nan=True) for k in ref_sim)
    for rep, loop in steps:
        assert rep == ref_rep
        assert np.array_equal(loop, ref_loop)
