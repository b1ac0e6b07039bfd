"""Margins, delay margin and Nyquist count against python-control and closed forms."""

import math

import control
import numpy as np
import pytest

from tdeadrc.analysis.margins import MarginError, allmargin

H1, C = 1.0831, 0.7645
KP, KD = 1.0 / H1**2, 2.0 * C / H1
PD_LOOP = control.tf([KD, KP], [1.0]) * control.tf([2.0], [1.0, 3.0, 2.0])


def _ctrl(sys):
    gm, pm, _, wpc, wgc, _ = control.stability_margins(sys)
    return gm, pm, wpc, wgc


@pytest.mark.parametrize("sys", [
    PD_LOOP,
    control.tf([4.0], [1.0, 2.0, 3.0, 1.0]),
    control.tf([10.0], [1.0, 1.0, 1.0, 0.0]),
    control.tf([1.0, 2.0], [1.0, 0.5, 4.0, 0.0]),
    control.tf([2.0], [1.0, -1.0]),
])
def test_rational_loops_match_python_control(sys):
    m = allmargin(sys)
    gm, pm, wpc, wgc = _ctrl(sys)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-9, abs=1e-9)
    assert m.gain_crossover_rad_s == pytest.approx(wgc, rel=1e-9)
    if math.isinf(gm):
        assert math.isinf(m.gain_margin_db)
    else:
        assert m.gain_margin_db == pytest.approx(20 * math.log10(gm), rel=1e-9, abs=1e-9)
        assert m.phase_crossover_rad_s == pytest.approx(wpc, rel=1e-9, abs=1e-12)
    cl = control.feedback(sys, 1)
    assert m.closed_loop_stable == bool(np.all(np.real(cl.poles()) < 0))
    assert m.closed_loop_unstable_poles == int(np.sum(np.real(cl.poles()) > 0))


def test_pd_loop_values():
    m = allmargin(PD_LOOP)
    assert m.open_loop_unstable_poles == 0 and m.nyquist_encirclements == 0
    assert m.delay_margin_s == pytest.approx(math.radians(m.phase_margin_deg)
                                             / m.gain_crossover_rad_s, rel=1e-12)


def _delayed(sys, tau):
    return lambda w: sys(1j * w) * np.exp(-1j * w * tau)


@pytest.mark.parametrize("tau", [0.05, 0.1, 0.3])
def test_pure_delay_shifts_delay_margin_exactly(tau):
    m0 = allmargin(PD_LOOP)
    m = allmargin(_delayed(PD_LOOP, tau), open_loop_unstable_poles=0, omega_max=1e4)
    # |L| is untouched by a delay: same gain crossover; the phase there drops by ω_c τ
    assert m.gain_crossover_rad_s == pytest.approx(m0.gain_crossover_rad_s, rel=1e-10)
    assert m.phase_margin_deg == pytest.approx(
        m0.phase_margin_deg - math.degrees(m0.gain_crossover_rad_s * tau), abs=1e-8)
    assert m.delay_margin_s == pytest.approx(m0.delay_margin_s - tau, abs=1e-10)
    assert m.closed_loop_stable


def test_pade_converges_to_exact_delay():
    tau = 0.3
    exact = allmargin(_delayed(PD_LOOP, tau), open_loop_unstable_poles=0)
    errors = []
    for n in (1, 2, 4, 6, 8):
        num, den = control.pade(tau, n)
        _, pm, _, wgc = _ctrl(PD_LOOP * control.tf(num, den))
        dm = math.radians(pm) / wgc
        errors.append(abs(dm - exact.delay_margin_s))
    # monotone until both are at the floor of double precision (~1e-15 s here)
    floor = 1e-13
    assert all(b <= a * 1.0001 or max(a, b) < floor for a, b in zip(errors, errors[1:]))
    assert errors[-1] < 1e-8 < errors[0]


def test_integrator_delay_margin():
    m = allmargin(control.tf([1.0], [1.0, 0.0]))
    assert m.poles_at_origin == 1
    assert m.gain_crossover_rad_s == pytest.approx(1.0, rel=1e-12)
    assert m.phase_margin_deg == pytest.approx(90.0, abs=1e-9)
    assert m.delay_margin_s == pytest.approx(math.pi / 2, rel=1e-12)
    assert m.closed_loop_stable


