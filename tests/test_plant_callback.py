"""A nonlinear plant's compiled step is an argument of a loop compiled once per structure
(tdeadrc.plants.callback): a new expression compiles no loop, and no number (parameters,
gains, delays, a batch over parameters) compiles anything at all."""

from __future__ import annotations

import numpy as np
import pytest

import tdeadrc
from tdeadrc.scenario.config import validate_scenario
from tdeadrc.sim import loop
from tdeadrc.sim.build import compile_run


def _pendulum(extra: str = "", alone: bool = True, t_final: float = 0.3, **plant
              ) -> tdeadrc.Scenario:
    d = tdeadrc.load_scenario("plant-pendulum", [f"simulation.t_final={t_final}"]).model_dump()
    d["plant"]["f"][1] += extra
    d["plant"].update(plant)
    if alone:
        d["controllers"] = [c for c in d["controllers"] if c["name"] == "TDE-ADRC"]
    return validate_scenario(d)


def _compilations(dispatcher) -> int:
    # versions compiled in this process (a version loaded from the disk cache is a hit)
    return sum(dispatcher.stats.cache_misses.values())


def test_new_expression_reuses_the_compiled_loop():
    first = compile_run(s := _pendulum(), s.controller("TDE-ADRC"))
    tdeadrc.simulate(s, "TDE-ADRC", record=False)
    loop_fn = first.kernel.dispatcher
    before = (_compilations(loop_fn), len(loop_fn.overloads))
    # new text, same order: a new plant module with its own compiled functions
    edited = _pendulum(" + 1e-300*sin(omega)")
    run = compile_run(edited, edited.controller("TDE-ADRC"))
    assert isinstance(run.kernel, loop.PlantLoop)
    assert run.kernel.dispatcher is loop_fn
    assert run.kernel.bound_args != first.kernel.bound_args
    res = tdeadrc.simulate(edited, "TDE-ADRC", record=False)
    assert res.status != "diverged" and np.all(np.isfinite(res.y))
    assert (_compilations(loop_fn), len(loop_fn.overloads)) == before


def test_numbers_never_compile():
    base = _pendulum()
    kernel = compile_run(base, base.controller("TDE-ADRC")).kernel
    tdeadrc.simulate(base, "TDE-ADRC", record=False)
    loop_fn = kernel.dispatcher
    before = (_compilations(loop_fn), len(loop_fn.overloads))
    others = [
        _pendulum(params={"g": 9.7, "l": 0.45, "m": 0.25, "b": 0.07}),
        _pendulum(input_delay=0.035, output_delay=0.004),
        _pendulum(x0=[0.1, -0.2], substeps=3),
        tdeadrc.load_scenario("plant-pendulum", ["simulation.t_final=0.3"]).model_copy(),
    ]
    for scn in others:
        name = "TDE-ADRC"
        run = compile_run(scn, scn.controller(name))
        if len(scn.controllers) == 1:   # same structure and order: the very same loop
            assert run.kernel is kernel
        assert run.kernel.dispatcher is loop_fn or run.level == "family"
        tdeadrc.simulate(scn, name, record=False)
    # a gain and a parameter varied over a batch
    batch = tdeadrc.simulate_batch(base, {"plant.params.m": [0.18, 0.2, 0.22],
                                          "tde.eta": [0.04, 0.05, 0.06]},
                                   controller="TDE-ADRC")
    assert batch.valid.all() and batch.steps.tolist() == [batch.steps[0]] * 3
    assert (_compilations(loop_fn), len(loop_fn.overloads)) == before


def test_a_parameter_that_makes_the_run_diverge_compiles_nothing():
    # a stopped run is diagnosed by replaying the plant (tdeadrc.sim.diagnosis): through
    # the compiled functions the loop itself called, so the first divergence of a plant
    # compiles nothing either (it used to compile the module's array step and output)
    from numba.core import event

    extra = " + 1e-300*sin(omega)*0.918273"      # this test's own plant module
    base = _pendulum(extra, t_final=2.0)
    assert tdeadrc.simulate(base, "TDE-ADRC", record=False).status == "converged"
    compiled = []

    class Count(event.Listener):
        def on_start(self, ev):
            pass

        def on_end(self, ev):
            compiled.append(ev.data["dispatcher"].py_func.__qualname__)

    # a negative mass turns the input gain's sign: the loop feeds back positively
    flipped = _pendulum(extra, t_final=2.0, params={"g": 9.81, "l": 0.5, "m": -0.2, "b": 0.05})
    with event.install_listener("numba:compile", Count()):
        res = tdeadrc.simulate(flipped, "TDE-ADRC", record=False)
    # stopped at the divergence bound: the stopped run was diagnosed (a plain divergence)
    assert res.status == "diverged" and res.diverged_at < 2.0 and res.cause is None
    assert compiled == []
    mod = flipped.plant.nonlinear().module()
    assert not mod._advance.overloads and not mod.plant_h.overloads


