"""Tuning for deployable designs: effort indices, objective expressions, constraints with
margins, plant variants, the Pareto front, and the tune -> tuned.toml -> run round trip."""

from __future__ import annotations

import json
import sys
import warnings

import numpy as np
import pytest

import tdeadrc
from tdeadrc.cli.main import main
from tdeadrc.scenario.config import ConfigError
from tdeadrc.scenario.load import load_scenario, with_values
from tdeadrc.sim.batch import simulate_batch
from tdeadrc.studies.objective import Constraint, Expression
from tdeadrc.studies.tune import TuneError, tune

P = {"omega_c": (5.0, 40.0), "b0": (150.0, 600.0)}
SMALL = dict(controller="LADRC", seed=3, maxiter=3, popsize=4, horizon=1.5)


@pytest.fixture(scope="module")
def motor():
    return load_scenario("dc-motor")


def _quiet(fn, *a, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*a, **kw)


def test_effort_indices_match_the_recorded_command(motor):
    # independent transcription of the definitions on the recorded u and u_sat channels
    scn = motor
    for name in ("LADRC", "TDE-ADRC"):
        r = tdeadrc.simulate(scn, name)
        us, u = r.signals["u_sat"], r.signals["u"]
        dt = scn.simulation.dt
        assert r.metrics["peak_u"] == pytest.approx(np.max(np.abs(us)), rel=0, abs=0)
        assert r.metrics["tv_u"] == pytest.approx(np.sum(np.abs(np.diff(us))), rel=1e-12)
        assert r.metrics["int_u2"] == pytest.approx(np.sum(us ** 2) * dt, rel=1e-12)
        assert r.metrics["sat_time"] == pytest.approx(np.count_nonzero(u != us) * dt)
    b = simulate_batch(scn, {"b0": [250.0]}, controller="LADRC")
    one = tdeadrc.simulate(scn, "LADRC", record=False)
    for k in ("peak_u", "tv_u", "int_u2", "sat_time"):
        assert b.metric(k)[0] == one.metrics[k]          # bit for bit


def test_sat_time_counts_steps_at_the_limit(motor):
    scn = with_values(motor, {"controllers.LADRC.saturation.enabled": True,
                              "controllers.LADRC.saturation.u_max": 0.5,
                              "controllers.LADRC.saturation.u_min": -0.5})
    r = tdeadrc.simulate(scn, "LADRC")
    us, u = r.signals["u_sat"], r.signals["u"]
    assert r.metrics["peak_u"] <= 0.5
    assert r.metrics["sat_time"] == pytest.approx(np.count_nonzero(u != us) * 0.001)
    assert r.metrics["sat_time"] > 0


def test_expressions_are_parsed_safely():
    names = ("itae", "tv_u", "delay_margin")
    e = Expression.parse("itae + 0.01*tv_u - max(delay_margin, 0.02)^2", names)
    v = e({"itae": np.array([1.0, 2.0]), "tv_u": np.array([10.0, 0.0]),
           "delay_margin": np.array([0.01, 0.1])})
    np.testing.assert_allclose(v, [1.0 + 0.1 - 0.02 ** 2, 2.0 - 0.1 ** 2])
    for bad in ("__import__('os').system('true')", "itae; 1", "itae.real", "lambda: 1"):
        with pytest.raises(ConfigError):
            Expression.parse(bad, names)
    with pytest.raises(ConfigError, match="unknown index 'itea'; did you mean itae"):
        Expression.parse("itea", names)
    c = Constraint.parse("delay_margin >= 0.05", names)
    assert c.holds({"delay_margin": np.array([0.05, 0.049, np.nan])}).tolist() == [
        True, False, False]
    with pytest.raises(ConfigError, match="OP"):
        Constraint.parse("delay_margin", names)


