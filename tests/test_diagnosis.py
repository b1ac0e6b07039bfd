"""A run stopped by a non-finite value says which value, when and from what
(``tdeadrc.sim.diagnosis``), on every surface that prints a status; a finite divergence
keeps its plain "diverged at t".

Outside references: the blamed state is checked against the mathematics of the expression
written in the test (``0.3 − θ < 0`` under a square root, ``0.4 − θ ≤ 0`` under a
logarithm, ``−1 − θ² < 0``), the instant against the unperturbed run's own crossing of the
domain's edge, and the unknown input of a step against the real-time controller (a second,
independently stepped path to the same command).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import tdeadrc
from tdeadrc.cli.main import main
from tdeadrc.plants.nonlinear import NonlinearPlant
from tdeadrc.scenario.load import load_scenario

F_PEND = "-g/l*sin(theta) - b/(m*l^2)*omega + u/(m*l^2)"

SCENARIO = """\
name = "undefined-pendulum"
description = "a pendulum whose right-hand side is undefined everywhere"

[simulation]
dt = 0.001
t_final = 1.0

[reference]
amplitude = 0.5

[plant]
kind = "nonlinear"
states = ["theta", "omega"]
x0 = [0.0, 0.0]
params = { g = 9.81, l = 0.5, m = 0.2, b = 0.05 }
f = ["omega", "%s + sqrt(-1-theta^2)"]
y = "theta"
input_delay = 0.02

