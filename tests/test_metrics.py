"""Performance indices against closed forms of first- and second-order responses: ITAE, IAE,
ISE, rise and settling time, overshoot windows, the improvement index P_i."""

import math

import numpy as np
import pytest

from tdeadrc.sim.metrics import (
    iae,
    improvement,
    ise,
    itae,
    overshoot,
    rise_time,
    settling_time,
)

DT = 0.001
T = np.arange(0, 20 + DT / 2, DT)
REF = np.ones_like(T)


def test_itae_iae_ise_of_first_order_response():
    tau = 0.5
    y = 1 - np.exp(-T / tau)
    # ∫ t e^{-t/τ} dt = τ² (1 - e^{-T/τ}(1 + T/τ)), ∫ e^{-t/τ} = τ(1 - e^{-T/τ})
    assert itae(y, REF, DT, 0, 20) == pytest.approx(tau**2, rel=1e-6)
    assert iae(y, REF, DT, 0, 20) == pytest.approx(tau, rel=1e-6)
    # trapezoid error: -(dt²/12)(f'(T) - f'(0)) = (dt²/12)(2/τ) for f = e^{-2t/τ}
    assert ise(y, REF, DT, 0, 20) == pytest.approx(tau / 2 + DT**2 / 12 * 2 / tau, rel=1e-9)


def test_itae_window():
    y = np.zeros_like(T)  # |e| = 1: ∫_a^b t dt
    assert itae(y, REF, DT, 2.0, 4.0) == pytest.approx((16 - 4) / 2, rel=1e-12)


def test_rise_and_settling_of_first_order():
    tau = 0.5
    y = 1 - np.exp(-T / tau)
    assert rise_time(y, DT, 1.0, 0.1, 0.9) == pytest.approx(tau * math.log(9), abs=1e-6)
    assert settling_time(y, DT, 1.0, 0.02, 0.0) == pytest.approx(tau * math.log(50), abs=1e-6)


def test_overshoot_and_settling_of_second_order():
    zeta, wn = 0.3, 2.0
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    y = 1 - np.exp(-zeta * wn * T) / math.sqrt(1 - zeta**2) * np.sin(wd * T + phi)
    expected = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert overshoot(y, DT, 1.0, 0, 20) == pytest.approx(expected, rel=1e-4)
    ts = settling_time(y, DT, 1.0, 0.02, 0.0)
    # the last exit from the band happens at an extremum-bounded instant inside the envelope
    env = np.exp(-zeta * wn * ts) / math.sqrt(1 - zeta**2)
    assert env >= 0.02 * (1 - 1e-3)
    assert np.all(np.abs(y[T > ts + DT] - 1) <= 0.02)


def test_window_overshoot_and_negative_values():
    y = np.where(T < 10, 1.0, 1.05)
    y[(T > 1) & (T < 2)] = 1.3
    assert overshoot(y, DT, 1.0, 0, 3) == pytest.approx(30.0)
    assert overshoot(y, DT, 1.0, 5, 9) == pytest.approx(0.0)
    assert overshoot(y, DT, 1.0, 10, 12) == pytest.approx(5.0)
    # a response that stays short of the set point never reached it: no overshoot (nan),
    # not -50 %
    assert math.isnan(overshoot(0.5 * REF, DT, 1.0, 0, 20))


def test_overshoot_of_a_response_creeping_up_to_its_set_point_is_zero():
    # first order 1 - exp(-t/tau): its peak is the last sample, short of 1 by
    # exp(-20/tau).  Within the reach (the settling band, 2 % by default) it reached the set
    # point without overshooting: 0, not the -exp(-20/tau)*100 % the plain formula gives
    for tau in (1.0, 2.0, 5.0):                  # short by 2e-9, 4.5e-5, 1.8 %
        y = 1 - np.exp(-T / tau)
        assert 0 < 1 - y.max() <= 0.02
        assert overshoot(y, DT, 1.0, 0, 20) == 0.0
    y = 1 - np.exp(-T / 6.0)                     # short by 3.6 %: not reached
    assert 1 - y.max() > 0.02 and math.isnan(overshoot(y, DT, 1.0, 0, 20))
    assert overshoot(y, DT, 1.0, 0, 20, 0.05) == 0.0        # a 5 % band: reached
    # no reach at all: 5.8e-8 short is short
    assert math.isnan(overshoot(1 - np.exp(-T / 1.2), DT, 1.0, 0, 20, 0.0))
    # downward step: the same, mirrored
    assert overshoot(-(1 - np.exp(-T)), DT, -1.0, 0, 20) == 0.0


def test_downward_step():
    y = -(1 - np.exp(-T / 0.5))
    assert rise_time(y, DT, -1.0, 0.1, 0.9) == pytest.approx(0.5 * math.log(9), abs=1e-6)
    assert overshoot(-1.2 * np.ones_like(T), DT, -1.0, 0, 20) == pytest.approx(20.0)


def test_not_reached_and_not_settled_are_nan():
    y = 0.5 * (1 - np.exp(-T))
    assert math.isnan(rise_time(y, DT, 1.0, 0.1, 0.9))
    osc = 1 + 0.1 * np.sin(T)
    assert math.isnan(settling_time(osc, DT, 1.0, 0.02, 0.0))
    assert settling_time(REF, DT, 1.0, 0.02, 0.0) == 0.0


