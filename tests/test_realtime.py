"""The real-time controller object: driven by a plant coded here in Python, it reproduces
``simulate()`` bit for bit, for every structure; traces, reset, state and parameters."""

from __future__ import annotations

import numpy as np
import pytest

import tdeadrc
from tdeadrc.scenario.config import ConfigError
from tdeadrc.sim.build import compile_run
from tdeadrc.deploy.realtime import BAD_Y, STATE_LOST, BadSampleError


def python_closed_loop(scn, name):
    """The plant of ``scn`` stepped in Python (ZOH matrices of the simulator, the same
    summation order), closed through the real-time controller."""
    ctrl = tdeadrc.realtime(scn, name)
    run = compile_run(scn, scn.controller(name))
    p = run.plant
    assert p.Ad.shape[0] == 1, "one plant segment expected"
    Ad, Bd, C = p.Ad[0], p.Bd[0], p.C[0]
    n_in, n_out = int(p.n_in[0]), int(p.n_out[0])
    n = Ad.shape[0]
    x = np.zeros(n)
    N = run.n_steps
    y_und, u_hist = np.zeros(N), np.zeros(N)
    ys, us = np.zeros(N), np.zeros(N)
    for k in range(N):
        acc = 0.0
        for i in range(n):
            acc += C[i] * x[i]
        y_und[k] = acc
        y = y_und[k - n_out] if k >= n_out else 0.0
        u = ctrl.step(run.ref[k], y)
        u_hist[k] = u
        ud = u_hist[k - n_in] if k >= n_in else 0.0
        xn = np.empty(n)
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += Ad[i, j] * x[j]
            acc += Bd[i] * ud
            acc += 0.0 * 0.0
            xn[i] = acc
        x = xn
        ys[k], us[k] = y, u
    return ys, us


def _user_scenario():
    return tdeadrc.load_scenario({
        "name": "rt-user", "simulation": {"dt": 0.01, "t_final": 6.0},
        "reference": {"amplitude": 2.0},
        "plant": {"num": [2.0], "den": [25.0, 9.0, 1.0], "output_delay": 0.05},
        "controllers": [
            {"name": "LADRC-sat", "structure": "LADRC", "nlsef": {"omega_c": 3.0},
             "eso": {"omega_o": 20.0, "b0": 0.08, "design_delay": 0.05},
             "saturation": {"enabled": True, "u_min": -10.0, "u_max": 10.0,
                            "rate_max": 100.0}},
            {"name": "TDE-LADRC", "structure": "TDE-LADRC", "nlsef": {"omega_c": 2.0},
             "eso": {"omega_o": 15.0, "b0": 0.08, "design_delay": 0.05},
             "tde": {"eta": 0.001, "L": 0.01}},
            {"name": "classical", "structure": "TDE-ADRC", "nlsef": {"omega_c": 2.0},
             "eso": {"b0": 0.08},
             "tde": {"kind": "classical", "eta": 0.001, "L": 0.01, "ydd": "eso"},
             "saturation": {"enabled": True, "u_min": -20.0, "u_max": 20.0}},
        ]})


CASES = [("paper-4.1", c) for c in ("ADRC-DI", "TDE-ADRC", "PESO-ADRC", "TDE-PESO-ADRC")] + \
    [("user", c) for c in ("LADRC-sat", "TDE-LADRC", "classical")]


def _scn(source):
    if source == "user":
        return _user_scenario()
    return tdeadrc.load_scenario(source, ["simulation.t_final=5.0"])


@pytest.mark.parametrize("source,name", CASES)
def test_python_plant_loop_equals_simulate(source, name):
    scn = _scn(source)
    ref = tdeadrc.simulate(scn, name)
    ys, us = python_closed_loop(scn, name)
    np.testing.assert_array_equal(ys, ref.y)
    np.testing.assert_array_equal(us, ref.signals["u_sat"])