[[controllers]]
name = "LADRC"
structure = "LADRC"
td = { kind = "none" }
nlsef = { kind = "linear", omega_c = 4.0 }
eso = { kind = "linear", omega_o = 30.0, b0 = 20.0, design_delay = 0.02 }
law = { kind = "textbook" }
""" % F_PEND


def pendulum(*overrides: str):
    return load_scenario("plant-pendulum", ["simulation.t_final=1.5", *overrides])


@pytest.fixture(scope="module")
def bad_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("diag") / "undefined.toml"
    path.write_text(SCENARIO)
    return path


def test_cli_run_names_the_expression_and_the_time(bad_file, capsys):
    assert main(["run", str(bad_file)]) == 0
    out = capsys.readouterr().out
    assert "diverged at t = 0.000 s: plant.f[1] not finite" in out
    line = next(ln for ln in out.splitlines() if ln.startswith("LADRC: "))
    assert "plant.f[1]" in line and "sqrt(-1-theta^2)" in line and "t = 0 s" in line
    assert "theta = 0" in line and "gave nan" in line

    assert main(["run", str(bad_file), "--json"]) == 0
    run = json.loads(capsys.readouterr().out)["runs"][0]
    assert run["status"] == "diverged" and run["diverged_at"] == 0.0
    cause = run["diverged_cause"]
    assert cause["source"] == "plant" and cause["where"] == "plant.f[1]"
    assert cause["value"] == "nan" and cause["t"] == 0.0 and cause["stage"] == "a"
    assert cause["term"] == "sqrt(-theta**2 - 1)"
    th = cause["state"]["theta"]
    assert -1.0 - th ** 2 < 0                         # the square root's domain, here
    assert cause["expression"].endswith("sqrt(-1-theta^2)")


def test_compare_table_and_json_carry_the_cause(bad_file, capsys, tmp_path):
    assert main(["compare", str(bad_file), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    row = data["controllers"][0]
    assert row["status"] == "diverged"
    assert row["diverged_cause"]["where"] == "plant.f[1]"
    assert main(["compare", str(bad_file)]) == 0
    out = capsys.readouterr().out
    assert "diverged at t = 0.000 s: plant.f[1] not finite" in out
    assert "sqrt(-theta**2 - 1) is not a finite real number" in out


def test_mid_run_domain_edge_blamed_at_the_crossing():
    # the term is negligible (1e-9) while defined, so the unperturbed run crosses the
    # domain's edge theta = 0.3 at the same step
    res = tdeadrc.simulate(pendulum(f'plant.f=["omega", "{F_PEND} + 1e-9*sqrt(0.3 - theta)"]'),
                           "LADRC", record=False)
    c = res.cause
    assert res.status == "diverged" and c is not None and c.source == "plant"
    assert c.where == "plant.f[1]" and math.isnan(c.value) and c.term == "sqrt(0.3 - theta)"
    assert 0.3 - c.state["theta"] < 0 and c.note == ""
    clean = tdeadrc.simulate(pendulum(), "LADRC", record=True)
    k = int(np.flatnonzero(clean.y > 0.3)[0])          # first sample beyond the edge
    # the step from t_(k-1) carries the state across it (stage b or later sees it)
    assert abs(res.diverged_at - clean.t[k - 1]) <= 1e-3 + 1e-12
    assert res.diverged_at <= c.t <= res.diverged_at + 1e-3


def test_output_expression_blamed():
    res = tdeadrc.simulate(pendulum("plant.y=log(0.4 - theta)"), "LADRC", record=False)
    c = res.cause
    assert c is not None and c.where == "plant.y" and c.term == "log(0.4 - theta)"
    assert 0.4 - c.state["theta"] <= 0 and c.t == res.diverged_at
    assert res.status_text().endswith(": plant.y not finite")


def test_undefined_input_without_input_delay_uses_the_steps_own_input():
    # the input of the failing step is not recorded by the loop (no input delay): the
    # diagnosis recovers it, and it is the controller's first command
    scn = pendulum(f'plant.f=["omega", "{F_PEND} + 1e-9*sqrt(0.3 - u)"]', "plant.input_delay=0")
    res = tdeadrc.simulate(scn, "LADRC", record=False)
    c = res.cause
    assert c is not None and c.source == "plant" and c.term == "sqrt(0.3 - u)", c
    assert c.note == "" and 0.3 - c.u < 0
    rt = tdeadrc.realtime(scn, "LADRC")
    assert rt.step(0.5, 0.0) == c.u                   # bit for bit
    assert res.diverged_at == 0.0


@pytest.mark.slow
def test_python_function_plant_blamed():
    def f(t, x, u, p):
        return np.array([x[1], -p[0] / p[1] * np.sin(x[0]) + u / (p[2] * p[1] ** 2)
                         + 1e-9 * np.sqrt(0.3 - x[0])])

    def h(t, x, u, p):
        return x[0]

    py = NonlinearPlant(f, h, states=["theta", "omega"],
                        params={"g": 9.81, "l": 0.5, "m": 0.2}, input_delay=0.02)
    res = tdeadrc.simulate(pendulum().with_plant(py), "LADRC", record=False)
    c = res.cause
    assert c is not None and c.where == "plant.f[1]" and c.expression is None
    assert "Python function f (domega/dt)" in c.note and 0.3 - c.state["theta"] < 0


@pytest.mark.parametrize("overrides", [
    ("controllers.LADRC.nlsef.omega_c=400",),                          # loop unstable
    ('plant.f=["omega", "40*theta + u/(m*l^2)"]',                      # plant unstable
     "controllers.LADRC.nlsef.omega_c=0.1", "simulation.t_final=3"),
])
def test_finite_divergence_is_not_blamed(overrides):
    res = tdeadrc.simulate(pendulum(*overrides), "LADRC", record=False)
    assert res.status == "diverged" and res.diverged_at is not None
    assert res.cause is None
    assert res.status_text() == f"diverged at t = {res.diverged_at:.3f} s"
    assert res.summary()["diverged_cause"] is None
    assert np.all(np.isfinite(res.y))


def test_lti_divergence_is_not_blamed_on_the_plant():
    res = tdeadrc.simulate(load_scenario("paper-4.1", ["controllers.TDE-ADRC.tde.eta=50"]),
                           "TDE-ADRC", record=False)
    # an LTI plant's output leaves the bound with finite values: a plain divergence
    assert res.status == "diverged" and res.diverged_at > 0
    assert res.cause is None and res.status_text() == f"diverged at t = {res.diverged_at:.3f} s"


def test_sweep_reports_the_first_stopped_run(bad_file, tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", str(bad_file), "--grid", "nlsef.omega_c=3,4", "--out", str(out),
                 "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "first run stopped early (LADRC, nlsef.omega_c = 3)" in text
    assert "sqrt(-1-theta^2)" in text
    stop = json.loads((out / "sweep.json").read_text())["first_stopped"]
    assert stop["cause"]["where"] == "plant.f[1]" and stop["t"] == 0.0


# ---- the loop's output arrays are checked before it writes into them -------------------------

def test_undersized_output_arrays_are_refused_before_the_loop_runs():
    """The merge's heap corruption: a 4-slot effort array given to a loop that writes
    NEFF = 7 indices.  numba checks no bounds, so the write went past the buffer and glibc
    noticed later, elsewhere ("free(): invalid next size"); now it is refused first."""
    from tdeadrc.sim import loop
    from tdeadrc.sim.build import compile_run
    from tdeadrc.sim.timeresp import check_outputs, execute

    assert loop.NEFF == len(loop.EFFORT_METRICS) == 7
    scn = load_scenario("paper-4.1", ["simulation.t_final=0.5"])
    run = compile_run(scn, scn.controller("TDE-ADRC"))
    eff = np.full(4, -1.0)
    with pytest.raises(ValueError, match=r"effort: float64 array of shape \(7,\)"):
        execute(run, False, eff)
    assert np.all(eff == -1.0)                        # nothing was written
    N = run.n_steps
    ok = (np.zeros(N), np.zeros((0, loop.NREC)), np.zeros(loop.NEFF))
    check_outputs(N, *ok)
    for i, bad in ((0, np.zeros(N - 1)), (1, np.zeros((N, loop.NREC - 1))),
                   (2, np.zeros(loop.NEFF, dtype=np.float32))):
        args = list(ok)
        args[i] = bad
        with pytest.raises(ValueError):
            check_outputs(N, *args)
    done, _, _ = execute(run, False, np.zeros(loop.NEFF))
    assert done == N
