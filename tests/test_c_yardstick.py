"""The C yardstick (benchmarks/c_yardstick/loop44.c) reproduces the numba kernel bit for bit.

The benchmark ``benchmarks/bench_c_yardstick.py`` times the two against each other; its
numbers only mean something while the C loop computes exactly what the kernel computes,
so any change to the kernel's arithmetic for the Section 4.4 TDE-PESO-ADRC configuration
shows up here.  Short runs keep the test cheap: a 2 s run with the realisation switch and
the output-delay change moved to 1 s exercises every block (the scenario refuses a switch
after ``t_final``), and 21 s runs cover the scenario's own switch at 20 s.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from tdeadrc.sim import loop
from tdeadrc.sim.build import CompiledRun

BENCH = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_c_yardstick.py"

#: 2 s of Section 4.4 with its perturbation (and the 100 -> 120 sample delay) at 1 s
SHORT = ["simulation.t_final=2.0", "plant.switches.0.t=1.0", "plant.delay_schedule.0.t=1.0",
         "metrics.overshoot_windows.overshoot_20_22=[1.0, 2.0]"]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_c_yardstick", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def cloop(bench, tmp_path_factory):
    if bench.compiler() is None:
        pytest.skip("no C compiler: neither $CC nor cc found on the PATH")
    flags, exact = bench.VARIANTS["O2"]
    assert exact
    return bench.CLoop(bench.build_library(flags, tmp_path_factory.mktemp("cyard")))


@pytest.mark.parametrize("overrides", [
    SHORT,
    SHORT + ["hysteresis.method=euler"],
    ["simulation.t_final=21.0"],
], ids=["2s", "2s-euler", "21s"])
def test_c_loop_matches_kernel_exactly(bench, cloop, overrides):
    run = bench.load_run(overrides)
    eff_nb, eff_c = np.zeros(loop.NEFF), np.full(loop.NEFF, np.nan)
    done_nb, y_nb = bench.numba_run(run, eff=eff_nb)
    done_c, y_c = cloop.run(run, eff=eff_c)
    assert done_nb == done_c == run.n_steps
    # bit-identical, not merely close: same operations in the same order, no FMA
    assert np.array_equal(y_c, y_nb), f"max |dy| = {np.max(np.abs(y_c - y_nb)):.3e}"
    # the C loop does the kernel's per-step work, control-effort indices included
    assert np.array_equal(eff_c, eff_nb) and eff_nb[0] > 0 and eff_nb[1] > 0
    # the switch is inside the run (otherwise the segment logic went untested)
    assert run.plant.start.shape == (2,) and 0 < run.plant.start[1] < run.n_steps
    assert run.plant.n_out.tolist() == [100, 120]


def test_c_loop_stops_where_the_kernel_stops(bench, cloop):
    # a tiny divergence bound: both loops must report the same first offending step
    run = bench.load_run(SHORT)
    fp = run.fp.copy()
    fp[loop.F_BOUND] = 0.5
    run = CompiledRun(**{**run.__dict__, "fp": fp})
    done_nb, y_nb = bench.numba_run(run)
    done_c, y_c = cloop.run(run)
    assert 0 < done_nb < run.n_steps
    assert done_c == done_nb
    assert np.array_equal(y_c[:done_c], y_nb[:done_nb])


def test_c_batch_threads_match_single_kernel_runs(bench, cloop):
    run = bench.load_run(SHORT)
    etas = np.array([0.001, 0.0011, 0.0012, 0.0013])
    done, y_last = cloop.many(run, etas, threads=2)
    for i, eta in enumerate(etas):
        fp = run.fp.copy()
        fp[loop.F_ETA] = eta
        eff = np.zeros(loop.NEFF)
        d, y = bench.numba_run(CompiledRun(**{**run.__dict__, "fp": fp}), eff=eff)
        assert done[i] == d
        assert y_last[i] == y[d - 1]
        assert np.array_equal(cloop.eff[i], eff)


def test_c_loop_refuses_other_structures(bench, cloop):
    import tdeadrc
    from tdeadrc.sim.build import compile_run

    scn = tdeadrc.load_scenario("paper-4.4", overrides=SHORT)
    with pytest.raises(ValueError, match="does not transcribe"):
        cloop.run(compile_run(scn, scn.controller("ADRC-DI")))



# ---- the C transcription of the indices and the status (indices.c) -----------------------

def _package_indices(y, ref, dt, ms, windows):
    from tdeadrc.sim.metrics import BASE_METRICS, metric_vector

    out = np.full(len(BASE_METRICS) + windows.shape[0], -1.0)
    metric_vector(y, ref, dt, ms, np.ascontiguousarray(windows, dtype=float), out)
    return out


@pytest.mark.parametrize("overrides", [SHORT, ["simulation.t_final=21.0"]], ids=["2s", "21s"])
def test_c_indices_and_status_match_the_package_on_runs(bench, cloop, overrides):
    from tdeadrc.sim.status import classify_run

    run = bench.load_run(overrides)
    d, y = bench.numba_run(run)
    ours = cloop.indices(y, run.ref, run.dt, run.metric_settings, run.windows)
    ref = _package_indices(y, run.ref, run.dt, run.metric_settings, run.windows)
    assert np.array_equal(ours, ref, equal_nan=True)
    # every index a number but the settling time: both runs end just after the perturbation
    # and are out of the band (the settled branch is exercised by the synthetic signals)
    assert np.isfinite(np.delete(ref, 4)).all() and np.isnan(ref[4])
    assert cloop.classify(y, d, run.n_steps, run.dt, run.status_settings) == \
        tuple(classify_run(y, d, run.n_steps, run.dt, run.status_settings))


def _signals(dt, n):
    t = np.arange(n) * dt
    yield "step response", 1.0 - np.exp(-t) * np.cos(3 * t)
    yield "downward step", -(1.0 - np.exp(-2 * t))
    yield "growing oscillation", 1.0 + 0.01 * np.exp(0.3 * t) * np.sin(5 * t)
    yield "decaying wide oscillation", 1.0 + 3.0 * np.exp(-0.01 * t) * np.sin(2 * t)
    yield "limit cycle", 1.0 + 0.2 * np.sin(4 * t)
    yield "never reaches", 0.05 * (1.0 - np.exp(-t))
    yield "creeps up to the set point", 1.0 - 0.015 * np.exp(-0.01 * t)
    yield "at rest", np.full(n, 1.0)
    yield "noise", np.random.default_rng(7).normal(1.0, 0.3, n)


def test_c_indices_and_status_match_the_package_on_every_branch(cloop):
    # synthetic outputs that take every branch of the indices (not reached, not settled,
    # downward step, empty window) and of the classifier (rest, settled, growing, decaying,
    # oscillating), judged by the package and by the C transcription
    from tdeadrc.sim import metrics as M
    from tdeadrc.sim import status as S

    dt, n = 0.01, 2001
    windows = np.array([[5.0, 10.0, M.W_OVERSHOOT], [2.0, 7.5, M.W_ITAE],
                        [0.0, 20.0, M.W_IAE], [19.0, 30.0, M.W_ISE], [40.0, 50.0, M.W_ISE]])
    codes = set()
    for name, y in _signals(dt, n):
        final = -1.0 if name == "downward step" else 1.0
        ref = np.full(n + 5, final)
        for move, to_last in ((1.0, 0.0), (1.0, 1.0), (0.0, 0.0)):
            ms = np.zeros(M.NM)
            ms[[M.M_HORIZON, M.M_FINAL, M.M_BAND, M.M_SETTLE_FROM, M.M_RISE_LOW,
                M.M_RISE_HIGH, M.M_SETTLE_TO_FINAL, M.M_SS_T0, M.M_SS_T1,
                M.M_SINGLE_MOVE]] = [15.0, final, 0.02, 1.0, 0.1, 0.9, to_last, 18.0, 20.0,
                                     move]
            ours = cloop.indices(y, ref, dt, ms, windows)
            want = _package_indices(y, ref, dt, ms, windows)
            assert np.array_equal(ours, want, equal_nan=True), (name, move, to_last)
        for done in (n, n // 3):
            ss = S.settings_vector(abs(final), **S.DEFAULTS)
            got = cloop.classify(y, done, n, dt, ss)
            assert got == tuple(S.classify_run(y, done, n, dt, ss)), name
            codes.add(got[0])
    assert codes == {S.CONVERGED, S.OSCILLATING, S.DIVERGED}


def test_c_batch_with_indices_matches_the_numba_batch(bench, cloop):
    import tdeadrc

    run = bench.load_run(SHORT)
    scn = tdeadrc.load_scenario("paper-4.4", overrides=SHORT)
    etas = np.array([0.001, 0.0011, 0.0012, 0.0013, 0.0014])
    res = tdeadrc.simulate_batch(scn, {"eta": etas}, controller="TDE-PESO-ADRC",
                                 keep="none", threads=2)
    for schedule in ("halves", "next"):
        cloop.many(run, etas, threads=2, schedule=schedule, indices=True)
        w = cloop.metrics.shape[1]
        assert np.array_equal(cloop.metrics, res.metrics[:, :w], equal_nan=True), schedule
        assert np.array_equal(cloop.status[:, 0], res.status), schedule