@pytest.mark.parametrize("K,tau", [(1.0, 0.5), (2.0, 0.7), (2.0, 0.9)])
def test_integrator_with_delay_closed_form(K, tau):
    L = lambda w: K / (1j * w) * np.exp(-1j * w * tau)  # noqa: E731
    m = allmargin(L, open_loop_unstable_poles=0, poles_at_origin=1, omega_min=1e-5,
                  omega_max=1e3)
    assert m.gain_crossover_rad_s == pytest.approx(K, rel=1e-10)
    dm = math.pi / (2 * K) - tau
    # an already unstable loop: the smallest delay that puts the crossover on −1 again,
    # which is no delay margin
    assert m.delay_margins_s[0] == pytest.approx(dm if dm > 0 else dm + 2 * math.pi / K,
                                                 abs=1e-9)
    if dm > 0:
        assert m.delay_margin_s == pytest.approx(dm, abs=1e-9)
    else:
        assert m.delay_margin_s is None and m.delay_margin_rad_s is None
    wp = math.pi / (2 * tau)
    assert m.phase_crossovers[0] == pytest.approx(wp, rel=1e-9)
    assert m.gain_margins_db[0] == pytest.approx(-20 * math.log10(K / wp), abs=1e-8)
    # K e^{-τs}/s is closed-loop stable exactly when K τ < π/2
    assert m.closed_loop_stable == (K * tau < math.pi / 2)
    if K * tau > math.pi / 2:
        assert m.nyquist_encirclements == 2


@pytest.mark.parametrize("K,T,tau", [(2.0, 1.0, 0.2), (5.0, 0.5, 0.1), (3.0, 2.0, 1.5)])
def test_first_order_lag_with_delay_closed_form(K, T, tau):
    L = lambda w: K / (1j * w * T + 1.0) * np.exp(-1j * w * tau)  # noqa: E731
    m = allmargin(L, open_loop_unstable_poles=0, omega_max=1e4)
    wc = math.sqrt(K**2 - 1.0) / T
    dm = (math.pi - math.atan(wc * T)) / wc - tau
    assert m.gain_crossover_rad_s == pytest.approx(wc, rel=1e-10)
    assert m.delay_margins_s[0] == pytest.approx(dm if dm > 0 else dm + 2 * math.pi / wc,
                                                 abs=1e-9)
    assert m.closed_loop_stable == (dm > 0)
    assert m.delay_margin_s == (pytest.approx(dm, abs=1e-9) if dm > 0 else None)


def test_open_loop_unstable_needs_encirclement():
    assert allmargin(control.tf([2.0], [1.0, -1.0])).closed_loop_stable  # N = −1, P = 1
    weak = allmargin(control.tf([0.5], [1.0, -1.0]))
    assert weak.open_loop_unstable_poles == 1 and weak.nyquist_encirclements == 0
    assert weak.closed_loop_stable is False


@pytest.mark.filterwarnings("ignore:stability_margins")
def test_discrete_loop_matches_python_control():
    sys = control.c2d(PD_LOOP * control.tf([1.0], [0.05, 1.0]), 0.01)
    m = allmargin(sys)
    gm, pm, wpc, wgc = _ctrl(sys)
    assert m.dt == 0.01
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-7)
    assert m.gain_crossover_rad_s == pytest.approx(wgc, rel=1e-7)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(gm), rel=1e-7)
    assert m.closed_loop_stable


def test_callable_needs_pole_count_and_json_has_no_nan():
    with pytest.raises(MarginError, match="open_loop_unstable_poles"):
        allmargin(lambda w: 1.0 / (1j * w + 1.0))
    d = allmargin(PD_LOOP).to_dict()
    assert d["gain_margin_db"] is None and d["phase_crossover_rad_s"] is None
    import json
    json.dumps(d, allow_nan=False)


# ---- frequency data (control.FRD) --------------------------------------------------------
FRD_W = np.geomspace(1e-2, 1e2, 400)


