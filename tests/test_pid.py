"""PID, SP-PID and FSP-PID: time domain against independent transcriptions of the discrete
equations, margins against python-control, and the Smith predictor's delay-shift property."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from scipy import linalg, optimize

import tdeadrc
from tdeadrc.analysis.freqresp import LinearLoop
from tdeadrc.scenario.config import ConfigError, validate_scenario


def _scn(ctrls, den=(10.0, 1.0), num=(1.0,), delay=0.0, dt=0.01, t_final=30.0, **extra):
    data = {"name": "pid-test", "simulation": {"dt": dt, "t_final": t_final},
            "plant": {"num": list(num), "den": list(den), "output_delay": delay},
            "controllers": ctrls, **extra}
    return validate_scenario(data)


def _margins_close(ours, gm, pm, wcg, wcp, tol=1e-9):
    assert ours.phase_margin_deg == pytest.approx(pm, rel=tol)
    assert ours.gain_crossover_rad_s == pytest.approx(wcp, rel=tol)
    if math.isinf(gm):
        assert ours.gain_margin_db is None or math.isinf(ours.gain_margin_db)
    else:
        assert ours.gain_margin_db == pytest.approx(20 * math.log10(gm), rel=tol)
        assert ours.phase_crossover_rad_s == pytest.approx(wcg, rel=tol)


# ---- time domain --------------------------------------------------------------------------
def _reference_pid(kp, ki, kd, tf, b, c, h, ref, plant_ab, umin=-np.inf, umax=np.inf,
                   aw="back_calculation", tt=np.inf, n_delay=0):
    """Textbook discrete PID on a scalar ZOH plant x+ = a x + g u(k − n), y = x.

    Derivative: D_k = tf/(tf+h) D_{k-1} + kd/(tf+h) (e_d,k − e_d,k−1) (backward Euler of
    kd s/(tf s + 1)); integral: forward Euler with back-calculation or conditional
    integration.  Written from the formulas, not from the package.
    """
    a, g = plant_ab
    N = ref.size
    y = np.zeros(N)
    u_out = np.zeros(N)
    x = 0.0
    integ = 0.0
    d_prev = 0.0
    ed_prev = 0.0
    u_hist = np.zeros(N)
    for k in range(N):
        y[k] = x
        e = ref[k] - y[k]
        ed = c * ref[k] - y[k]
        d = tf / (tf + h) * d_prev + kd / (tf + h) * (ed - ed_prev)
        u = kp * (b * ref[k] - y[k]) + integ + d
        v = min(max(u, umin), umax)
        if aw == "back_calculation":
            integ += ki * h * e + (h / tt) * (v - u)
        elif aw == "clamping":
            if not (v != u and np.sign(ki * e) == np.sign(u - v)):
                integ += ki * h * e
        d_prev, ed_prev = d, ed
        u_out[k] = u
        u_hist[k] = v
        x = a * x + g * (u_hist[k - n_delay] if k >= n_delay else 0.0)
    return y, u_out


@pytest.mark.parametrize("aw", ["back_calculation", "clamping"])
def test_pid_matches_textbook_transcription(aw):
    T, h = 2.0, 0.01
    gains = {"kp": 3.0, "ki": 2.0, "kd": 0.4, "tf": 0.05, "b": 0.7, "c": 0.3}
    ctrl = {"name": "c", "structure": "PID",
            "pid": {**gains, "anti_windup": aw, "tt": 0.3},
            "saturation": {"enabled": True, "u_min": -1.5, "u_max": 1.5}}
    scn = _scn([ctrl], den=(T, 1.0), dt=h, t_final=8.0)
    res = tdeadrc.simulate(scn, "c")
    ref = res.signals["r"]
    a = math.exp(-h / T)
    y, u = _reference_pid(**gains, h=h, ref=ref, plant_ab=(a, 1 - a), umin=-1.5, umax=1.5,
                          aw=aw, tt=0.3)
    assert np.max(np.abs(res.y - y)) <= 1e-12
    assert np.max(np.abs(res.signals["u"] - u)) <= 1e-11
    assert res.signals["u_sat"].max() == 1.5          # the limit was active


def test_back_calculation_is_bumpless_and_beats_no_anti_windup():
    base = {"structure": "PID", "pid": {"kp": 1.0, "ki": 1.0},
            "saturation": {"enabled": True, "u_min": -1.2, "u_max": 1.2}}
    scn = _scn([{**base, "name": "aw"},
                {**base, "name": "none", "pid": {"kp": 1.0, "ki": 1.0, "anti_windup": "none"}}],
               den=(5.0, 1.0), dt=0.01, t_final=40.0)
    aw = tdeadrc.simulate(scn, "aw")
    wu = tdeadrc.simulate(scn, "none")
    assert aw.metrics["overshoot"] < wu.metrics["overshoot"]
    # while saturated, the back-calculated command stays near the limit (no wind-up)
    sat = aw.signals["u_sat"] == 1.2
    assert sat.any() and aw.signals["u"][sat].max() < 1.2 + 1.0


@pytest.mark.slow
def test_nominal_smith_is_the_delay_free_loop_shifted():
    dt, theta = 0.01, 0.8
    n = int(round(theta / dt))
    pid = {"kp": 4.0, "ki": 1.5, "kd": 0.3, "tf": 0.05}
    den = (1.0, 3.0, 2.0)
    sp = _scn([{"name": "sp", "structure": "SP-PID", "pid": pid}], num=(2.0,), den=den,
              delay=theta, dt=dt, t_final=10.0)
    fsp = _scn([{"name": "fsp", "structure": "FSP-PID", "pid": pid,
                 "smith": {"filter_tf": 0.3, "filter_lead": 0.1}}], num=(2.0,), den=den,
               delay=theta, dt=dt, t_final=10.0)
    free = _scn([{"name": "pid", "structure": "PID", "pid": pid}], num=(2.0,), den=den,
                delay=0.0, dt=dt, t_final=10.0)
    y_free = tdeadrc.simulate(free, "pid")
    for s, name in ((sp, "sp"), (fsp, "fsp")):
        r = tdeadrc.simulate(s, name)
        np.testing.assert_array_equal(r.signals["u"], y_free.signals["u"])
        np.testing.assert_array_equal(r.y[n:], y_free.y[:-n])
        assert np.all(r.y[:n] == 0.0)


def test_smith_mismatch_and_model_input_checks():
    pid = {"kp": 2.0, "ki": 0.5}
    scn = _scn([{"name": "sp", "structure": "SP-PID", "pid": pid,
                 "smith": {"gain_factor": 1.2, "delay_factor": 0.9}}], delay=2.0, dt=0.1,
               t_final=80.0)
    r = tdeadrc.simulate(scn, "sp")
    assert (r.status != "diverged") and abs(r.y[-1] - 1.0) < 1e-3       # integral action: no offset
    assert np.abs(r.signals["zeta_hat"]).max() > 0.0      # mismatch: prediction error
    with pytest.raises(tdeadrc.ConfigError):
        _scn([{"name": "p", "structure": "PID", "pid": {"kp": 0.0, "ki": 1.0}}])
    with pytest.raises(ValueError, match="filter_tf"):
        tdeadrc.simulate(_scn([{"name": "f", "structure": "FSP-PID"}], delay=0.0), "f")


def test_pid_batch_fast_path_equals_single_runs():
    scn = _scn([{"name": "c", "structure": "SP-PID", "pid": {"kp": 2.0, "ki": 0.5}}],
               delay=1.0, dt=0.05, t_final=30.0)
    vals = {"pid.kp": [1.0, 2.0, 3.0], "pid.ki": [0.2, 0.5, 0.4]}
    b = tdeadrc.simulate_batch(scn, vals, keep="y")
    from tdeadrc.scenario.load import with_values
    for i in range(3):
        s = with_values(scn, {"controllers.c.pid.kp": vals["pid.kp"][i],
                              "controllers.c.pid.ki": vals["pid.ki"][i]})
        ref = tdeadrc.simulate(s, "c")
        assert b.metrics_dict(i) == ref.metrics
        assert np.array_equal(b.y[i], ref.y)


# ---- margins ------------------------------------------------------------------------------
def test_pid_margins_equal_python_control_delay_free():
    s = control.tf("s")
    kp, ki, kd, tf = 2.5, 0.25, 1.0, 0.2
    den = (1.0, 4.0, 5.0, 2.0)
    scn = _scn([{"name": "c", "structure": "PID",
                 "pid": {"kp": kp, "ki": ki, "kd": kd, "tf": tf}}], num=(3.0,), den=den)
    ours = LinearLoop(scn, "c").margins()
    L = (kp + ki / s + kd * s / (tf * s + 1)) * control.tf([3.0], list(den))
    gm, pm, _, wcg, wcp, _ = control.stability_margins(L)
    assert math.isfinite(gm)
    _margins_close(ours, gm, pm, wcg, wcp)
    assert ours.closed_loop_stable


def test_pid_discrete_margins_equal_python_control():
    h = 0.05
    kp, ki, kd, tf = 2.0, 0.8, 0.5, 0.1
    den = (1.0, 3.0, 2.0)
    scn = _scn([{"name": "c", "structure": "PID",
                 "pid": {"kp": kp, "ki": ki, "kd": kd, "tf": tf}}], num=(2.0,), den=den,
               dt=h)
    ours = LinearLoop(scn, "c", mode="discrete").margins()
    z = control.tf([1.0, 0.0], [1.0], h)
    # forward-Euler integral, backward-Euler filtered derivative (blocks/pid.py docstring)
    C = kp + ki * h / (z - 1) + kd * (z - 1) / ((tf + h) * z - tf)
    P = control.sample_system(control.tf([2.0], list(den)), h, "zoh")
    gm, pm, _, wcg, wcp, _ = control.stability_margins(C * P)
    _margins_close(ours, gm, pm, wcg, wcp, tol=1e-8)


def test_fsp_margins_equal_python_control_delay_free():
    s = control.tf("s")
    kp, ki, Tf, lead, kg = 2.5, 0.25, 1.0, 0.4, 1.3
    scn = _scn([{"name": "c", "structure": "FSP-PID", "pid": {"kp": kp, "ki": ki},
                 "smith": {"filter_tf": Tf, "filter_lead": lead, "gain_factor": kg}}],
               num=(1.0,), den=(10.0, 1.0), delay=0.0)
    ours = LinearLoop(scn, "c").margins()
    Cp = kp + ki / s
    Fr = (lead * s + 1) / (Tf * s + 1)
    Gm = kg / (10 * s + 1)
    Cy = Cp * Fr / (1 + Cp * Gm * (1 - Fr))
    L = control.minreal(Cy / (10 * s + 1), verbose=False)
    gm, pm, _, wcg, wcp, _ = control.stability_margins(L)
    _margins_close(ours, gm, pm, wcg, wcp)


@pytest.mark.parametrize("structure", ["PID", "SP-PID", "FSP-PID"])
def test_delay_margin_is_pm_over_crossover_with_exact_delay(structure):
    K, T, theta = 1.0, 10.0, 2.0
    kp, ki = 2.5, 0.25
    Tf = 0.7
    extra = {"smith": {"filter_tf": Tf, "gain_factor": 0.9}} if structure == "FSP-PID" else {}
    scn = _scn([{"name": "c", "structure": structure, "pid": {"kp": kp, "ki": ki}, **extra}],
               num=(K,), den=(T, 1.0), delay=theta)
    ours = LinearLoop(scn, "c").margins()

    # independent closed form of the loop transfer
    def L(w):
        jw = 1j * w
        P = K / (T * jw + 1)
        Cp = kp + ki / jw
        if structure == "PID":
            Cy = Cp
        else:
            Fr = 1.0 if structure == "SP-PID" else 1 / (Tf * jw + 1)
            Gm = (0.9 if structure == "FSP-PID" else 1.0) * P
            Cy = Cp * Fr / (1 + Cp * Gm * (1 - Fr * np.exp(-jw * theta)))
        return Cy * P * np.exp(-jw * theta)

    wc = optimize.brentq(lambda w: abs(L(w)) - 1.0, 1e-3, 5.0, xtol=1e-14)
    pm = math.degrees(math.pi + np.angle(L(wc)))
    assert ours.gain_crossover_rad_s == pytest.approx(wc, rel=1e-9)
    assert ours.phase_margin_deg == pytest.approx(pm, rel=1e-9)
    assert ours.delay_margin_s == pytest.approx(math.radians(pm) / wc, rel=1e-9)
    w = np.array([0.05, 0.3, 2.0])
    np.testing.assert_allclose(LinearLoop(scn, "c").loop(w), L(w), rtol=1e-12)


def test_nominal_smith_closed_loop_is_delay_free_one_delayed():
    pid = {"kp": 5.0, "ki": 0.5}
    sp = _scn([{"name": "c", "structure": "SP-PID", "pid": pid}], delay=2.0)
    free = _scn([{"name": "c", "structure": "PID", "pid": pid}], delay=0.0)
    w = np.geomspace(1e-3, 50, 40)
    T_sp = LinearLoop(sp, "c").closed_loop(w)
    T_free = LinearLoop(free, "c").closed_loop(w)
    np.testing.assert_allclose(T_sp, T_free * np.exp(-2j * w), rtol=1e-10, atol=1e-13)


def test_to_tf_is_refused_for_pid_family():
    scn = _scn([{"name": "c", "structure": "PID"}])
    with pytest.raises(ValueError, match="to_frd"):
        LinearLoop(scn, "c").to_tf()


def test_zoh_first_order_pole_used_above():
    # the transcription above uses exp(-h/T) for the ZOH pole: check it against scipy
    Ad = linalg.expm(np.array([[-0.5]]) * 0.01)[0, 0]
    assert Ad == pytest.approx(math.exp(-0.005), rel=1e-15)