@pytest.mark.parametrize("source,name", CASES[:2] + CASES[4:5])
def test_run_trace_reset_and_last(source, name):
    scn = _scn(source)
    ref = tdeadrc.simulate(scn, name)
    ctrl = tdeadrc.realtime(scn, name)
    u = ctrl.run(ref.signals["r"], ref.y)
    np.testing.assert_array_equal(u, ref.signals["u_sat"])
    assert ctrl.state_dict["k"] == ref.y.shape[0]
    assert ctrl.last["u"] == ref.signals["u"][-1]
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.run(ref.signals["r"], ref.y), u)


def test_applied_value_path_equals_internal_limits():
    scn = _user_scenario()
    # magnitude limits only, so the controller keeps no memory of its own limiter
    scn = tdeadrc.load_scenario(scn.model_dump(), ["controllers.LADRC-sat.saturation.rate_max=1e9"])
    ref = tdeadrc.simulate(scn, "LADRC-sat")
    assert np.any(ref.signals["u"] != ref.signals["u_sat"])      # the limits are active
    ctrl = tdeadrc.realtime(scn, "LADRC-sat")
    for k in range(ref.y.shape[0]):
        cmd = ctrl.step(ref.signals["r"][k], ref.y[k], u_applied=ref.signals["u_sat"][k])
        assert cmd == ref.signals["u"][k]


def test_state_and_parameters():
    scn = tdeadrc.load_scenario("paper-4.1")
    ctrl = tdeadrc.realtime(scn, "TDE-ADRC")
    for _ in range(100):
        ctrl.step(1.0, 0.0)
    s = ctrl.state_dict
    assert set(s) == {"z1", "z2", "z3", "v1", "v2", "u_sat_prev", "z4", "xi", "k"} and s["k"] == 100
    fp = ctrl.fp.copy()
    ctrl.set_params({"nlsef.c": 0.9})
    assert ctrl.state_dict["z3"] == s["z3"] and not np.array_equal(ctrl.fp, fp)
    with pytest.raises(ConfigError, match="changes a delay"):
        ctrl.set_params({"eso.design_delay": 0.2})
    assert ctrl.controller.nlsef.c == 0.9            # the refused change left it as it was
    ctrl.set_state(z3=0.5, k=7)
    assert ctrl.state_dict["z3"] == 0.5 and ctrl.k == 7
    with pytest.raises(ConfigError, match="state.nope"):
        ctrl.set_state(nope=1.0)
    ctrl.reset(y0=0.3)
    assert ctrl.k == 0 and ctrl.state_dict["z1"] == 0.0
    # resting at the origin: exactly zero, as the C controller's reset
    assert all(ctrl.step(0.3, 0.3) == 0.0 for _ in range(50))


def _linear_scenario():
    return tdeadrc.load_scenario({
        "name": "ss", "simulation": {"dt": 0.01, "t_final": 4.0},
        "plant": {"num": [1.0], "den": [1.0, 2.0, 1.0], "output_delay": 0.03},
        "disturbance": {"output": [{"kind": "sine", "amplitude": 0.05, "frequency": 3.0}]},
        "controllers": [
            {"name": "L", "structure": "LADRC", "nlsef": {"omega_c": 2.0},
             "eso": {"omega_o": 12.0, "b0": 1.0, "design_delay": 0.03}},
            {"name": "T", "structure": "TDE-LADRC", "nlsef": {"omega_c": 2.0},
             "eso": {"omega_o": 12.0, "b0": 1.0, "design_delay": 0.02},
             "tde": {"eta": 0.01, "L": 0.02}},
            {"name": "C", "structure": "TDE-LADRC", "nlsef": {"omega_c": 2.0},
             "eso": {"omega_o": 12.0, "b0": 1.0},
             "tde": {"kind": "classical", "eta": 0.5, "L": 0.01, "ydd": "eso"}},
            {"name": "N", "structure": "ADRC-DI", "nlsef": {"omega_c": 2.0},
             "eso": {"b0": 1.0}}]})


