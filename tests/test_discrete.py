"""Discrete-time design: the controller's sample time Ts with a held output, the exact ZOH
linear ESO, the linear model of the sampled loop, and initial states.

References: an independent transcription of the current-estimator ESO (Φ, Γ from
scipy.signal.cont2discrete, L from the pole condition solved here), numpy eigenvalues,
python-control's margins of the sampled loop, a held-pulse response of the plant sampled
at dt, and the exported C controller replaying a subsampled trace.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess

import control
import numpy as np
import pytest
import scipy.signal as sig

import tdeadrc
from tdeadrc.analysis.freqresp import LinearLoop
from tdeadrc.scenario.checks import DiscretizationWarning
from tdeadrc.scenario.config import ConfigError
from tdeadrc.sim.batch import simulate_batch
from tdeadrc.sim.build import compile_run

DT = 0.001
PLANT = {"num": [1.0], "den": [1.0, 2.0, 1.0], "output_delay": 0.05}


def _scn(controllers, plant=PLANT, dt=DT, t_final=4.0, **extra):
    return tdeadrc.load_scenario({"name": "d", "simulation": {"dt": dt, "t_final": t_final},
                                  "plant": plant, "controllers": controllers, **extra})


def _ladrc(name="c", ts=None, disc="euler", **eso):
    c = {"name": name, "structure": "LADRC", "nlsef": {"omega_c": 3.0},
         "eso": {"b0": 1.0, "omega_o": 15.0, "discretization": disc, **eso}}
    if ts is not None:
        c["sample_time"] = ts
    return c


STRUCTURES = {
    "LADRC": _ladrc(),
    "LADRC-1": {"name": "c", "structure": "LADRC", "nlsef": {"omega_c": 1.0},
                "eso": {"order": 1, "b0": 0.5, "omega_o": 5.0}},
    "ADRC-DI": {"name": "c", "structure": "ADRC-DI", "td": {"kind": "han"},
                "nlsef": {"omega_c": 3.0}, "eso": {"b0": 1.0}},
    "TDE-PESO-ADRC": {"name": "c", "structure": "TDE-PESO-ADRC", "nlsef": {"omega_c": 2.0},
                      "eso": {"b0": 1.0}, "tde": {"eta": 0.001}},
    "PID": {"name": "c", "structure": "PID", "pid": {"kp": 2.0, "ki": 1.0, "kd": 0.3,
                                                      "tf": 0.05}},
    "FSP-PID": {"name": "c", "structure": "FSP-PID", "pid": {"kp": 1.0, "ki": 0.5},
                "smith": {"filter_tf": 0.1}},
}


# ---- Ts = dt is today's loop ----------------------------------------------------------------
@pytest.mark.parametrize("kind", ["LADRC", "TDE-PESO-ADRC", "PID"])
def test_sample_time_equal_to_dt_changes_nothing(kind):
    a = tdeadrc.simulate(_scn([STRUCTURES[kind]]), "c", record=True)
    b = tdeadrc.simulate(_scn([{**STRUCTURES[kind], "sample_time": DT}]), "c", record=True)
    for ch in a.signals:
        assert np.array_equal(a.signals[ch], b.signals[ch]), ch
    assert a.metrics == b.metrics


# ---- Ts = 10 dt: held output, every structure ----------------------------------------------
@pytest.mark.parametrize("kind", list(STRUCTURES))
def test_controller_output_is_held_over_the_sample_time(kind):
    ns = 10
    scn = _scn([{**STRUCTURES[kind], "sample_time": ns * DT}], t_final=8.0)
    res = tdeadrc.simulate(scn, "c", record=True)
    assert res.status != "diverged"
    for ch in ("u", "u_sat", "u_A", "z1", "z2"):
        x = res.signals[ch]
        n = x.shape[0] // ns * ns
        blocks = x[:n].reshape(-1, ns)
        # constant within each period, and it does move from one period to the next
        assert np.array_equal(blocks, np.repeat(blocks[:, :1], ns, axis=1)), ch
        assert np.unique(blocks[:, 0]).size > 10, ch
    # the real-time controller at Ts, fed the samples k·Ts, computes the same commands
    rt = tdeadrc.realtime(scn, "c")
    assert rt.dt == pytest.approx(ns * DT, rel=1e-15)
    u = rt.run(res.signals["r"][::ns], res.signals["y"][::ns])
    assert np.array_equal(u, res.signals["u_sat"][::ns])


def test_sampled_controller_is_not_the_fast_one():
    fast = tdeadrc.simulate(_scn([_ladrc()]), "c")
    slow = tdeadrc.simulate(_scn([_ladrc(ts=0.02, design_delay=0.04)]), "c")
    assert not np.array_equal(fast.y, slow.y)
    # a period 20 times the step, still far below the loop's time constants: close
    assert np.max(np.abs(fast.y - slow.y)) < 0.1


# slow: compiles the family loop of the ZOH observer, which no shipped scenario has
@pytest.mark.slow
def test_batch_equals_single_runs_with_a_sample_time():
    scn = _scn([_ladrc(ts=0.01, disc="zoh", design_delay=0.05)])
    params = {"eso.b0": [1.0, 1.3], "plant.output_delay": [0.05, 0.06]}
    res = simulate_batch(scn, params, controller="c", keep="y")
    for i in range(2):
        one = tdeadrc.load_scenario({**scn.given(), "plant": {
            **PLANT, "output_delay": params["plant.output_delay"][i]},
            "controllers": [_ladrc(ts=0.01, disc="zoh", design_delay=0.05,
                                   b0=params["eso.b0"][i])]})
        ref = tdeadrc.simulate(one, "c")
        assert np.array_equal(res.y[i, :res.steps[i]], ref.y)
        assert res.metrics_dict(i) == ref.metrics


# ---- the ZOH ESO ------------------------------------------------------------------------------
def _chain(n):
    """Continuous ESO of n states: ẋ = A x + B (b0 u), y = C x."""
    A = np.eye(n, k=1)
    B = np.zeros((n, 1))
    B[n - 2, 0] = 1.0
    C = np.eye(n)[:1]
    return A, B, C


def _gains_from_pole_condition(Phi, C, beta, ts):
    """L with det(zI − (I − L C) Φ) = (z − β)^n: that polynomial is affine in L (a rank-one
    update), so its coefficients at L = 0 and at the unit vectors give a linear system.
    Solved in the states scaled by Ts^j (which makes Φ independent of Ts and the system
    well conditioned), then scaled back."""
    n = Phi.shape[0]
    D = np.diag(ts ** np.arange(n))
    Phi_s = D @ Phi @ np.linalg.inv(D)

    def coeffs(L):
        return np.poly((np.eye(n) - np.outer(L, C[0])) @ Phi_s)[1:]

    p0 = coeffs(np.zeros(n))
    J = np.column_stack([coeffs(np.eye(n)[i]) - p0 for i in range(n)])
    return np.linalg.solve(D, np.linalg.solve(J, np.poly(np.full(n, beta))[1:] - p0))


@pytest.mark.parametrize("order", [1, 2])
def test_zoh_eso_equals_an_independent_transcription(order):
    ns, wo, b0 = 5, 15.0, 1.0
    ts = ns * DT
    eso = {"order": order, "b0": b0, "omega_o": wo, "discretization": "zoh",
           "design_delay": 0.0}
    ctrl = {"name": "c", "structure": "LADRC", "nlsef": {"omega_c": 3.0}, "eso": eso,
            "sample_time": ts}
    res = tdeadrc.simulate(_scn([ctrl]), "c", record=True)
    y = res.signals["y"][::ns]
    ua = res.signals["u_A"][::ns]
    z = np.column_stack([res.signals[f"z{i + 1}"][::ns] for i in range(order + 1)])
    A, B, C = _chain(order + 1)
    Phi, Gam, *_ = sig.cont2discrete((A, B, C, np.zeros((1, 1))), ts, method="zoh")
    L = _gains_from_pole_condition(Phi, C, math.exp(-wo * ts), ts)
    xm = np.zeros(order + 1)
    want = np.zeros_like(z)
    for k in range(y.shape[0]):
        xc = xm + L * (y[k] - xm[0])           # correction with this sample's output
        want[k] = xc
        xm = Phi @ xc + Gam[:, 0] * (b0 * ua[k])   # prediction with this sample's input
    scale = np.max(np.abs(want), axis=0)
    err = np.max(np.abs(z - want), axis=0)
    assert np.all(err <= 1e-12 * scale), (err, scale)


@pytest.mark.parametrize("n_states", [2, 3])
@pytest.mark.parametrize("wo_ts", [0.05, 0.3, 1.5])
def test_zoh_eso_poles_are_the_images_of_the_design_poles(n_states, wo_ts):
    scn = _scn([_ladrc(ts=0.01, disc="zoh", omega_o=wo_ts / 0.01,
                       **({"order": 1} if n_states == 2 else {}))])
    run = compile_run(scn, scn.controller("c"))
    from tdeadrc.sim import layout as lay

    L = run.fp[[lay.F_EL1, lay.F_EL2, lay.F_EL3]][:n_states]
    A, B, C = _chain(n_states)
    Phi, *_ = sig.cont2discrete((A, B, C, np.zeros((1, 1))), 0.01, method="zoh")
    F = (np.eye(n_states) - np.outer(L, C[0])) @ Phi
    beta = math.exp(-wo_ts)
    # characteristic polynomial exactly (z − β)^n; the eigenvalues of a multiple root
    # move by ~eps^(1/n), so they are compared at that resolution
    assert np.allclose(np.poly(F), np.poly(np.full(n_states, beta)), rtol=0, atol=1e-13)
    ev = np.linalg.eigvals(F)
    assert np.all(np.abs(ev - beta) < 1e-4)


def test_zoh_eso_stays_stable_where_euler_is_not():
    # ωo·Ts = 2.5: the Euler ESO's poles leave the unit circle; the exact one's do not
    with pytest.warns(DiscretizationWarning, match="sample_time = 0.01 s is unstable"):
        euler = _scn([_ladrc(ts=0.01, omega_o=250.0)])
    assert tdeadrc.simulate(euler, "c").status == "diverged"
    zoh = _scn([_ladrc(ts=0.01, disc="zoh", omega_o=250.0)])
    assert tdeadrc.simulate(zoh, "c").converged


# ---- linear model of the sampled loop ------------------------------------------------------
def _margins_close(ours, gm, pm, wcg, wcp, tol=1e-9):
    assert ours.phase_margin_deg == pytest.approx(pm, rel=tol)
    assert ours.gain_crossover_rad_s == pytest.approx(wcp, rel=tol)
    assert ours.gain_margin_db == pytest.approx(20 * math.log10(gm), rel=tol)
    assert ours.phase_crossover_rad_s == pytest.approx(wcg, rel=tol)


@pytest.mark.parametrize("disc", ["zoh", "euler"])
def test_sampled_loop_margins_equal_python_control(disc):
    ns, wo, wc, b0, delay = 20, 12.0, 2.0, 1.0, 0.1
    ts = ns * DT
    plant = {"num": [1.0], "den": [1.0, 2.0, 1.0], "output_delay": delay}
    ctrl = {"name": "c", "structure": "LADRC", "nlsef": {"omega_c": wc},
            "eso": {"b0": b0, "omega_o": wo, "discretization": disc, "design_delay": 0.0},
            "sample_time": ts}
    scn = _scn([ctrl], plant=plant)
    ll = LinearLoop(scn, "c", mode="auto")
    assert ll.mode == "discrete" and ll.dt == pytest.approx(ts, rel=1e-15)
    ours = ll.margins()
    # controller u = -K x̂ (textbook law, r = 0) around the ESO at Ts, written out here
    kp, kd = wc * wc, 2.0 * wc
    K = np.array([[kp, kd, 1.0]]) / b0
    A, B, C = _chain(3)
    Phi, Gam, *_ = sig.cont2discrete((A, B, C, np.zeros((1, 1))), ts, method="zoh")
    if disc == "zoh":
        L = _gains_from_pole_condition(Phi, C, math.exp(-wo * ts), ts)[:, None]
        # state x̂⁻:  x̂ = (I − L C) x̂⁻ + L y,  x̂⁻⁺ = Φ x̂ + Γ b0 u,  u = −K x̂
        ILC = np.eye(3) - L @ C
        Ac = Phi @ ILC - Gam * b0 @ K @ ILC
        Bc = Phi @ L - Gam * b0 @ K @ L
        Cc, Dc = K @ ILC, K @ L                     # −u = Cc x + Dc y
    else:
        l = np.array([[3 * wo], [3 * wo**2], [wo**3]])
        # z⁺ = z + Ts (A z + l (y − z1) + B b0 u), u = −K z
        Ac = np.eye(3) + ts * (A - l @ C - B * b0 @ K)
        Bc = ts * l
        Cc, Dc = K, np.zeros((1, 1))
    Cy = control.ss(Ac, Bc, Cc, Dc, ts)
    m = int(round(delay / ts))
    P = control.sample_system(control.tf([1.0], [1.0, 2.0, 1.0]), ts, "zoh")
    P = P * control.tf([1.0], [1.0] + [0.0] * m, ts)
    gm, pm, _, wcg, wcp, _ = control.stability_margins(control.tf(Cy) * P)
    _margins_close(ours, gm, pm, wcg, wcp)
    assert ours.closed_loop_stable


def test_sampled_plant_with_a_fractional_delay_is_the_held_pulse_response():
    # total delay 0.013 s = 1 Ts + 3 dt: the modified z-transform of the linear model
    ns = 10
    plant = {"num": [2.0], "den": [0.5, 1.5, 1.0], "input_delay": 0.004,
             "output_delay": 0.009}
    scn = _scn([_ladrc(ts=ns * DT, design_delay=0.01)], plant=plant)
    ll = LinearLoop(scn, "c", mode="discrete")
    # reference: the plant at dt, fed one period of a held unit input, read every Ts
    Ad, Bd, Cd, *_ = sig.cont2discrete(sig.tf2ss([2.0], [0.5, 1.5, 1.0]), DT, method="zoh")
    K = 40
    u = np.zeros(K * ns + 13)
    u[13:13 + ns] = 1.0                           # the delays shift it by 13 steps
    _, yref, _ = sig.dlsim((Ad, Bd, Cd, np.zeros((1, 1)), DT), u)
    h_ref = yref[::ns, 0][:K]
    # ours: impulse response of the model's (Ad, Bd, Cd) with z^-m
    m = int(round(ll._tau_plant / ll.dt))
    x = np.zeros(ll._Ad.shape[0])
    h = np.zeros(K)
    for k in range(K - m):
        h[k + m] = ll._Cd @ x
        x = ll._Ad @ x + (ll._Bd if k == 0 else 0.0)
    assert np.allclose(h, h_ref, rtol=0, atol=1e-12)


def test_default_mode_matches_the_implementation():
    scn = _scn([_ladrc(), _ladrc("s", ts=0.01), _ladrc("z", disc="zoh")])
    assert LinearLoop(scn, "c", mode="auto").mode == "continuous"
    assert LinearLoop(scn, "s", mode="auto").mode == "discrete"
    assert LinearLoop(scn, "z", mode="auto").mode == "discrete"


# ---- initial states and reset -------------------------------------------------------------------
@pytest.mark.slow
def test_lti_plant_initial_state_and_eso_initialised_from_the_output():
    plant = {"A": [[0.0, 1.0], [-1.0, -2.0]], "B": [0.0, 1.0], "C": [1.0, 0.0],
             "x0": [0.4, -0.1]}
    scn = _scn([_ladrc(init="output", design_delay=0.0), _ladrc("z", design_delay=0.0)],
               plant=plant)
    a = tdeadrc.simulate(scn, "c", record=True)
    assert a.signals["y"][0] == 0.4                       # C x0
    assert a.signals["z1"][0] == 0.4                      # z1 starts at y(0)
    b = tdeadrc.simulate(scn, "z", record=True)
    assert b.signals["z1"][0] == 0.0
    # starting on the output removes most of the initial estimation error
    err_a = np.abs(a.signals["z1"] - a.signals["y"])[:200].max()
    err_b = np.abs(b.signals["z1"] - b.signals["y"])[:200].max()
    assert err_a < 0.5 * err_b


def test_eso_initial_state_is_used_and_reset_returns_to_it():
    scn = _scn([_ladrc(ts=0.005, z0=[0.2, 0.1, -0.3])])
    res = tdeadrc.simulate(scn, "c", record=True)
    assert [res.signals[f"z{i}"][0] for i in (1, 2, 3)] == [0.2, 0.1, -0.3]
    rt = tdeadrc.realtime(scn, "c")
    r, y = res.signals["r"][::5], res.signals["y"][::5]
    first = rt.run(r, y)
    assert np.array_equal(first, res.signals["u_sat"][::5])
    rt.reset()
    assert rt.state_dict["z1"] == 0.2 and rt.state_dict["k"] == 0
    assert np.array_equal(rt.run(r, y), first)


# ---- C export -----------------------------------------------------------------------------------
CC = shutil.which(os.environ.get("CC", "cc"))


@pytest.mark.skipif(CC is None, reason="no C compiler")
def test_c_export_runs_at_the_sample_time(tmp_path):
    from tdeadrc.deploy.export_c import export_c

    ns = 5
    scn = _scn([{**STRUCTURES["ADRC-DI"], "sample_time": ns * DT}], t_final=2.0)
    res = tdeadrc.simulate(scn, "c", record=True)
    export_c(scn, "c", tmp_path)
    cmd = [CC, "-std=c99", "-O2", "-ffp-contract=off", "ctrl.c", "ctrl_replay.c", "-o",
           "replay", "-lm"]
    subprocess.run(cmd, cwd=tmp_path, check=True, capture_output=True)
    trace = tmp_path / "trace.csv"
    with open(trace, "w") as f:
        f.write("t,r,y\n")
        for t, r, y in zip(res.t[::ns], res.signals["r"][::ns], res.signals["y"][::ns]):
            f.write(f"{float(t)!r},{float(r)!r},{float(y)!r}\n")
    out = subprocess.run([str(tmp_path / "replay"), str(trace)], capture_output=True,
                         text=True, check=True).stdout.splitlines()
    u_sat = np.array([float(ln.split(",")[1]) for ln in out[1:]])
    assert np.array_equal(u_sat, res.signals["u_sat"][::ns])


def test_c_export_refuses_the_zoh_eso_by_name(tmp_path):
    from tdeadrc.deploy.export_c import ExportError, export_c

    scn = _scn([_ladrc(disc="zoh")])
    with pytest.raises(ExportError, match=r"eso\.discretization = 'zoh'"):
        export_c(scn, "c", tmp_path)


# ---- bad input ----------------------------------------------------------------------------------
@pytest.mark.parametrize("ctrl, text", [
    (_ladrc(ts=0.0015), r"controllers\[0\]\.sample_time = 0\.0015: must be a whole multiple "
                        r"of simulation\.dt = 0\.001"),
    (_ladrc(ts=0.0005), r"controllers\[0\]\.sample_time = 0\.0005"),
    (_ladrc(ts=0.01, design_delay=0.015), r"eso\.design_delay = 0\.015 s is not a whole "
                                          r"number of steps of sample_time Ts = 0\.01"),
    ({"name": "c", "structure": "ADRC-DI", "nlsef": {"omega_c": 3.0},
      "eso": {"b0": 1.0, "discretization": "zoh"}}, r"discretization = 'zoh'.*kind = 'linear'"),
    (_ladrc(z0=[1.0, 2.0]), r"z0 = \[1\.0, 2\.0\]: needs 3 values"),
])
def test_bad_discrete_settings_are_refused_in_one_line(ctrl, text):
    with pytest.raises((ConfigError, ValueError)) as e:
        scn = _scn([ctrl])
        compile_run(scn, scn.controller("c"))
    msg = str(e.value)
    assert len([ln for ln in msg.splitlines() if "Traceback" not in ln]) <= 2
    import re

    assert re.search(text, msg), msg


def test_bad_lti_initial_state_is_refused():
    plant = {**PLANT, "x0": [1.0]}
    scn = _scn([_ladrc()], plant=plant)
    with pytest.raises(ValueError, match=r"plant\.x0 = \[1\.0\]: needs 2 values"):
        compile_run(scn, scn.controller("c"))
