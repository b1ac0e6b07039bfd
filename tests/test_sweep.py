"""Sweeps: grid syntax, the tidy table, scenario-defined grids, plots, CLI, report part."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

import tdeadrc
from tdeadrc.cli.main import main
from tdeadrc.paper.studies import report_part
from tdeadrc.scenario.config import ConfigError
from tdeadrc.scenario.load import with_values
from tdeadrc.sim.loop import EFFORT_METRICS
from tdeadrc.sim.metrics import BASE_METRICS
from tdeadrc.studies.sweep import grid_values, parse_grid, sweep, write_outputs


def test_grid_syntax():
    name, vals, log = parse_grid("eta=1e-4:1:9:log")
    assert name == "eta" and log and len(vals) == 9
    assert vals[0] == 1e-4 and vals[-1] == 1.0
    assert np.allclose(np.diff(np.log10(vals)), 0.5)
    vals, log = grid_values("0:1:5")
    assert vals == [0.0, 0.25, 0.5, 0.75, 1.0] and not log
    assert grid_values("0.001, 0.002,0.005") == ([0.001, 0.002, 0.005], False)
    assert grid_values("2:2:1") == ([2.0], False)
    assert grid_values([0.1, 0.2]) == ([0.1, 0.2], False)


@pytest.mark.parametrize("spec, msg", [
    ("1:2:0", "whole number of points"), ("1:2:2.5", "whole number of points"),
    ("-1:1:3:log", "log grid needs"), ("", "no points"), (" , ", "no points"),
    ("a,b", "comma list"), ("1:2:1", "one point needs"), ("1:2:3:lin", "expected"),
    ("1:x:3", "must be numbers"), ("1,1", "repeated"), ("1,nan", "not finite"),
])
def test_bad_grids_name_the_field(spec, msg):
    with pytest.raises(ConfigError, match=msg) as e:
        parse_grid(f"tde.eta={spec}")
    assert "tde.eta" in str(e.value)


def test_sweep_table_schema_and_values(paper_scenario, tmp_path):
    scn = paper_scenario("paper-4.1")
    res = sweep(scn, ["eta=0.001,2.0", "L=0.001,0.002"], controllers=["TDE-ADRC"])
    path = res.to_csv(tmp_path / "s.csv")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
        f.seek(0)
        header = next(csv.reader(f))
    assert header == ["controller", "eta", "L", "status", "converged", "diverged_at",
                      *BASE_METRICS, "overshoot", *EFFORT_METRICS]
    assert len(rows) == 4
    # the last field varies fastest
    assert [(r["eta"], r["L"]) for r in rows] == [("0.001", "0.001"), ("0.001", "0.002"),
                                                  ("2.0", "0.001"), ("2.0", "0.002")]
    for r in rows:
        single = tdeadrc.simulate(with_values(scn, {
            "controllers.TDE-ADRC.tde.eta": float(r["eta"]),
            "controllers.TDE-ADRC.tde.L": float(r["L"])}), "TDE-ADRC", record=False)
        assert r["status"] == single.status
        assert r["converged"] == str(single.converged).lower()
        for m in BASE_METRICS + ("overshoot",):
            v = single.metrics[m]
            assert r[m] == ("" if v is None else repr(v))
        assert r["diverged_at"] == ("" if single.diverged_at is None
                                    else repr(single.diverged_at))
    assert rows[0]["status"] == "converged" and rows[2]["status"] == "diverged"


def test_sweep_from_the_scenario_table(paper_scenario):
    scn = paper_scenario("paper-4.6")
    res = sweep(scn)
    assert [a.path for a in res.axes] == ["plant.output_delay"]
    assert res.batches["TDE-ADRC"].values[:, 0].tolist() == [0.11, 0.13, 0.15, 0.17, 0.19]
    assert res.batches["TDE-PESO-ADRC"].values[:, 0].tolist() == [0.11, 0.13, 0.15, 0.17]
    assert len(res.rows()) == 9


def test_study_scenarios_define_multi_field_grids():
    scn = tdeadrc.load_scenario("study-tde-sensitivity")
    from tdeadrc.studies.sweep import axes_from_scenario

    axes = axes_from_scenario(scn)
    assert [a.name for a in axes] == ["tde.L", "tde.eta"]
    assert axes[1].log and len(axes[1].values) == 17
    scn = tdeadrc.load_scenario("study-delay-robustness")
    taus = axes_from_scenario(scn)[0].values
    assert min(taus) == 0.05 and max(taus) == 0.35 and len(taus) == 61
    # tau_s and 1.2 tau_s (after the switch) stay whole numbers of steps
    for t in taus:
        assert abs(t * 1000 - round(t * 1000)) < 1e-9
        assert abs(1.2 * t * 1000 - round(1.2 * t * 1000)) < 1e-6


def test_bad_sweeps_are_refused_before_running(paper_scenario):
    scn = paper_scenario("paper-4.1")
    with pytest.raises(ConfigError, match="has no \\[sweep\\] table"):
        sweep(scn)
    with pytest.raises(ConfigError, match="'tde.q'"):
        sweep(scn, ["tde.q=1,2"], controllers=["TDE-ADRC"])
    with pytest.raises(ConfigError, match="tde.L = 0.0015"):
        sweep(scn, ["L=0.001,0.0015"], controllers=["TDE-ADRC"])
    with pytest.raises(ConfigError, match="swept twice"):
        sweep(scn, ["eta=1,2", "eta=3,4"], controllers=["TDE-ADRC"])
    with pytest.raises(KeyError, match="PID"):
        sweep(scn, ["eta=1,2"], controllers=["PID"])


def test_plots_and_outputs(paper_scenario, tmp_path):
    scn = paper_scenario("paper-4.1")
    res = sweep(scn, {"eta": "1e-3:2:4:log", "L": [0.001, 0.002], "c": [0.7645]},
                controllers=["TDE-ADRC", "TDE-PESO-ADRC"])
    files = write_outputs(res, tmp_path, metrics=("itae", "overshoot"), x="eta", y="L")
    names = {f.name for f in files}
    assert {"sweep.csv", "sweep.json", "itae.png", "overshoot.png"} <= names
    meta = json.loads((tmp_path / "sweep.json").read_text())
    assert [a["path"] for a in meta["axes"]] == ["tde.eta", "tde.L", "nlsef.c"]
    xs, ys, vals, st = res.grid_of("TDE-ADRC", "itae", "eta", "L")
    assert vals.shape == (2, 4) and (st[:, -1] == 2).all() and (st[:, 0] == 0).all()
    assert np.isnan(vals[st == 2]).all()
    fig = res.plot("itae", x="eta")
    assert len(fig.axes[0].lines) >= 2
    for f in files:
        assert f.stat().st_size > 0


def _pixels(fig):
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba()).astype(int)


def test_plots_minor_ticks_are_matplotlibs(paper_scenario, monkeypatch):
    """Log axes' minor ticks drawn flat (output.plotting.flat_minor_ticks) against
    matplotlib's tick artists: a heatmap is the same pixels; a line plot differs at most by
    one level of 255 (where a translucent major grid line crosses a minor one, now drawn
    in the other order)."""
    import matplotlib.pyplot as plt

    import tdeadrc.output.plotting as plotting

    scn = paper_scenario("paper-4.1")
    res = sweep(scn, {"eta": "1e-4:1:5:log", "L": [0.001, 0.002]}, controllers=["TDE-ADRC"])
    figs = {"heat": lambda: res.plot("itae", x="eta", y="L"),
            "line": lambda: res.plot("itae", x="eta")}
    flat = {}
    for k, f in figs.items():
        fig = f()
        # the log axis (eta, four decades) had its minor ticks flattened
        assert type(fig.axes[0].xaxis.get_minor_locator()).__name__ == "NullLocator"
        flat[k] = _pixels(fig)
    plt.close("all")
    monkeypatch.setattr(plotting, "flat_minor_ticks", lambda ax, which="both": None)
    own = {k: _pixels(f()) for k, f in figs.items()}
    plt.close("all")
    assert np.array_equal(own["heat"], flat["heat"])
    assert own["line"].shape == flat["line"].shape
    assert np.abs(own["line"] - flat["line"]).max() <= 1


def test_sweep_cli(tmp_path, capsys):
    out = tmp_path / "s"
    rc = main(["sweep", "paper-4.1", "--controller", "TDE-ADRC", "--grid", "eta=1e-3:1e-1:3:log",
               "--grid", "L=0.001,0.002", "--metric", "itae", "--out", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "6 runs" in text and "converged" in text
    assert (out / "sweep.csv").exists() and (out / "itae.png").exists()


@pytest.mark.parametrize("grid, msg", [
    ("eta=1:2:0", "eta"), ("speed=1,2", "'speed'"), ("eta=", "no points")])
def test_sweep_cli_bad_input(grid, msg, tmp_path, capsys):
    rc = main(["sweep", "paper-4.1", "--controller", "TDE-ADRC", "--grid", grid,
               "--out", str(tmp_path / "s")])
    assert rc == 2
    assert msg in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


# slow: the sweep's part of the report end to end
@pytest.mark.slow
def test_report_part(tmp_path):
    msgs = []
    part = report_part(tmp_path, msgs.append)
    assert part.title and "TDE sensitivity" in part.markdown
    assert "Plant-delay robustness" in part.markdown
    for f in part.files:
        assert f.exists() and f.stat().st_size > 0
    assert (tmp_path / "sweeps" / "study-tde-sensitivity-itae.png").exists()
    assert len(msgs) == 6
    rec = {(r["study"], r["controller"]): r for r in part.records}
    best = rec[("study-tde-sensitivity", "TDE-ADRC")]
    assert best["best_itae"] is not None and math.isfinite(best["best_itae"])


def test_study_scenarios_run_through_tdeadrc_run(capsys):
    # `tdeadrc run` sweeps the primary axis only (a controller-relative path here)
    assert main(["run", "study-tde-sensitivity", "--json"]) == 0
    import json as _json

    data = _json.loads(capsys.readouterr().out)
    assert len(data["runs"]) == 2 * 12


def test_interrupted_sweep_writes_the_runs_it_finished(tmp_path, monkeypatch, capsys):
    # an interrupt in the third chunk of the first controller: the two finished chunks are
    # written (atomically, marked interrupted), no figure, exit status 130
    import json

    from tdeadrc.cli.main import main
    from tdeadrc.studies import sweep as sweep_mod

    real = sweep_mod.simulate_batch
    calls = []

    def flaky(*a, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(sweep_mod, "CHUNK", 3)
    monkeypatch.setattr(sweep_mod, "simulate_batch", flaky)
    out = tmp_path / "out"
    code = main(["sweep", "paper-4.1", "--controller", "TDE-ADRC", "--grid",
                 "tde.eta=0.001:0.01:8", "--set", "simulation.t_final=2", "--out", str(out),
                 "--quiet"])
    assert code == 130
    assert "interrupted" in capsys.readouterr().out
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["interrupted"] is True and meta["runs_finished"] == {"TDE-ADRC": 6}
    rows = (out / "sweep.csv").read_text().splitlines()
    assert len(rows) == 1 + 6
    assert not list(out.glob("*.png"))
    # the finished runs are the ones an uninterrupted sweep gives for those points
    monkeypatch.setattr(sweep_mod, "simulate_batch", real)
    full = tdeadrc.sweep(tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=2"]),
                         ["tde.eta=0.001:0.01:8"], controllers=["TDE-ADRC"])
    assert not full.interrupted and len(full.batches["TDE-ADRC"]) == 8
    b = full.batches["TDE-ADRC"]
    itae = b.metrics[:6, list(b.metric_names).index("itae")]
    got = [float(r["itae"]) for r in csv.DictReader((out / "sweep.csv").open())]
    np.testing.assert_array_equal(got, itae)


@pytest.mark.slow
def test_a_real_sigint_to_a_running_sweep_keeps_the_finished_chunks(tmp_path):
    """``tdeadrc sweep`` in a process of its own, sent SIGINT once its first chunk has
    been reported: exit 130, and the out folder holds the finished chunks, marked
    interrupted, the same numbers as those points simulated afresh."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    from tdeadrc.studies.sweep import CHUNK

    src = str(Path(__file__).resolve().parent.parent / "src")
    out, log = tmp_path / "out", tmp_path / "stderr.txt"
    n = 12 * CHUNK                    # about a second a chunk: well over 10 s in all
    grid = f"tde.eta=0.001:0.01:{n}"
    cmd = [sys.executable, "-c", "import sys; from tdeadrc.cli.main import main; "
           "sys.exit(main(sys.argv[1:]))", "sweep", "paper-4.1", "--controller", "TDE-ADRC",
           "--set", "simulation.t_final=2", "--grid", grid, "--out", str(out)]
    # stderr to a file (read while it grows), not a pipe that could fill up
    with open(log, "w") as f:
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=f, text=True,
                             env={**os.environ, "PYTHONPATH": src})
    try:
        t_end = time.monotonic() + 300
        while f"{CHUNK} of {n} runs done" not in log.read_text():
            assert p.poll() is None, f"the sweep ended early: {log.read_text()[-2000:]}"
            assert time.monotonic() < t_end, "no chunk was reported"
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        stdout, _ = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    err = log.read_text()
    assert p.returncode == 130, (stdout, err[-2000:])
    assert "Traceback" not in err
    assert "interrupted: the runs finished are written" in stdout
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["interrupted"] is True
    done = meta["runs_finished"]["TDE-ADRC"]
    assert done % CHUNK == 0 and CHUNK <= done < n, done
    assert sorted(q.name for q in out.iterdir()) in (["sweep.csv", "sweep.json"],
                                                      ["sweep.csv", "sweep.json",
                                                       "sweep.parquet"])
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert len(rows) == done
    eta, _ = grid_values(grid.split("=", 1)[1], "tde.eta")
    assert [float(r["tde.eta"]) for r in rows] == eta[:done]
    assert {r["status"] for r in rows} <= {"converged", "oscillating", "diverged"}
    # spot checks: the written rows are the runs of those points, bit for bit
    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=2"])
    pick = [0, CHUNK - 1, done - 1]
    again = tdeadrc.simulate_batch(scn, {"tde.eta": [eta[i] for i in pick]},
                                   controller="TDE-ADRC")
    itae = again.metrics[:, list(again.metric_names).index("itae")]
    assert [float(rows[i]["itae"]) for i in pick] == list(itae)