@pytest.mark.parametrize("name", ["L", "T", "C"])
def test_statespace_export_simulated_by_python_control(name):
    import control

    scn = _linear_scenario()
    res = tdeadrc.simulate(scn, name)
    sys = tdeadrc.export.to_statespace(scn, name)
    assert sys.dt == 0.01 and sys.ninputs == 2 and sys.noutputs == 1
    U = np.vstack([res.signals["r"], res.y])
    out = control.forced_response(sys, T=res.t, U=U)
    u = np.asarray(out.outputs).ravel()
    np.testing.assert_allclose(u, res.signals["u"], rtol=0,
                               atol=1e-10 * np.max(np.abs(res.signals["u"])))


def test_statespace_export_refuses_nonlinear_blocks():
    scn = _linear_scenario()
    with pytest.raises(ConfigError, match="nlsef.kind|td.kind"):
        tdeadrc.export.to_statespace(scn, "N")


def _pid_scenario():
    return tdeadrc.load_scenario({
        "name": "pid-rt", "simulation": {"dt": 0.1, "t_final": 30.0},
        "plant": {"num": [1.0], "den": [10.0, 1.0], "output_delay": 2.0},
        "controllers": [
            {"name": "PI", "structure": "PID", "pid": {"kp": 2.5, "ki": 0.25}},
            {"name": "PID-sat", "structure": "PID",
             "pid": {"kp": 3.0, "ki": 0.3, "kd": 1.0, "tf": 0.5},
             "saturation": {"enabled": True, "u_min": -1.5, "u_max": 1.5}},
            {"name": "SP", "structure": "SP-PID", "pid": {"kp": 5.0, "ki": 0.5}},
            {"name": "FSP", "structure": "FSP-PID", "pid": {"kp": 5.0, "ki": 0.5}}]})


@pytest.mark.parametrize("name", ["PI", "PID-sat", "SP", "FSP"])
def test_pid_family_python_plant_loop_equals_simulate(name):
    scn = _pid_scenario()
    ref = tdeadrc.simulate(scn, name)
    ys, us = python_closed_loop(scn, name)
    np.testing.assert_array_equal(ys, ref.y)
    np.testing.assert_array_equal(us, ref.signals["u_sat"])


@pytest.mark.parametrize("name", ["PI", "SP", "FSP"])
def test_pid_family_statespace_export(name):
    import control

    scn = _pid_scenario()
    res = tdeadrc.simulate(scn, name)
    sys = tdeadrc.export.to_statespace(scn, name)
    out = control.forced_response(sys, T=res.t, U=np.vstack([res.signals["r"], res.y]))
    np.testing.assert_allclose(np.asarray(out.outputs).ravel(), res.signals["u"], rtol=0,
                               atol=1e-10 * np.max(np.abs(res.signals["u"])))


# ---- the bad-input guard -------------------------------------------------------------------

def _bad_trace(ref):
    r, y = ref.signals["r"].copy(), ref.y.copy()
    y[50:60] = np.nan          # a NaN burst
    y[120] = np.inf            # an inf spike
    y[200] = 1e308             # finite, far out of range
    r[250] = -np.inf
    return r, y


def test_guard_rejects_bad_samples_before_the_observers_and_recovers():
    # the issue's case: one NaN used to make every later output NaN
    scn = tdeadrc.load_scenario("dc-motor")
    ctrl = tdeadrc.realtime(scn, "LADRC")
    ctrl.reset(0)
    ctrl.step(1, 0.0)
    before = ctrl.state_dict
    held = ctrl.step(1, np.nan)
    assert ctrl.fault and ctrl.status == BAD_Y and ctrl.status_names == ["BAD_Y"]
    after = ctrl.state_dict
    assert all(np.array_equal(before[k], after[k]) for k in before)     # untouched
    assert held == ctrl.step(1, np.inf) == ctrl.step(1, 1e308)
    # recovery: the next good sample is the one that followed the last good one
    fresh = tdeadrc.realtime(scn, "LADRC")
    fresh.step(1, 0.0)
    assert ctrl.step(1, 0.0) == fresh.step(1, 0.0) and not ctrl.fault
    assert ctrl.fault_count == 3 and np.isfinite(ctrl.step(1, 0.0))


