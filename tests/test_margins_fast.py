"""The fast margins (the plant delay's turn not followed where ``|L|`` is small, the pole count on
a coarser grid, bisection replayed from Brent's root) against the dense computation and
against outside references: closed forms of delayed integrators, python-control's
``stability_margins`` on a sampled loop whose delay is a power of ``z``, SciPy's ``brentq``."""

import math

import control
import numpy as np
import pytest
from scipy.optimize import brentq

import tdeadrc
from tdeadrc.analysis.freqresp import LinearLoop
from tdeadrc.analysis.margins import allmargin
from tdeadrc.analysis.nyquist import refine_grid, refine_intervals, refine_lazy
from tdeadrc.analysis.searches import _bisect_replayed, _bisect_shared, _brentq_lockstep

# the numbers reproduce's Section 4.7 and the tuner's summary show: bit for bit
SUMMARY = ("gain_margin_db", "phase_crossover_rad_s", "phase_margin_deg",
           "gain_crossover_rad_s", "delay_margin_s", "delay_margin_crossover_rad_s",
           "stability_margin", "stability_margin_rad_s", "nyquist_encirclements",
           "open_loop_unstable_poles", "poles_at_origin", "closed_loop_unstable_poles",
           "closed_loop_stable", "nyquist_reliable")
LISTS = ("all_gain_crossovers_rad_s", "all_phase_margins_deg", "all_delay_margins_s",
         "all_phase_crossovers_rad_s", "all_gain_margins_db")


def assert_same_margins(fast, dense):
    a, b = fast.to_dict(), dense.to_dict()
    for key in SUMMARY:
        assert a[key] == b[key], (key, a[key], b[key])
    for key in LISTS:
        x, y = a[key], b[key]
        assert len(x) == len(y), (key, x, y)
        for u, v in zip(x, y):
            if u is None or v is None:
                assert u is v, (key, u, v)
            else:
                # a few units in the last place: Brent's root against bisection's
                assert u == pytest.approx(v, rel=1e-12, abs=1e-12), (key, u, v)
    assert a["omega_range_rad_s"] == b["omega_range_rad_s"]
    # the gain crossovers come from the same brackets: bit for bit
    assert a["all_gain_crossovers_rad_s"] == b["all_gain_crossovers_rad_s"]
    assert a["all_phase_margins_deg"] == b["all_phase_margins_deg"]


LOOPS = [("paper-4.4", "TDE-PESO-ADRC"), ("paper-4.1", "ADRC-DI"), ("paper-4.1", "TDE-ADRC"),
         ("paper-4.1", "PESO-ADRC"), ("paper-4.1", "TDE-PESO-ADRC"),
         ("plant-pendulum", "LADRC"), ("plant-pendulum", "TDE-ADRC"),
         ("fopdt-benchmark", "SIMC-PI"), ("fopdt-benchmark", "SP-PI"),
         ("fopdt-benchmark", "TDE-LADRC"), ("motor-position", "SIMC-PID"),
         ("plant-two-tank", "LADRC")]


@pytest.mark.parametrize("mode", ["continuous", "discrete"])
@pytest.mark.parametrize("scenario,controller", LOOPS)
def test_fast_margins_are_the_dense_ones(scenario, controller, mode):
    ll = LinearLoop(tdeadrc.load_scenario(scenario), controller, mode)
    fast, dense = ll.margins(), ll.margins(fast=False)
    assert_same_margins(fast, dense)
    # it saves points only where the delay turns the phase of a small loop gain
    assert fast.n_points <= dense.n_points


def test_the_tuned_loops_evaluate_far_fewer_frequencies():
    ll = LinearLoop(tdeadrc.load_scenario("paper-4.4"), "TDE-PESO-ADRC", "discrete")
    seen = []
    loop = ll.loop
    ll.loop = lambda w, at="input": (seen.append(len(w)), loop(w, at))[1]
    counts = []
    for fast in (True, False):
        seen.clear()
        ll.margins(fast=fast)
        counts.append(sum(seen))
    assert counts[0] < 0.3 * counts[1]


def _delayed_integrator(K, tau):
    return lambda w: K * np.exp(-1j * w * tau) / (1j * w)


