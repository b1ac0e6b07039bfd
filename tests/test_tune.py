"""Tuning: bounds checks, determinism, interruption, and the paper's GA step re-done."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import tdeadrc
from tdeadrc.cli.main import main
from tdeadrc.scenario.config import ConfigError
from tdeadrc.studies.tune import (
    BoundWarning,
    GAOptions,
    TuneError,
    genetic_algorithm,
    parse_objective,
    parse_param,
    tune,
)

PAPER = {"c": 0.7645, "h1": 1.0831, "r": 56.0350, "g0": 0.3097, "b0": 3.1303, "b0dc": 1.0314}
BOUNDS = {"c": (0.1, 3.0), "h1": (0.1, 3.0), "r": (1.0, 100.0), "g0": (0.05, 1.0),
          "b0": (0.5, 10.0), "b0dc": (0.5, 2.0)}


def test_parse_param_and_bounds():
    assert parse_param("c=0.1:5") == ("c", 0.1, 5.0)
    assert parse_param("tde.eta=1e-4:0.5") == ("tde.eta", 1e-4, 0.5)
    for bad, msg in [("c=5:1", "inverted"), ("c=1:1", "empty"), ("c=a:b", "not two numbers"),
                     ("c", "NAME=LOW:HIGH"), ("c=1", "NAME=LOW:HIGH"),
                     ("c=0:inf", "finite")]:
        with pytest.raises(ConfigError, match=msg):
            parse_param(bad)


def test_parse_objective():
    names = ("itae", "iae", "overshoot")
    assert parse_objective("itae", names) == {"itae": 1.0}
    assert parse_objective("itae + 0.5*overshoot", names) == {"itae": 1.0, "overshoot": 0.5}
    assert parse_objective("1e-2*iae+itae", names) == {"iae": 0.01, "itae": 1.0}
    with pytest.raises(ConfigError, match="unknown index 'itea'"):
        parse_objective("itea", names)
    with pytest.raises(ConfigError, match="cannot read term"):
        parse_objective("itae*2", names)


def test_bad_input_is_refused_before_any_run(paper_scenario):
    scn = paper_scenario("paper-4.1")
    calls = []
    kw = dict(controller="ADRC-DI", callback=calls.append, maxiter=1, popsize=2)
    with pytest.raises(ConfigError, match="'nlsef.x'"):
        tune(scn, {"nlsef.x": (0.1, 1.0)}, **kw)
    with pytest.raises(ConfigError, match="parameter c: bounds .* inverted"):
        tune(scn, {"c": (2.0, 1.0)}, **kw)
    with pytest.raises(ConfigError, match=r"parameter c \(nlsef.c\): low bound 0.0"):
        tune(scn, {"c": (0.0, 1.0)}, **kw)
    with pytest.raises(ConfigError, match=r"tde.L.*midpoint 0.0015"):
        tune(scn, {"L": (0.001, 0.002)}, **{**kw, "controller": "TDE-ADRC"})
    with pytest.raises(ConfigError, match="given twice"):
        tune(scn, {"c": (0.1, 1.0), "nlsef.c": (0.1, 1.0)}, **kw)
    with pytest.raises(ConfigError, match="unknown index"):
        tune(scn, {"c": (0.1, 1.0)}, objective="speed", **kw)
    with pytest.raises(ConfigError, match="method"):
        tune(scn, {"c": (0.1, 1.0)}, method="pso", **kw)
    assert calls == []


def test_ga_defaults_follow_matlab():
    o = GAOptions().resolved(6)
    assert (o.population, o.elite, o.max_generations) == (200, 10, 600)
    assert (o.crossover_fraction, o.stall_generations, o.function_tolerance) == (0.8, 50, 1e-6)
    o = GAOptions().resolved(3)
    assert (o.population, o.elite, o.max_generations) == (50, 3, 300)


def test_ga_minimises_and_stalls():
    rng = np.random.default_rng(3)
    lo, hi = np.array([-5.0, -5.0]), np.array([5.0, 5.0])
    x, f, stop, gens = genetic_algorithm(lambda X: ((X - 1.5) ** 2).sum(axis=1), lo, hi, rng)
    assert np.allclose(x, 1.5, atol=0.05) and f < 1e-2
    assert stop == "stall" and gens < 300


@pytest.mark.parametrize("method", ["de", "ga"])
def test_seeded_search_is_deterministic(paper_scenario, method):
    scn = paper_scenario("paper-4.1")
    kw = dict(controller="ADRC-DI", method=method, maxiter=3,
              popsize=5 if method == "de" else 12)
    a = tune(scn, {"c": (0.3, 1.5), "h1": (0.3, 2.0)}, seed=7, **kw)
    b = tune(scn, {"c": (0.3, 1.5), "h1": (0.3, 2.0)}, seed=7, **kw)
    c = tune(scn, {"c": (0.3, 1.5), "h1": (0.3, 2.0)}, seed=8, **kw)
    assert a.best == b.best and a.objective == b.objective
    assert [h["best"] for h in a.history] == [h["best"] for h in b.history]
    assert a.best != c.best
    assert a.replay() == a.objective


def test_non_converged_candidates_are_penalised_never_reported(paper_scenario, tmp_path):
    scn = paper_scenario("paper-4.1")
    # most of this range diverges (eta = 5 does), the low end does not
    probe = tdeadrc.simulate_batch(scn, {"eta": [0.1, 5.0]}, controller="TDE-ADRC")
    assert probe.status_names() == ["converged", "diverged"]
    # every candidate diverges: no result (a penalty is not one), but the reason
    with pytest.raises(TuneError, match=r"^no candidate converged in 10 runs "
                                        r"\(10 diverged\)$"):
        tune(scn, {"eta": (2.0, 5.0)}, controller="TDE-ADRC", maxiter=1, popsize=5,
             penalty=1e6, out=tmp_path)
    data = json.loads((tmp_path / "tune.json").read_text())
    assert data["objective"] is None and data["best"] == {}
    assert data["candidates"]["diverged"] == 10
    assert all(h["best"] is None for h in data["history"])
    # a range with a converging low end: the search ends on a converged candidate
    res = tune(scn, {"eta": (0.05, 3.0)}, controller="TDE-ADRC", maxiter=2, popsize=10,
               penalty=1e6)
    assert res.nfev == 10 * 3
    assert np.isfinite(res.objective) and res.objective < 1e6
    assert res.metrics["itae"] == res.objective
    assert res.candidates["converged"] > 0 and sum(res.candidates.values()) == 30
    again = tdeadrc.simulate_batch(scn, {"eta": [res.best["eta"]]}, controller="TDE-ADRC")
    assert again.status_names() == ["converged"]


def test_oscillating_candidates_do_not_count(paper_scenario):
    # paper-4.1 with a 1 s plant delay: every controller oscillates or diverges, with
    # finite ITAE values (up to 4e4) that a search must not take for a result
    scn = tdeadrc.load_scenario("paper-4.1", ["plant.output_delay=1.0"])
    probe = tdeadrc.simulate_batch(scn, {"c": [0.76, 0.77]}, controller="ADRC-DI")
    assert probe.status_names() == ["oscillating"] * 2
    assert np.isfinite(probe.metric("itae")).all()
    with pytest.raises(TuneError, match=r"^no candidate converged in 10 runs "
                                        r"\(10 oscillating\)$"):
        tune(scn, {"c": (0.76, 0.77)}, controller="ADRC-DI", maxiter=1, popsize=5)


def test_all_candidates_invalid_says_why(paper_scenario, capsys, tmp_path):
    scn = paper_scenario("paper-4.1")
    # L's bounds and midpoint are whole samples, almost nothing in between is
    with pytest.raises(TuneError, match=r"^all 10 candidates invalid: tde.L = 0\.00\d+ s is "
                                        r"not a whole number of steps of dt = 0\.001 s"):
        tune(scn, {"L": (0.001, 0.003)}, controller="TDE-ADRC", maxiter=1, popsize=3, seed=1)
    rc = main(["tune", "paper-4.1", "--controller", "TDE-ADRC", "--param", "L=0.001:0.003",
               "--maxiter", "1", "--popsize", "3", "--seed", "1", "--quiet",
               "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert rc == 1
    assert err.startswith("tdeadrc tune: error: all 10 candidates invalid: tde.L = ")
    assert len(err.splitlines()) == 1 and "whole number of steps" in err
    assert "Traceback" not in err


def test_best_on_a_bound_warns(paper_scenario, capsys, tmp_path):
    scn = paper_scenario("paper-4.1")
    # ITAE grows with eta on this range, so the bounded polish (L-BFGS-B) ends on the bound
    with pytest.warns(BoundWarning, match=r"eta = 0\.0001 on its lower bound"):
        res = tune(scn, {"eta": (1e-4, 1e-3)}, controller="TDE-ADRC", maxiter=5,
                   popsize=5, seed=0, polish=True)
    assert res.on_bound == ["eta"] and res.best["eta"] == 1e-4
    probe = tdeadrc.simulate_batch(scn, {"eta": [1e-4, 5.5e-4, 1e-3]}, controller="TDE-ADRC")
    itae = probe.metric("itae")
    assert itae[0] < itae[1] < itae[2]
    rc = main(["tune", "paper-4.1", "--controller", "TDE-ADRC", "--param", "eta=1e-4:1e-3",
               "--maxiter", "5", "--popsize", "5", "--polish", "--quiet",
               "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 0 and len(err) == 1
    assert err[0].startswith("tdeadrc tune: warning: best point on a bound: eta = 0.0001 on "
                             "its lower bound")
    with warnings.catch_warnings():
        warnings.simplefilter("error", BoundWarning)
        inner = tune(scn, {"c": (0.3, 1.5)}, controller="ADRC-DI", maxiter=3, popsize=5)
    assert inner.on_bound == []


def test_interrupt_keeps_best_so_far(paper_scenario, tmp_path):
    scn = paper_scenario("paper-4.1")
    seen = []

    def cb(p):
        seen.append(p.best)
        if p.generation == 2:
            raise KeyboardInterrupt

    res = tune(scn, {"c": (0.3, 1.5), "h1": (0.3, 2.0)}, controller="ADRC-DI", popsize=5,
               seed=1, callback=cb, out=tmp_path)
    assert res.interrupted and res.generations == 2 and res.nfev == 30
    assert res.objective == min(seen) and res.best
    data = json.loads((tmp_path / "tune.json").read_text())
    assert data["stop"] == "interrupted" and data["objective"] == res.objective
    assert data["best"] == res.best
    assert (tmp_path / "convergence.png").stat().st_size > 0
    assert res.replay() == res.objective


def test_failure_midway_writes_best_then_raises(paper_scenario, tmp_path):
    scn = paper_scenario("paper-4.1")

    def cb(p):
        if p.generation == 1:
            raise RuntimeError("node lost")

    with pytest.raises(RuntimeError, match="node lost"):
        tune(scn, {"c": (0.3, 1.5)}, controller="ADRC-DI", popsize=5, callback=cb,
             out=tmp_path, method="ga")
    data = json.loads((tmp_path / "tune.json").read_text())
    assert data["stop"].startswith("failed: RuntimeError") and data["best"]["c"] > 0


def _paper_itae(scn) -> float:
    return tdeadrc.simulate(scn, "ADRC-DI", record=False).metrics["itae"]


def test_retuned_paper_gains_beat_the_paper(paper_scenario, tmp_path):
    """Reduced version of the paper's GA step (the full run is benchmarks/bench_ga.py)."""
    scn = paper_scenario("paper-4.1")
    for k, (lo, hi) in BOUNDS.items():
        assert lo < PAPER[k] < hi
    paper = _paper_itae(scn)
    res = tune(scn, BOUNDS, controller="ADRC-DI", objective="itae", horizon=20.0, seed=0,
               popsize=10, maxiter=25, out=tmp_path)
    assert res.objective <= paper, (res.objective, paper)
    assert res.replay() == res.objective
    assert res.metrics["itae"] == res.objective
    data = json.loads((tmp_path / "tune.json").read_text())
    assert data["config"]["params"]["b0dc"]["path"] == "law.b0dc"
    assert data["best_paths"]["law.g0"] == res.best["g0"]