@pytest.mark.parametrize("sys,P", [
    (control.tf([4.0], [1.0, 2.0, 3.0, 1.0]), 0),
    (control.tf([1.0, 2.0], [1.0, 0.5, 4.0, 1.0]), 0),
    (control.tf([2.0], [1.0, -1.0]) * control.tf([1.0], [0.1, 1.0]), 1),
])
def test_frd_matches_python_control(sys, P):
    frd = control.FRD(sys, FRD_W)
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(frd)
    m = allmargin(frd)
    assert m.omega_range == (FRD_W[0], FRD_W[-1])
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-9)
    assert m.gain_crossover_rad_s == pytest.approx(wgc, rel=1e-9)
    if math.isinf(gm):
        assert math.isinf(m.gain_margin_db)
    else:
        assert m.gain_margin_db == pytest.approx(20 * math.log10(gm), rel=1e-9)
        assert m.phase_crossover_rad_s == pytest.approx(wpc, rel=1e-9)
    assert m.stability_margin == pytest.approx(sm, rel=1e-9)
    assert m.stability_margin_rad_s == pytest.approx(wms, rel=1e-6)
    # no poles in frequency data: no verdict, and it says why
    assert m.open_loop_unstable_poles is None and m.closed_loop_stable is None
    assert "open_loop_unstable_poles" in m.verdict_reason
    d = m.to_dict()
    assert d["closed_loop_stable"] is None and d["verdict_reason"]
    import json
    json.dumps(d, allow_nan=False)
    # with P given, the verdict is that of the closed-loop poles
    mp = allmargin(frd, open_loop_unstable_poles=P)
    assert mp.verdict_reason is None
    assert mp.closed_loop_stable == bool(np.all(control.feedback(sys, 1).poles().real < 0))


def test_frd_range_stays_inside_the_data():
    frd = control.FRD(control.tf([4.0], [1.0, 2.0, 3.0, 1.0]), FRD_W)
    with pytest.raises(MarginError, match="frequency data"):
        allmargin(frd, omega_max=1e3)
    m = allmargin(frd, omega_min=0.1, omega_max=10.0)
    assert m.omega_range == (0.1, 10.0)


# ---- poles on the stability boundary: one classification -----------------------------------
def _cl_unstable(sys):
    p = np.asarray(control.feedback(sys, 1).poles())
    return int(np.sum(np.abs(p) > 1.0)) if sys.isdtime(strict=True) else \
        int(np.sum(p.real > 0.0))


@pytest.mark.filterwarnings("ignore:stability_margins")
@pytest.mark.parametrize("base,dt", [
    (control.tf([1.0], [1.0, 1.0, 0.0]), 0.1),
    (control.tf([1.0, 2.0], [1.0, 3.0, 2.0, 0.0]), 0.1),     # c2d puts a pole at 1 + 1.2e-13
    (control.tf([1.0, 2.0], [1.0, 3.0, 2.0, 0.0]), 0.01),    # ... and one at 1 − 3.4e-12
    (control.tf([1.0, 2.0], [1.0, 3.0, 2.0, 0.0]), None),
])
@pytest.mark.parametrize("K", [1e-4, 0.05, 1.0, 5.0, 40.0])
def test_integrator_loops_keep_their_verdict(base, dt, K):
    sys = K * (base if dt is None else control.c2d(base, dt))
    m = allmargin(sys)
    assert m.poles_at_origin == 1
    assert m.closed_loop_stable is not None, m.notes
    assert m.closed_loop_unstable_poles == _cl_unstable(sys)