@pytest.mark.parametrize("K,tau", [(1.0, 0.1), (0.4, 0.3), (3.0, 0.02)])
def test_delayed_integrator_phase_crossovers_against_closed_form(K, tau):
    # L = K e^{-jωτ}/(jω): ∠L = −π/2 − ωτ crosses −π (mod 2π) at
    # ω_k = (π/2 + 2πk)/τ,
    # where |L| = K/ω_k: every gain margin 20 log10(ω_k/K), most of them where |L| < 0.5
    wmax = 1e3
    fun = _delayed_integrator(K, tau)
    fast = allmargin(fun, omega_max=wmax, open_loop_unstable_poles=0, poles_at_origin=1,
                     delay=tau, tail_check=False)
    dense = allmargin(fun, omega_max=wmax, open_loop_unstable_poles=0, poles_at_origin=1,
                      tail_check=False)
    assert_same_margins(fast, dense)
    wk = (math.pi / 2 + 2 * math.pi * np.arange(200)) / tau
    wk = wk[wk < wmax]
    np.testing.assert_allclose(fast.phase_crossovers, wk, rtol=1e-13)
    np.testing.assert_allclose(fast.gain_margins_db, 20 * np.log10(wk / K), rtol=1e-12,
                               atol=1e-12)
    assert fast.gain_crossover_rad_s == pytest.approx(K, rel=1e-14)
    assert fast.phase_margin_deg == pytest.approx(90.0 - math.degrees(K * tau), rel=1e-12)
    # the summary gain margin, from the first crossover (|L| < 0.5 there when K is
    # small), is the dense computation's bit for bit
    assert fast.gain_margin_db == dense.gain_margin_db
    assert fast.n_points < dense.n_points


@pytest.mark.parametrize("K", [10.0, 40.0, 80.0])
def test_unstable_delayed_integrator_counts_its_unstable_roots(K):
    # s + K e^{-sτ} = 0 gains a pair of right-half-plane roots each time Kτ passes
    # π/2 + 2πk (the root on the imaginary axis is at ω = K)
    tau = 0.2
    want = 2 * int(np.sum(math.pi / 2 + 2 * math.pi * np.arange(50) < K * tau))
    fun = _delayed_integrator(K, tau)
    fast = allmargin(fun, omega_max=1e4, open_loop_unstable_poles=0, poles_at_origin=1,
                     delay=tau)
    dense = allmargin(fun, omega_max=1e4, open_loop_unstable_poles=0, poles_at_origin=1)
    assert_same_margins(fast, dense)
    assert fast.closed_loop_unstable_poles == want > 0
    assert fast.closed_loop_stable is False and fast.delay_margin_s is None


@pytest.mark.parametrize("K,n", [(0.05, 10), (0.02, 40), (0.3, 3)])
def test_sampled_loop_with_a_sample_delay_against_python_control(K, n):
    # L(z) = K z^{-n} / (z − 1): rational in z, so python-control computes its margins;
    # the delay z^{-n} = e^{-jω n dt} is given to the fast path as τ = n dt
    dt = 0.01
    sys = control.tf([K], np.r_[1.0, -1.0, np.zeros(n)], dt)
    fun = lambda w: K * np.exp(-1j * w * dt * n) / (np.exp(1j * w * dt) - 1.0)  # noqa: E731
    fast = allmargin(fun, dt=dt, open_loop_unstable_poles=0, poles_at_origin=1,
                     delay=n * dt)
    dense = allmargin(fun, dt=dt, open_loop_unstable_poles=0, poles_at_origin=1)
    assert_same_margins(fast, dense)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(sys)
    assert fast.gain_margin_db == pytest.approx(20 * math.log10(gm), rel=1e-9)
    assert fast.phase_crossover_rad_s == pytest.approx(wpc, rel=1e-9)
    assert fast.phase_margin_deg == pytest.approx(pm, rel=1e-9)
    assert fast.gain_crossover_rad_s == pytest.approx(wgc, rel=1e-9)
    cl = control.feedback(sys, 1)
    assert fast.closed_loop_unstable_poles == int(np.sum(np.abs(cl.poles()) > 1))