def test_tune_cli(tmp_path, capsys):
    out = tmp_path / "t"
    rc = main(["tune", "paper-4.1", "--controller", "ADRC-DI", "--param", "c=0.5:1.0",
               "--param", "h1=0.5:1.5", "--maxiter", "2", "--popsize", "3", "--seed", "4",
               "--out", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "itae" in text and "scenario's own values: 0.59" in text
    data = json.loads((out / "tune.json").read_text())
    assert data["seed"] == 4 and set(data["best"]) == {"c", "h1"}


@pytest.mark.parametrize("argv, msg", [
    (["--param", "c=2:1"], "inverted"),
    (["--param", "nlsef.q=0:1"], "nlsef.q"),
    (["--param", "c=0:1"], "low bound 0.0"),
    ([], "at least one --param"),
])
def test_tune_cli_bad_input(argv, msg, capsys, tmp_path):
    rc = main(["tune", "paper-4.1", "--controller", "ADRC-DI", "--out", str(tmp_path)] + argv)
    assert rc == 2
    assert msg in capsys.readouterr().err
    assert not (tmp_path / "tune.json").exists()


def test_tune_cli_needs_a_controller(capsys):
    assert main(["tune", "paper-4.1", "--param", "c=0.1:1"]) == 2
    assert "--controller" in capsys.readouterr().err


# slow: the shipped example end to end, in a process of its own
@pytest.mark.slow
def test_tune_example_runs(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "examples" / "tune_paper_gains.py"
    proc = subprocess.run([sys.executable, str(script), "--maxiter", "2", "--out",
                           str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "paper's gains: 0.59" in proc.stdout
    assert (tmp_path / "tune.json").exists()