def test_boundary_classes_share_one_tolerance():
    from tdeadrc.analysis.margins import BOUNDARY_TOL, boundary_classes, lti_pole_counts

    z = np.array([1 + 1e-13, 1 - 3e-12, 1.5, 0.5, -1.0 + 1e-12, 1j])
    unstable, at, on = boundary_classes(z, sampled=True)
    assert at.tolist() == [True, True, False, False, False, False]
    assert unstable.tolist() == [False, False, True, False, False, False]
    assert on.tolist() == [False, False, False, False, True, True]
    s = np.array([1e-12, -1.0, 2.0, 1e-12 + 3j, -5e-10 * 4.0])
    unstable, at, on = boundary_classes(s)   # tolerance relative to max|s| = 3
    assert at.tolist() == [True, False, False, False, True]
    assert on.tolist() == [False, False, False, True, False]
    assert unstable.tolist() == [False, False, True, False, False]
    assert BOUNDARY_TOL == 1e-9
    with pytest.raises(MarginError, match="unit circle"):
        lti_pole_counts(control.tf([1.0], [1.0, 0.0, 1.0], 0.1))
    with pytest.raises(MarginError, match="imaginary axis"):
        allmargin(control.tf([1.0], [1.0, 0.0, 1.0]))


# ---- no delay margin for an unstable closed loop ------------------------------------------
def test_unstable_closed_loop_has_no_delay_margin():
    sys = control.tf([10.0], [1.0, 1.0, 1.0, 0.0])   # s³ + s² + s + 10: unstable (Routh)
    assert _cl_unstable(sys) == 2
    m = allmargin(sys)
    assert m.closed_loop_stable is False
    assert m.delay_margin_s is None and m.delay_margin_rad_s is None
    # the phase margin is still python-control's (same convention, negative here)
    _, pm, _, _ = _ctrl(sys)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-9) and pm < 0
    d = m.to_dict()
    assert d["delay_margin_s"] is None and d["delay_margin_crossover_rad_s"] is None
    assert d["all_delay_margins_s"] == [None] * len(m.gain_crossovers)
    assert allmargin(PD_LOOP).delay_margin_s > 0   # a stable loop keeps its number


def test_cli_prints_no_delay_margin_for_an_unstable_loop(capsys):
    import json

    from tdeadrc import cli

    argv = ["margins", "paper-4.2", "--controller", "TDE-PESO-ADRC"]
    assert cli.main(argv) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "TDE-PESO-ADRC:" in x)
    assert "closed loop UNSTABLE" in line
    assert "delay margin none (closed loop unstable)" in line
    assert cli.main(argv + ["--json"]) == 0
    c = json.loads(capsys.readouterr().out)["controllers"][0]
    assert c["closed_loop_stable"] is False and c["delay_margin_s"] is None


# ---- stability margin: refined, not the grid minimum ---------------------------------------
@pytest.mark.filterwarnings("ignore:stability_margins")
@pytest.mark.parametrize("sys", [
    control.tf([2.6], [1.0, 3.0, 2.0]),
    control.tf([4.0], [1.0, 2.0, 3.0, 1.0]),
    control.tf([1.0, 2.0], [1.0, 0.5, 4.0, 0.0]),
    control.tf([0.5], [1.0, 3.0, 2.0, 0.0]),
    control.tf([5.0, 5.0], [1.0, 6.0, 0.0]) * control.tf([1.0], [0.1, 1.0]),
    control.c2d(control.tf([0.5], [1.0, 3.0, 2.0, 0.0]), 0.05),
])
def test_stability_margin_matches_python_control(sys):
    _, _, sm, _, _, wms = control.stability_margins(sys)
    m = allmargin(sys)
    assert m.stability_margin == pytest.approx(sm, rel=1e-9)
    # |1 + L| is flat at its minimum: its place is known to about sqrt(eps)
    assert m.stability_margin_rad_s == pytest.approx(wms, rel=1e-6)


# ---- phase crossovers at any gain ----------------------------------------------------------
def test_phase_crossovers_at_small_gain_closed_form():
    # K e^{-jωτ}/(jω): ∠L = −π/2 − ωτ reaches −π − 2πn at ω_n = (π/2 + 2πn)/τ, |L| = K/ω_n
    K, tau, w_hi = 1e-4, 1.0, 1e3
    m = allmargin(lambda w: K / (1j * w) * np.exp(-1j * w * tau), open_loop_unstable_poles=0,
                  poles_at_origin=1, omega_min=1e-8, omega_max=w_hi)
    wn = (math.pi / 2 + 2 * math.pi * np.arange(200)) / tau
    wn = wn[wn <= w_hi]
    assert m.phase_crossovers.size == wn.size == 159
    np.testing.assert_allclose(m.phase_crossovers, wn, rtol=1e-10)
    np.testing.assert_allclose(m.gain_margins_db, -20 * np.log10(K / wn), rtol=1e-10)
    assert m.closed_loop_stable                                   # K τ < π/2
    # and a rational loop: k/(s(s+1)(s+2)) crosses −180° at √2 with |L| = k/6
    k = 1e-5
    r = allmargin(control.tf([k], [1.0, 3.0, 2.0, 0.0]))
    assert r.phase_crossovers.tolist() == [pytest.approx(math.sqrt(2), rel=1e-12)]
    assert r.gain_margin_db == pytest.approx(20 * math.log10(6 / k), rel=1e-12)