def test_a_wrong_delay_costs_points_not_accuracy():
    K, tau = 0.5, 0.1
    fun = _delayed_integrator(K, tau)
    kw = dict(omega_max=500.0, open_loop_unstable_poles=0, poles_at_origin=1,
              tail_check=False)
    dense = allmargin(fun, **kw)
    for wrong in (0.02, 0.13, 1.0):
        assert_same_margins(allmargin(fun, delay=wrong, **kw), dense)


def test_lazy_intervals_are_intervals_of_the_full_refinement():
    ll = LinearLoop(tdeadrc.load_scenario("paper-4.4"), "TDE-PESO-ADRC", "discrete")
    grid = np.geomspace(1e-3, math.pi / ll.dt, 300)
    w_full, L_full = refine_grid(ll.loop, grid)
    w, L, lazy = refine_lazy(ll.loop, grid, ll.delays()["plant"])
    assert lazy.sum() > 50 and w.size < 0.5 * w_full.size
    # every point is a point of the full grid, with the same value
    pos = np.searchsorted(w_full, w)
    assert np.array_equal(w_full[pos], w) and np.array_equal(L_full[pos], L)
    # the intervals that are not lazy are whole intervals of the full grid
    exact = np.flatnonzero(~lazy)
    assert np.array_equal(pos[exact + 1] - pos[exact], np.ones(exact.size, int))
    # refining the lazy ones in full gives the full grid's points inside them
    inner, vals = refine_intervals(ll.loop, w, np.flatnonzero(lazy))
    merged = np.sort(np.concatenate([w, inner]))
    assert np.array_equal(merged, w_full)
    assert np.array_equal(np.concatenate([L, vals])[np.argsort(np.concatenate([w, inner]),
                                                               kind="stable")], L_full)
    # no lazy interval reaches |L| = 0.5 or holds a gain crossover
    assert np.all(np.abs(L[:-1][lazy]) < 0.5) and np.all(np.abs(L[1:][lazy]) < 0.5)


def test_refinement_without_a_delay_is_refine_grid():
    fun = _delayed_integrator(0.7, 0.05)
    grid = np.geomspace(1e-2, 1e3, 200)
    w, L, lazy = refine_lazy(fun, grid, 0.0)
    w2, L2 = refine_grid(fun, grid)
    assert np.array_equal(w, w2) and np.array_equal(L, L2) and not lazy.any()


def test_lockstep_brentq_is_scipys_bit_for_bit():
    fs = [lambda x: np.cos(x) - x, lambda x: x**3 - 2 * x - 5, lambda x: np.exp(x) - 10.0,
          lambda x: np.arctan(x - 0.3) * 1e-3, lambda x: np.sin(5 * x)]
    brackets = [(0.0, 1.0), (2.0, 3.0), (0.0, 5.0), (-3.0, 4.0), (0.5, 0.8)]
    lo = np.array([a for a, _ in brackets])
    hi = np.array([b for _, b in brackets])
    g = lambda x, i: np.array([float(fs[k](v)) for v, k in zip(x, i)])  # noqa: E731
    for rtol in (4 * np.finfo(float).eps, 1e-10):
        got = _brentq_lockstep(g, lo, hi, np.array([f(a) for f, (a, _) in zip(fs, brackets)]),
                               np.array([f(b) for f, (_, b) in zip(fs, brackets)]),
                               xtol=1e-300, rtol=rtol)
        want = [brentq(f, a, b, xtol=1e-300, rtol=rtol, maxiter=100)
                for f, (a, b) in zip(fs, brackets)]
        assert got.tolist() == want