def test_constraints_are_met_by_the_returned_design(motor):
    req = ["delay_margin >= 0.05", "peak_u <= 1.5"]
    res = _quiet(tune, motor, P, require=req, **SMALL)
    r = res.simulate()
    assert r.converged
    # independent check of the effort constraint on the recorded command
    assert np.max(np.abs(r.signals["u_sat"])) <= 1.5
    m = res.margins()
    assert m.closed_loop_stable is True and m.delay_margin_s >= 0.05
    assert res.tuned_margins["delay_margin"] == pytest.approx(m.delay_margin_s)
    # the unconstrained optimum of the same search is better or equal (constraints cost)
    free = _quiet(tune, motor, P, **SMALL)
    assert free.objective <= res.objective
    assert res.config["margins"]["evaluations"] > 0


def test_no_feasible_candidate_raises(motor, tmp_path):
    with pytest.raises(TuneError, match="no candidate meets the constraints"):
        _quiet(tune, motor, P, require="delay_margin >= 10", out=tmp_path, **SMALL)
    data = json.loads((tmp_path / "tune.json").read_text())
    assert data["best"] == {} and not (tmp_path / "tuned.toml").exists()


def test_variants_aggregate_worst_and_mean(motor):
    # the controller is the nominal design on every variant: its design delay, derived
    # from the plant's delay, keeps the nominal value (a variant's single run with the
    # design delay held is the reference), it does not follow each variant's delay
    v = ["plant.input_delay=0.025", "plant.input_delay=0.015"]
    worst = _quiet(tune, motor, P, variants=v, aggregate="worst", **SMALL)
    mean = _quiet(tune, motor, P, variants=v, aggregate="mean", **SMALL)
    nominal = motor.controller("LADRC").eso.design_delay
    for res, agg in ((worst, max), (mean, lambda xs: sum(xs) / len(xs))):
        assert res.config["held_nominal"] == {"eso.design_delay": nominal}
        tuned = res.scenario()
        vals, follow = [], []
        for d in (None, 0.025, 0.015):
            s = tuned if d is None else with_values(
                tuned, {"plant.input_delay": d, "controllers.LADRC.eso.design_delay": nominal})
            r = tdeadrc.simulate(s, "LADRC", record=False)
            assert r.converged
            vals.append(r.metrics["itae"])
            f = tuned if d is None else with_values(tuned, {"plant.input_delay": d})
            follow.append(tdeadrc.simulate(f, "LADRC", record=False).metrics["itae"])
        assert res.objective == pytest.approx(agg(vals), rel=1e-12)
        # the check can tell: a controller told each variant's delay scores otherwise
        assert agg(follow) != pytest.approx(agg(vals), rel=1e-9)
    with pytest.raises(ConfigError, match="tuned field"):
        tune(motor, P, variants=["eso.b0=300"], **SMALL)
    with pytest.raises(ConfigError, match="aggregate"):
        tune(motor, P, aggregate="median", **SMALL)