def test_guard_trace_run_equals_steps_and_the_simulation_before_the_first_fault():
    scn = _user_scenario()
    ref = tdeadrc.simulate(scn, "LADRC-sat")
    r, y = _bad_trace(ref)
    a = tdeadrc.realtime(scn, "LADRC-sat")
    u_run = a.run(r, y)
    b = tdeadrc.realtime(scn, "LADRC-sat")
    u_step = np.array([b.step(x, v) for x, v in zip(r, y)])
    assert np.array_equal(u_run, u_step) and a.fault_count == b.fault_count == 13
    assert np.array_equal(u_run[:50], ref.signals["u_sat"][:50])
    assert np.all(np.isfinite(u_run)) and np.all(np.abs(u_run) <= 10.0)
    assert np.array_equal(a.statuses != 0, ~(np.abs(r) <= 1e9) | ~(np.abs(y) <= 1e9))
    assert a.k == b.k == r.shape[0] - 13


def test_guard_policies_safe_and_raise():
    scn = _user_scenario()
    ctrl = tdeadrc.realtime(scn, "LADRC-sat", on_bad_input="safe", u_safe=-2.0)
    ctrl.step(1.0, 0.0)
    assert ctrl.step(1.0, np.nan) == -2.0 and ctrl.u_safe == -2.0
    strict = tdeadrc.realtime(scn, "LADRC-sat", on_bad_input="raise")
    strict.step(1.0, 0.0)
    with pytest.raises(BadSampleError, match=r"y = nan: must be finite"):
        strict.step(1.0, np.nan)
    with pytest.raises(tdeadrc.InputError, match=r"u_applied = inf"):
        strict.step(1.0, 0.0, u_applied=np.inf)
    assert strict.k == 1 and strict.fault_count == 2
    with pytest.raises(BadSampleError, match=r"run: y\[3\] = nan.*nothing was stepped"):
        strict.run([1.0] * 5, [0.0, 0.0, 0.0, np.nan, 0.0])
    assert strict.k == 1
    # a state that overflows (a limit raised so far that 1.7e308 passes: the ESO's gain
    # times that error is inf): STATE_LOST latches, the output stays finite and held
    # until reset
    loose = tdeadrc.realtime(scn, "LADRC-sat", input_limit=1.7e308)
    u0 = loose.step(1.0, 0.0)
    assert loose.step(1.0, 1.7e308) == u0 and loose.status & STATE_LOST
    assert loose.step(1.0, 0.0) == u0 and loose.status == STATE_LOST
    loose.reset()
    assert loose.step(1.0, 0.0) == u0 and loose.status == 0
    for kw, msg in (({"on_bad_input": "ignore"}, "on_bad_input"),
                    ({"u_safe": 11.0}, "outside the actuator limits"),
                    ({"input_limit": -1.0}, "input_limit")):
        with pytest.raises(ConfigError, match=msg):
            tdeadrc.realtime(scn, "LADRC-sat", **kw)


def test_state_sample_count_reset_and_dt_are_validated():
    ctrl = tdeadrc.realtime(tdeadrc.load_scenario("dc-motor"), "LADRC")
    for kw, msg in (({"k": 10**30}, r"state.k = 10+: must be >= 0 and < 2\*\*62"),
                    ({"k": 1.5}, "whole number"), ({"z1": 1e308}, "state.z1 = 1e\\+308"),
                    ({"z2": np.nan}, "state.z2 = nan"), ({"xi": [np.inf]}, "state.xi")):
        with pytest.raises(ConfigError, match=msg):
            ctrl.set_state(z3=0.25, **kw)
        assert ctrl.state_dict["z3"] == 0.0            # all or nothing
    for y0 in (np.nan, np.inf, 1e308):
        with pytest.raises(ConfigError, match="reset: y0"):
            ctrl.reset(y0=y0)
    with pytest.raises(AttributeError, match="read-only"):
        ctrl.dt = -1
    assert ctrl.dt > 0
    assert np.isfinite(ctrl.step(1.0, 0.0))
