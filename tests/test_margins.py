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
    # an already unstable loop: the smallest delay that puts the crossover on −1 again
    assert m.delay_margin_s == pytest.approx(dm if dm > 0 else dm + 2 * math.pi / K, abs=1e-9)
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
    assert m.delay_margin_s == pytest.approx(dm if dm > 0 else dm + 2 * math.pi / wc,
                                             abs=1e-9)
    assert m.closed_loop_stable == (dm > 0)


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