def test_replayed_bisection_is_bisection_bit_for_bit():
    # phase and magnitude of a delayed lag; one bracket of sin(40 ω) holds several roots,
    # where the root given is not the one bisection finds: replayed, then bisected anew
    def fun(w):
        return 2.0 * np.exp(-1j * 0.3 * w) / (1j * w + 1.0)

    logmag = lambda v: np.log(np.abs(v))  # noqa: E731
    negarg = lambda v: np.angle(-v)  # noqa: E731
    lo_g, hi_g = np.array([1.5]), np.array([1.9])
    lo_p, hi_p = np.array([5.0, 25.0]), np.array([6.5, 27.0])
    near_g = [brentq(lambda x: logmag(fun(np.array([x])))[0], 1.5, 1.9, rtol=1e-15)]
    near_p = [brentq(lambda x: negarg(fun(np.array([x])))[0], a, b, rtol=1e-15)
              for a, b in zip(lo_p, hi_p)]
    calls = []

    def counted(w):
        calls.append(len(w))
        return fun(w)

    sets = [(logmag, lo_g, hi_g, logmag(fun(lo_g))), (negarg, lo_p, hi_p, negarg(fun(lo_p)))]
    want = _bisect_shared(fun, sets)
    got = _bisect_replayed(counted, [s + (n,) for s, n in zip(sets, [near_g, near_p])])
    assert [r.tolist() for r in got] == [r.tolist() for r in want]
    assert len(calls) <= 5
    # a wrong close root: the checked predictions send the bracket to plain bisection
    wrong = [np.array(near_g) * (1 + 1e-9), np.array(near_p)]
    got = _bisect_replayed(fun, [s + (n,) for s, n in zip(sets, wrong)])
    assert [r.tolist() for r in got] == [r.tolist() for r in want]
    # several roots in one bracket
    many = lambda v: np.sin(40.0 * np.real(v))  # noqa: E731
    ident = lambda w: w.astype(complex)  # noqa: E731
    s3 = [(many, np.array([0.1]), np.array([1.0]), many(ident(np.array([0.1]))))]
    want = _bisect_shared(ident, s3)
    for guess in (math.pi / 40 * 3, math.pi / 40 * 7, math.pi / 40 * 20):
        got = _bisect_replayed(ident, [s3[0] + (np.array([guess]),)])
        assert got[0].tolist() == want[0].tolist()


@pytest.mark.parametrize("scenario", ["paper-4.4", "plant-pendulum", "fopdt-benchmark",
                                      "motor-position", "study-delay-robustness"])
def test_controller_pole_count_on_the_coarse_grid_is_the_dense_one(scenario):
    scn = tdeadrc.load_scenario(scenario)
    for ctrl in scn.controllers:
        for mode in ("continuous", "discrete"):
            ll = LinearLoop(scn, ctrl, mode)
            assert ll.open_loop_poles() == ll.open_loop_poles(dense=True), (ctrl.name, mode)


def test_a_bad_delay_is_refused_naming_it():
    from tdeadrc.analysis.margins import MarginError

    fun = _delayed_integrator(1.0, 0.1)
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(MarginError, match="delay"):
            allmargin(fun, open_loop_unstable_poles=0, poles_at_origin=1, delay=bad)


def test_searches_run_together_see_what_they_see_alone():
    from tdeadrc.analysis.crossings import stability_margin, stability_margin_search
    from tdeadrc.analysis.searches import _drive, _replay_search

    ll = LinearLoop(tdeadrc.load_scenario("plant-pendulum"), "LADRC", "continuous")
    w = np.geomspace(1e-2, 3e3, 400)
    w, L = refine_grid(ll.loop, w)
    negarg = lambda v: np.angle(-v)  # noqa: E731
    i = np.flatnonzero((np.sign(L.imag[1:]) != np.sign(L.imag[:-1])) & (L.real[1:] < 0))
    near = [brentq(lambda x: negarg(ll.loop(np.array([x])))[0], w[k], w[k + 1],
                   rtol=1e-15) for k in i]
    sets = [(negarg, w[i], w[i + 1], negarg(L[i]), np.array(near))]
    calls = []

    def counted(x):
        calls.append(len(x))
        return ll.loop(x)

    together = _drive(counted, _replay_search(sets), stability_margin_search(w, L))
    n_together = len(calls)
    alone = [_bisect_replayed(ll.loop, sets), stability_margin(ll.loop, w, L)]
    assert [r.tolist() for r in together[0]] == [r.tolist() for r in alone[0]]
    assert together[1] == alone[1]
    calls.clear()
    _bisect_replayed(counted, sets)
    n_replay = len(calls)
    calls.clear()
    stability_margin(counted, w, L)
    assert n_together == max(n_replay, len(calls))