def test_plant_loop_same_floats_as_the_open_loop_step():
    # the closed loop calls the plant through pointers, the open-loop response through
    # the plant module's array functions: fed the closed loop's recorded plant input,
    # the open-loop response repeats its output bit for bit
    scn = _pendulum(input_delay=0.0)
    res = tdeadrc.simulate(scn, "TDE-ADRC")
    nl = scn.plant.nonlinear()
    from tdeadrc.plants.nonlinear import simulate_open_loop

    up = np.asarray(res.signals["u_p"], dtype=float)
    y_ol = simulate_open_loop(nl, up, scn.simulation.dt)
    y_cl = np.asarray(res.signals["y"], dtype=float)
    assert np.array_equal(y_ol, y_cl)


def test_plant_calls_repeat_the_closed_loop_and_the_textbook_step():
    # PlantCalls calls the loop's own compiled output and step from Python: replaying
    # the recorded plant input gives the measured output bit for bit, and one step is
    # the textbook RK4 of the pendulum (written out here)
    import math

    from tdeadrc.plants.callback import PlantCalls
    from tdeadrc.sim.build import compile_run

    scn = _pendulum(input_delay=0.0)
    res = tdeadrc.simulate(scn, "TDE-ADRC")
    run = compile_run(scn, scn.controller("TDE-ADRC"))
    nl = scn.plant.nonlinear()
    calls = PlantCalls(nl.module(), run.seg_P, run.plant.Ed)
    dt = scn.simulation.dt
    up = np.asarray(res.signals["u_p"], dtype=float)
    y = np.asarray(res.signals["y"], dtype=float)
    N = up.shape[0]
    xs = np.zeros((N, 2))
    calls.trajectory(np.array(nl.x0, dtype=float), [0] * (N - 1), up[:N - 1].tolist(),
                     [0.0] * (N - 1), dt, xs)
    assert np.all(np.isfinite(xs))
    for k in range(N):
        # the output of step k sees the input held over the step before
        assert calls.output(0, xs[k], k * dt, up[k - 1] if k > 0 else 0.0) == y[k]

    g, l, m, b = 9.81, 0.5, 0.2, 0.05

    def f(z, u):
        return np.array([z[1], -g / l * math.sin(z[0]) - b / (m * l**2) * z[1]
                         + u / (m * l**2)])

    z, u = np.array([0.3, -1.2]), 0.7
    k1 = f(z, u)
    k2 = f(z + 0.5 * dt * k1, u)
    k3 = f(z + 0.5 * dt * k2, u)
    k4 = f(z + dt * k3, u)
    step = np.zeros((2, 2))
    calls.trajectory(z, [0], [u], [0.0], dt, step)
    np.testing.assert_allclose(step[1], z + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4),
                               rtol=1e-15, atol=1e-15)
    assert calls.output(0, z, 0.0, u) == 0.3
    with pytest.raises(IndexError, match="segment 5 of 1"):
        calls.output(5, z, 0.0, u)


@pytest.mark.slow
def test_a_large_batch_splices_the_plant_and_gives_the_same_floats(monkeypatch):
    # past loop.STRUCTURE_STEPS steps a batch takes the loop with the plant's step spliced
    # in (no indirect calls); its numbers are those of the shared loop bit for bit
    from tdeadrc.scenario.fields import resolve_field
    from tdeadrc.sim.batch import prepare, run_prepared

    scn = _pendulum()
    ctrl = scn.controller("TDE-ADRC")
    values = np.array([[0.18], [0.2], [0.22]])
    refs = [resolve_field(scn, ctrl, "plant.params.m")]
    small, _, _ = prepare(scn, ctrl, refs, values, "raise")
    monkeypatch.setattr(loop, "STRUCTURE_STEPS", 3 * small.n_steps)
    big, _, _ = prepare(scn, ctrl, refs, values, "raise")
    assert isinstance(small.kernel, loop.PlantLoop)
    assert not isinstance(big.kernel, loop.PlantLoop)
    done_s, met_s, st_s, y_s, _ = run_prepared(small, "y")
    done_b, met_b, st_b, y_b, _ = run_prepared(big, "y")
    assert np.array_equal(y_s, y_b) and np.array_equal(met_s, met_b, equal_nan=True)
    assert np.array_equal(done_s, done_b) and np.array_equal(st_s, st_b)