def test_rise_time_interpolates_between_samples():
    y = np.clip(T / 1.0, 0, 1)  # a ramp: 10 % at 0.1 s, 90 % at 0.9 s
    assert rise_time(y, DT, 1.0, 0.1, 0.9) == pytest.approx(0.8, abs=1e-9)


def test_improvement_index():
    assert improvement(0.6492, 0.4946) == pytest.approx(23.814, abs=1e-3)
    assert improvement(None, 1.0) is None and improvement(0.0, 1.0) is None


def _separate(y, ref, dt, horizon, final, band, settle_from, lo, hi, windows):
    return [itae(y, ref, dt, 0.0, horizon), iae(y, ref, dt, 0.0, horizon),
            ise(y, ref, dt, 0.0, horizon), rise_time(y, dt, final, lo, hi),
            settling_time(y, dt, final, band, settle_from),
            # steady-state error over [18, 20] s: mean |r - y| of the samples, by hand
            float(np.mean(np.abs(ref - y)[(np.arange(y.size) * dt >= 18.0 - 1e-9)]))] + \
        [overshoot(y, dt, final, a, b) if k == 0 else (itae, iae, ise)[int(k) - 1](y, ref, dt, a, b)
         for a, b, k in windows]


@pytest.mark.parametrize("case", range(6))
def test_fused_metric_vector_equals_the_separate_indices(case):
    from tdeadrc.sim.metrics import metric_vector

    rng = np.random.default_rng(case)
    zeta, wn = rng.uniform(0.1, 1.5), rng.uniform(0.5, 5)
    final = [1.0, -1.0, 2.5][case % 3]
    t = T
    y = final * (1 - np.exp(-zeta * wn * t) * np.cos(wn * np.sqrt(abs(1 - zeta**2)) * t))
    if case == 4:
        y = y + 0.05 * np.sin(3 * t)          # never settles
    if case == 5:
        y = 0.3 * y                            # never rises to 90 %
    ref = np.full_like(t, final)
    # (t0, t1, kind): overshoot windows, then windowed ITAE, IAE and ISE
    windows = np.array([[0.0, 3.0, 0], [10.0, 12.0, 0], [0.0, 20.0, 0],
                        [2.0, 7.5, 1], [2.0, 7.5, 2], [2.0, 7.5, 3]])
    out = np.empty(6 + len(windows))
    args = (DT, 15.0, final, 0.02, 0.5, 0.1, 0.9)
    # settings: ..., settle to final = 0, steady-state window [18, 20] s, a single move
    metric_vector(y, ref, DT, np.array(args[1:] + (0.0, 18.0, 20.0, 1.0)), windows, out)
    expected = _separate(y, ref, *args, windows)
    np.testing.assert_array_equal(out[:5], np.array(expected[:5]))
    assert out[5] == pytest.approx(expected[5], rel=1e-12)   # summation order may differ
    np.testing.assert_array_equal(out[6:], np.array(expected[6:]))


def test_settling_around_the_final_value():
    # the paper's control law leaves a small steady offset (about 1e-4), so with a tight
    # band the time to settle around the final value differs from that around the reference
    import tdeadrc

    scn = tdeadrc.load_scenario("paper-4.1", ["metrics.band=0.002"])
    base = tdeadrc.simulate(scn, "ADRC-DI").metrics["settling_time"]
    scn2 = tdeadrc.load_scenario("paper-4.1", ["metrics.band=0.002",
                                               "metrics.settling_reference=\"final_value\""])
    own = tdeadrc.simulate(scn2, "ADRC-DI").metrics["settling_time"]
    assert base is not None and own is not None and own != base
    from tdeadrc.sim.metrics import settling_time as st
    y = tdeadrc.simulate(scn2, "ADRC-DI").y
    assert own == pytest.approx(st(y, DT, y[-1], 0.002, 0.0))


def _np_trapezoid_indices(t, e, t0, t1):
    # independent transcription: the samples with t0 <= t <= t1, numpy's trapezoid rule
    sel = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    ts, es = t[sel], e[sel]
    trap = getattr(np, "trapezoid", None) or np.trapz
    return trap(ts * np.abs(es), ts), trap(np.abs(es), ts), trap(es**2, ts)


def test_windowed_integrals_match_numpy_trapezoid():
    from tdeadrc.sim.metrics import metric_vector

    y = 1 - np.exp(-T / 0.7) * np.cos(2.0 * T)
    ref = REF
    for t0, t1 in [(0.0, 20.0), (2.0, 7.5), (3.0004, 9.9996), (12.5, 12.502)]:
        windows = np.array([[t0, t1, 1], [t0, t1, 2], [t0, t1, 3]])
        out = np.empty(6 + 3)
        metric_vector(y, ref, DT, np.array([20.0, 1.0, 0.02, 0.0, 0.1, 0.9, 0.0, 18.0, 20.0,
                                            1.0]), windows, out)
        np.testing.assert_allclose(out[6:], _np_trapezoid_indices(T, ref - y, t0, t1),
                                   rtol=1e-9, atol=1e-15)