def test_tuned_toml_round_trip(tmp_path, capsys):
    out = tmp_path / "t"
    rc = main(["tune", "dc-motor", "--controller", "LADRC", "--param", "omega_c=5:40",
               "--param", "b0=150:600", "--objective", "itae + 0.001*tv_u",
               "--require", "phase_margin >= 30", "--maxiter", "2", "--popsize", "4",
               "--horizon", "1.5", "--out", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "tuned margins" in text and "on a bound:" in text and "tuned.toml" in text
    data = json.loads((out / "tune.json").read_text())
    # tuned.toml is the shipped file's text with the tuned keys changed, nothing else: the
    # tuning horizon is not written (the header says it), so the objective is reproduced
    # over that horizon
    from tdeadrc.scenario.load import _shipped_text

    shipped = _shipped_text("dc-motor").splitlines()
    tuned = (out / "tuned.toml").read_text().splitlines()
    assert tuned[0].startswith("# tuned by tdeadrc tune") and tuned[1].startswith("#   over")
    diff = [(a, b) for a, b in zip(shipped, tuned[2:]) if a != b]
    assert len(tuned) == len(shipped) + 2 and len(diff) == 2, diff
    assert diff[0][0] == "nlsef = { omega_c = 12.5 }" and diff[1][0] == "eso = { b0 = 250.0 }"
    scn = load_scenario(out / "tuned.toml", ["simulation.t_final=1.5", "metrics.horizon=1.5"])
    r = tdeadrc.simulate(scn, "LADRC", record=False)
    assert r.metrics["itae"] + 0.001 * r.metrics["tv_u"] == data["objective"]   # exactly
    for k, v in data["best_paths"].items():
        assert scn.controller("LADRC").model_dump()[k.split(".")[0]][k.split(".")[1]] == v
    # re-tuning tuned.toml on another parameter, and --set on a source of derived values
    assert main(["run", str(out / "tuned.toml"), "--set",
                 "controllers.LADRC.nlsef.omega_c=11.0"]) == 0
    assert main(["tune", str(out / "tuned.toml"), "--controller", "LADRC", "--param",
                 "omega_o=40:120", "--maxiter", "1", "--popsize", "3", "--horizon", "1.0",
                 "--out", str(tmp_path / "t2"), "--quiet"]) == 0
    again = (tmp_path / "t2" / "tuned.toml").read_text()
    assert again.count("# tuned by tdeadrc") == 1 and "omega_o = " in again
    assert load_scenario(tmp_path / "t2" / "tuned.toml").controller("LADRC").nlsef.omega_c \
        == data["best_paths"]["nlsef.omega_c"]
    assert main(["margins", str(out / "tuned.toml"), "--controller", "LADRC"]) == 0
    assert main(["show", str(out / "tuned.toml")]) == 0
    assert main(["run", str(out / "tuned.toml"), "--out", str(tmp_path / "run")]) == 0
    assert main(["sweep", str(out / "tuned.toml"), "--controller", "LADRC", "--grid",
                 "b0=200,300", "--out", str(tmp_path / "sw"), "--quiet"]) == 0


def test_pareto_front_is_non_dominated_and_converged(motor, tmp_path):
    pytest.importorskip("pymoo")
    from tdeadrc.studies.pareto import pareto

    res = pareto(motor, P, "itae,-delay_margin", controller="LADRC", pop_size=8,
                 generations=3, seed=1, horizon=1.5, out=tmp_path)
    assert len(res) >= 2
    F = np.column_stack([res.F[:, 0], -res.F[:, 1]])          # both minimised
    for i in range(len(res)):                                  # brute-force dominance
        for j in range(len(res)):
            assert not (np.all(F[j] <= F[i]) and np.any(F[j] < F[i]))
    for i in range(len(res)):
        r = tdeadrc.simulate(res.scenario(i), "LADRC", record=False)
        assert r.converged and r.metrics["itae"] == res.F[i, 0]
        assert res.F[i, 1] > 0
    for name in ("pareto.csv", "pareto.json", "pareto.png"):
        assert (tmp_path / name).exists()


def test_pareto_without_pymoo_is_a_clear_error(motor, monkeypatch):
    from tdeadrc.studies.pareto import pareto

    monkeypatch.setitem(sys.modules, "pymoo", None)
    monkeypatch.setitem(sys.modules, "pymoo.algorithms.moo.nsga2", None)
    with pytest.raises(ConfigError, match=r"pymoo.*tdeadrc\[pareto\]"):
        pareto(motor, P, "itae,-delay_margin", controller="LADRC")


def test_step_info_matches_python_control(motor):
    control = pytest.importorskip("control")
    for name in ("LADRC", "TDE-ADRC"):
        r = tdeadrc.simulate(motor, name)
        ours = r.step_info()
        ref = control.step_info(r.y, T=r.t)
        assert set(ours) == set(ref)
        for k, v in ref.items():
            assert ours[k] == pytest.approx(v, rel=1e-12, abs=1e-15), k
        ref1 = control.step_info(r.y, T=r.t, yfinal=1.0, SettlingTimeThreshold=0.05)
        ours1 = r.step_info(yfinal=1.0, settling_threshold=0.05)
        for k, v in ref1.items():
            assert ours1[k] == pytest.approx(v, rel=1e-12, abs=1e-15), k


def test_result_plot_returns_the_figure(motor):
    import matplotlib.pyplot as plt

    r = tdeadrc.simulate(motor, "LADRC")
    fig = r.plot(observer=True)
    try:
        assert len(fig.axes) == 3
        np.testing.assert_array_equal(fig.axes[0].lines[0].get_ydata(), r.y)
        np.testing.assert_array_equal(fig.axes[1].lines[1].get_ydata(), r.signals["u_sat"])
    finally:
        plt.close(fig)


def test_result_to_pandas(motor, tmp_path):
    pd = pytest.importorskip("pandas")
    r = tdeadrc.simulate(motor, "LADRC")
    df = r.to_pandas()
    assert df.index.name == "t"
    np.testing.assert_array_equal(df.index.to_numpy(), r.t)
    assert list(df.columns) == list(r.signals)
    for name, values in r.signals.items():
        np.testing.assert_array_equal(df[name].to_numpy(), values)
    # the same table as the CSV file, read by pandas' own reader
    r.to_csv(tmp_path / "r.csv")
    pd.testing.assert_frame_equal(df, pd.read_csv(tmp_path / "r.csv", index_col="t"),
                                  check_exact=True)


def test_result_to_pandas_without_pandas_says_how(motor, monkeypatch):
    r = tdeadrc.simulate(motor, "LADRC")
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now fails
    with pytest.raises(ModuleNotFoundError, match=r"tdeadrc\[pandas\]"):
        r.to_pandas()


def _trap(f, t):
    trap = getattr(np, "trapezoid", None) or np.trapz
    return float(trap(f, t))


def test_windowed_indices_of_a_run_match_numpy(motor):
    scn = with_values(motor, {"metrics.windows": {"late": [1.0, 2.5]}})
    res = tdeadrc.simulate(scn, "LADRC")
    sel = (res.t >= 1.0 - 1e-12) & (res.t <= 2.5 + 1e-12)
    t, e = res.t[sel], (res.signals["r"] - res.y)[sel]
    assert res.metrics["itae_late"] == pytest.approx(_trap(t * abs(e), t), rel=1e-9)
    assert res.metrics["iae_late"] == pytest.approx(_trap(abs(e), t), rel=1e-9)
    assert res.metrics["ise_late"] == pytest.approx(_trap(e**2, t), rel=1e-9)
    # the whole-run indices are unchanged by adding a window
    assert {k: v for k, v in res.metrics.items() if "late" not in k} == \
        tdeadrc.simulate(motor, "LADRC").metrics


def test_window_table_is_validated(motor):
    for win, word in [({"w": [2.0, 1.0]}, "t0 must be < t1"),
                      ({"w": [0.5, 99.0]}, "after t_final"),
                      ({"bad name": [0.5, 1.0]}, "identifier")]:
        with pytest.raises(ConfigError, match=word):
            with_values(motor, {"metrics.windows": win})


def test_tune_on_a_windowed_index(motor):
    scn = with_values(motor, {"metrics.windows": {"late": [0.5, 1.5]}})
    res = _quiet(tune, scn, P, objective="itae_late", require="iae_late < 10", **SMALL)
    r = res.simulate()
    assert np.isfinite(res.objective) and res.objective > 0.0
    assert res.objective == pytest.approx(r.metrics["itae_late"], rel=1e-12)
    assert r.metrics["iae_late"] < 10
    # the search window differs from the whole run, so the two indices do too
    assert r.metrics["itae_late"] < r.metrics["itae"]