def test_lockstep_bounded_minima_are_scipys_bit_for_bit():
    # the stability margin's minimisations run together as coroutines; each must take
    # SciPy's bounded Brent steps exactly (parabolic and golden ones, both stopping rules)
    from scipy.optimize import minimize_scalar

    from tdeadrc.analysis.nyquist import _bounded_minima

    funcs = [lambda x: (x - 0.3) ** 2, lambda x: np.cos(3.0 * x) + 0.1 * x,
             lambda x: np.abs(x - 1.7) + 0.01 * x * x, lambda x: np.exp(-x) * np.sin(5 * x),
             lambda x: np.abs(1.0 + 2.0 * np.exp(-1j * x) / (1j * x + 0.5))]
    bounds = [(-1.0, 2.0), (0.1, 4.0), (1.0, 3.0), (0.0, 1.5), (0.5, 9.0), (2.0, 2.0 + 1e-9)]
    for f in funcs:
        for maxiter in (500, 7):
            tols = [1e-14 * hi for _, hi in bounds]
            ours = _bounded_minima(lambda x: np.array([float(f(v)) for v in x]), bounds,
                                   tols, maxiter)
            for (lo, hi), tol, (x, fx) in zip(bounds, tols, ours):
                ref = minimize_scalar(lambda v: float(f(v)), bounds=(lo, hi), method="bounded",
                                      options={"xatol": tol, "maxiter": maxiter})
                assert x == ref.x and fx == ref.fun, (lo, hi, maxiter)


def test_pooled_bisection_is_plain_bisection_bit_for_bit():
    # the margins' root search pools the brackets of two functions into one evaluation per
    # step and fetches the next step's two candidate midpoints ahead; the roots must be
    # those of plain bisection on each bracket alone, written out here
    from tdeadrc.analysis.nyquist import _bisect_shared

    tau = 0.37

    def fun(w):
        w = np.asarray(w, float)
        return 3.0 * np.exp(-1j * w * tau) / (1j * w + 1.0) ** 2

    def logmag(v):
        return np.log(np.abs(v))

    def negarg(v):
        return np.angle(-v)

    def plain(g, lo, hi):
        g_lo = g(fun([lo]))[0]
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            if not (lo < mid < hi):
                break
            g_mid = g(fun([mid]))[0]
            if g_mid == 0.0:
                lo = hi = mid
            elif np.sign(g_mid) == np.sign(g_lo):
                lo, g_lo = mid, g_mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    w = np.geomspace(0.01, 200.0, 900)
    L = fun(w)
    sets = []
    for g in (logmag, negarg):
        v = g(L)
        i = np.flatnonzero((np.sign(v[1:]) != np.sign(v[:-1]))
                           & (np.abs(np.diff(v)) < 3.0))  # not the phase wrap of ±π
        sets.append((g, w[i], w[i + 1], v[i]))
    assert sets[0][1].size == 1 and sets[1][1].size >= 10   # one gain, many phase crossings
    got = _bisect_shared(fun, sets)
    for (g, lo, hi, _), roots in zip(sets, got):
        want = np.array([plain(g, a, b) for a, b in zip(lo, hi)])
        assert np.array_equal(roots, want)
    # an empty set and no sets at all
    assert [r.size for r in _bisect_shared(fun, [(logmag, w[:0], w[:0], w[:0])])] == [0]
    assert _bisect_shared(fun, []) == []
