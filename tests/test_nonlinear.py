"""Nonlinear plants: RK4 loop against scipy and against the exact LTI path, batches, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import tdeadrc
from tdeadrc import NonlinearPlant
from tdeadrc.plants.nonlinear import PlantError, simulate_open_loop
from tdeadrc.scenario.config import ConfigError, validate_scenario

G, L, M, B = 9.81, 0.5, 0.2, 0.05
PENDULUM = {"kind": "nonlinear", "states": ["theta", "omega"], "x0": [0.0, 0.0],
            "params": {"g": G, "l": L, "m": M, "b": B},
            "f": ["omega", "-g/l*sin(theta) - b/(m*l^2)*omega + u/(m*l^2)"], "y": "theta",
            "input_delay": 0.02, "output_delay": 0.0}

LADRC = {"name": "LADRC", "structure": "LADRC",
         "eso": {"kind": "linear", "omega_o": 40.0, "b0": 1.0 / (M * L**2), "design_delay": 0.0},
         "nlsef": {"kind": "linear", "omega_c": 4.0}, "td": {"kind": "none"},
         "law": {"kind": "textbook"}}


def pendulum_scenario(plant=None, dt=0.001, t_final=5.0, controllers=(LADRC,), **extra):
    data = {"name": "pendulum-test", "simulation": {"dt": dt, "t_final": t_final},
            "reference": {"amplitude": 0.5}, "plant": dict(plant or PENDULUM),
            "controllers": [dict(c) for c in controllers]}
    data.update(extra)
    return validate_scenario(data)


def pendulum_rhs(t, x, u):
    # independent transcription of the pendulum with viscous friction
    th, om = x
    return [om, -G / L * math.sin(th) - B / (M * L**2) * om + u / (M * L**2)]


def test_pendulum_open_loop_matches_solve_ivp():
    dt = 1e-3
    N = 1501
    t = np.arange(N) * dt
    u = 0.2 * np.sin(3.0 * t) + 0.05
    plant = NonlinearPlant.from_expressions(PENDULUM["states"], PENDULUM["f"], "theta",
                                            params=PENDULUM["params"])
    y = simulate_open_loop(plant, u, dt)
    x = np.zeros(2)
    ref = [0.0]
    for k in range(N - 1):   # the input is held over each step (zero-order hold)
        sol = solve_ivp(pendulum_rhs, (t[k], t[k + 1]), x, args=(u[k],), method="DOP853",
                        rtol=1e-11, atol=1e-14)
        x = sol.y[:, -1]
        ref.append(x[0])
    assert np.max(np.abs(np.array(ref) - y)) <= 1e-7
    assert np.max(np.abs(y)) > 0.01          # the input moved the pendulum


def _paper_plant_as_expressions(scn_name, overrides=()):
    scn = tdeadrc.load_scenario(scn_name, list(overrides))
    data = scn.model_dump()
    plant = {"kind": "nonlinear", "states": ["x1", "x2"],
             "params": {"a1": 3.0, "a0": 2.0, "b": 2.0},
             "f": ["-a1*x1 + x2", "-a0*x1 + b*u"], "y": "x1",
             "output_delay": scn.plant.output_delay,
             "delay_schedule": data["plant"]["delay_schedule"]}
    # the realisation switch of 4.4, written as a parameter switch
    plant["switches"] = [{"t": sw.t, "params": {"a1": -sw.A[0][0], "a0": -sw.A[1][0],
                                                "b": sw.B[1]}}
                         for sw in scn.plant.switches]
    assert all(sw.A[0][1] == 1.0 and sw.C == [1.0, 0.0] for sw in scn.plant.switches)
    data["plant"] = plant
    return scn, validate_scenario(data)


@pytest.mark.parametrize("name, overrides", [
    ("paper-4.1", []), ("paper-4.4", []),
    # hysteresis entering the second state equation: the RK4 stages carry Ed·w
    ("paper-4.2", ['hysteresis.placement="state"'])])
@pytest.mark.slow
def test_paper_plant_as_expressions_matches_exact_zoh(name, overrides):
    scn, nl = _paper_plant_as_expressions(name, overrides)
    if name == "paper-4.4":
        assert len(nl.plant.switches) == 1
    for c in scn.controllers:
        a = tdeadrc.simulate(scn, c.name, record=bool(overrides))
        b = tdeadrc.simulate(nl, c.name, record=bool(overrides))
        assert (a.status != "diverged") and (b.status != "diverged")
        dy = np.max(np.abs(a.signals["y"] - b.signals["y"]))
        assert dy <= 1e-8, (c.name, dy)
        if overrides:
            assert np.max(np.abs(b.signals["w"])) > 0.1     # the forced stages ran


def test_rk4_order_four_in_closed_loop():
    # at a coarse step the plant's integration error dominates; halving the RK4 substep
    # must divide it by about 2^4 (the controller and its discretisation stay the same)
    def y_of(sub):
        scn = pendulum_scenario({**PENDULUM, "substeps": sub, "input_delay": 0.0},
                                dt=0.02, t_final=4.0)
        r = tdeadrc.simulate(scn, record=False)
        assert (r.status != "diverged")
        return r.signals["y"]

    ref = y_of(64)
    errs = [np.max(np.abs(y_of(s) - ref)) for s in (1, 2, 4)]
    assert errs[0] > 1e-9
    for e1, e2 in zip(errs, errs[1:]):
        assert 12.0 < e1 / e2 < 20.0, errs


def test_pendulum_closed_loop_converges_and_batch_is_bit_identical():
    scn = pendulum_scenario()
    r = tdeadrc.simulate(scn, record=False)
    assert (r.status != "diverged")
    assert abs(r.signals["y"][-1] - 0.5) < 5e-3
    lengths = [0.4, 0.5, 0.6]
    batch = tdeadrc.simulate_batch(scn, {"plant.params.l": lengths}, keep="y")
    assert (batch.status != 2).all()
    for i, l_ in enumerate(lengths):
        d = scn.model_dump()
        d["plant"]["params"]["l"] = l_
        one = tdeadrc.simulate(validate_scenario(d), record=False)
        assert np.array_equal(one.signals["y"], batch.y[i])
        assert one.metrics == batch.metrics_dict(i)
    assert not np.array_equal(batch.y[0], batch.y[2])   # the parameter reached the plant


def test_parameter_switch_keeps_state_and_changes_dynamics():
    base = pendulum_scenario(t_final=4.0)
    sw = pendulum_scenario({**PENDULUM, "switches": [{"t": 2.0, "params": {"l": 0.6}}]},
                           t_final=4.0)
    a = tdeadrc.simulate(base, record=False).signals["y"]
    b = tdeadrc.simulate(sw, record=False).signals["y"]
    k = 2000
    assert np.array_equal(a[:k + 1], b[:k + 1])   # identical up to the switch
    assert a[k + 50] != b[k + 50]


def test_non_finite_state_ends_the_run_as_diverged():
    # dx/dt = x^2 escapes to infinity at t = 1/x0 = 0.5 s, long before y is large in
    # double precision steps; the run must stop, never return NaN.  The constant second
    # state gives the plant the pendulum's state count, so the run takes the loop the
    # install compiled for the shipped pendulum instead of one of its own
    plant = {"kind": "nonlinear", "states": ["x", "v"], "x0": [2.0, 0.0],
             "f": ["x^2 + 0*u", "0*v"], "y": "x", "output_delay": 0.0}
    scn = pendulum_scenario(plant, t_final=2.0,
                            simulation={"dt": 0.001, "t_final": 2.0,
                                        "divergence_bound": 1e300})
    r = tdeadrc.simulate(scn)
    assert r.status == "diverged"
    assert 0.45 < r.diverged_at <= 0.51
    assert r.cause is None          # an overflow of a diverging state, not the plant's fault
    for v in r.signals.values():
        assert np.all(np.isfinite(v))


def test_python_function_plant_matches_expressions():
    def f(t, x, u, p):
        g, l_, m, b = p[0], p[1], p[2], p[3]
        return np.array([x[1], -g / l_ * np.sin(x[0]) - b / (m * l_ * l_) * x[1]
                         + u / (m * l_ * l_)])

    def h(t, x, u, p):
        return x[0]

    py = NonlinearPlant(f, h, states=["theta", "omega"], x0=[0.0, 0.0],
                        params=PENDULUM["params"], input_delay=0.02)
    scn = pendulum_scenario()
    a = tdeadrc.simulate(scn, record=False).signals["y"]
    b = tdeadrc.simulate(scn.with_plant(py), record=False).signals["y"]
    assert np.max(np.abs(a - b)) <= 1e-12


def test_python_function_numba_cannot_compile_is_one_paragraph():
    def helper(v):
        return [v]

    def f(t, x, u, p):
        return np.array(helper(x[1]))   # calls a plain Python function: numba refuses

    with pytest.raises(PlantError) as e:
        NonlinearPlant(f, lambda t, x, u, p: x[0], states=["theta", "omega"])
    msg = str(e.value)
    assert "numba cannot compile f" in msg and "\n" not in msg and len(msg) < 800


# slow: seven functions of its own compiled, uncached by design (a Python plant)
@pytest.mark.slow
def test_from_control():
    control = pytest.importorskip("control")

    def upd(t, x, u, params):
        return np.array([x[1], -params[0] / params[1] * np.sin(x[0])
                         - params[3] / (params[2] * params[1]**2) * x[1]
                         + u[0] / (params[2] * params[1]**2)])

    def out(t, x, u, params):
        return np.array([x[0]])

    sys_ = control.NonlinearIOSystem(upd, out, states=2, inputs=1, outputs=1,
                                     params=dict(PENDULUM["params"]))
    plant = NonlinearPlant.from_control(sys_)
    u = np.full(500, 0.1)
    ref = simulate_open_loop(NonlinearPlant.from_expressions(
        PENDULUM["states"], PENDULUM["f"], "theta", params=PENDULUM["params"]), u, 1e-3)
    assert np.max(np.abs(simulate_open_loop(plant, u, 1e-3) - ref)) <= 1e-12

    def bad(t, x, u, params):
        return np.array([params["g"] * x[0]])   # dict access: not under numba
    with pytest.raises(PlantError, match="numba cannot compile updfcn"):
        NonlinearPlant.from_control(control.NonlinearIOSystem(
            bad, out, states=1, inputs=1, outputs=1, params={"g": 1.0}))
    with pytest.raises(PlantError, match="NonlinearIOSystem"):
        NonlinearPlant.from_control(control.tf([1], [1, 1]))


BAD = [
    ({"f": ["omega", "-g/l*sin(thta)"]}, "plant.f[1]", "thta"),
    ({"f": ["omega", "-g/l*sin(theta"]}, "plant.f[1]", None),
    ({"x0": [0.0]}, "plant.x0", "2"),
    ({"params": {"theta": 1.0, "g": G, "l": L, "m": M, "b": B}}, "plant.params.theta",
     "both a state and a parameter"),
    ({"f": ["omega"]}, "plant.f", "expected 2"),
    ({"y": "theta + u"}, "plant.y", "depends on u"),
    ({"A": [[0.0]]}, "plant.A", "nonlinear"),
    ({"switches": [{"t": 1.0, "params": {"q": 1.0}}]}, "plant.switches[0].params.q", "q"),
]


@pytest.mark.parametrize("change,key,word", BAD)
def test_bad_plant_is_one_line_naming_the_key(change, key, word):
    with pytest.raises(ConfigError) as e:
        pendulum_scenario({**PENDULUM, **change})
    lines = str(e.value).splitlines()
    assert len(lines) == 2, lines                  # the header and one problem
    assert lines[1].strip().startswith(key), lines
    if word:
        assert word in lines[1]


def test_lti_keys_refuse_nonlinear_fields():
    with pytest.raises(ConfigError, match=r"plant\.f: only for kind"):
        validate_scenario({"name": "x", "plant": {"f": ["u"]},
                           "controllers": [{"structure": "ADRC-DI"}]})


def test_cli_bad_plant_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\n[plant]\nkind = "nonlinear"\nstates = ["x"]\n'
                    'f = ["-x + sin(u"]\ny = "x"\n[[controllers]]\nstructure = "LADRC"\n',
                    encoding="utf-8")
    from tdeadrc.cli.main import main

    # in this process: the error is found before any compiling (the console script's
    # start-up is checked in test_cli_errors)
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err
    assert "plant.f[0]" in err and "Traceback" not in err


def test_operating_point_linearisation_and_margins_match_python_control():
    import control

    from tdeadrc.analysis.freqresp import LinearLoop
    from tdeadrc.sim.build import CompileError, base_plant, operating_point

    scn = pendulum_scenario({**PENDULUM, "input_delay": 0.0})
    x, u = operating_point(scn)
    # equilibrium at θ = r: the input balances gravity, u* = m g l sin(r)
    assert x == pytest.approx([0.5, 0.0], abs=1e-12)
    assert u == pytest.approx(M * G * L * math.sin(0.5), rel=1e-12)
    A = [[0.0, 1.0], [-G / L * math.cos(0.5), -B / (M * L**2)]]   # by hand
    np.testing.assert_allclose(base_plant(scn).A, A, rtol=1e-14, atol=1e-14)
    lti = scn.model_dump()
    lti["plant"] = {"A": A, "B": [0.0, 1 / (M * L**2)], "C": [1.0, 0.0], "output_delay": 0.0}
    tf = LinearLoop(validate_scenario(lti), "LADRC").to_tf()
    gm, pm, _, wpc, wgc, _ = control.stability_margins(tf)
    m = LinearLoop(scn, "LADRC").margins()
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-9)
    assert m.gain_crossover_rad_s == pytest.approx(wgc, rel=1e-9)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(gm), rel=1e-9)
    # no equilibrium with y = r: a clear error
    nope = pendulum_scenario({**PENDULUM, "y": "sin(theta)"}, reference={"amplitude": 2.0})
    with pytest.raises(CompileError, match="no operating point"):
        operating_point(nope)


@pytest.mark.parametrize("name", ["plant-pendulum", "plant-dc-motor", "plant-two-tank",
                                  "plant-maglev"])
def test_shipped_nonlinear_plants_converge(name):
    scn = tdeadrc.load_scenario(name)
    assert scn.plant.kind == "nonlinear"
    assert {c.structure for c in scn.controllers} == {"LADRC", "ADRC-DI", "TDE-ADRC"}
    r0 = scn.reference.amplitude
    for c in scn.controllers:
        res = tdeadrc.simulate(scn, c.name, record=False)
        assert (res.status != "diverged"), (name, c.name)
        y = res.signals["y"]
        tail = y[int(0.9 * y.shape[0]):]
        assert np.max(np.abs(tail - r0)) <= 0.01 * abs(r0), (name, c.name, y[-1])


def test_plant_store_is_safe_from_two_threads():
    """Two threads building expression plants at once (a tuner's computation beside a
    notebook's run): looking through the store of parsed plants while the other thread
    inserts raised "dictionary changed size during iteration" before it was locked."""
    import sys
    import threading

    from tdeadrc.plants import nonlinear as nl

    def plant(expr, a):
        return nl.cached_expression_plant(("x",), (expr,), "x", None, (("a", float(a)),),
                                          0.0, 0.0, 1)

    for j in range(120):            # other plants in the store, looked through first
        plant(f"-a*x*{j + 3} + u", 1.0)
    errors = []

    def work(tid):
        try:
            for i in range(1, 120):  # the same expressions with new values: a miss each time
                p = plant(f"-a*x*{tid + 1} + u", tid * 1000 + i)
                assert p.params == {"a": float(tid * 1000 + i)}
        except Exception as e:  # noqa: BLE001
            errors.append(repr(e))

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)     # switch threads as often as possible
    try:
        ts = [threading.Thread(target=work, args=(t,)) for t in range(2)]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
    finally:
        sys.setswitchinterval(old)
    assert errors == []
