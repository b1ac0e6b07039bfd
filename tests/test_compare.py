"""`tdeadrc compare`: one table per scenario, numbers equal to the individual paths."""

from __future__ import annotations

import json

import numpy as np
import pytest

import tdeadrc
from tdeadrc.analysis.modelchoice import sampled_elements
from tdeadrc.analysis.freqresp import LinearLoop
from tdeadrc.cli.main import main
from tdeadrc.studies.compare import compare, control_effort, winners


def test_control_effort_closed_form():
    u = np.array([0.0, 2.0, -1.0, -1.0, 3.0])
    assert control_effort(u) == (3.0, 2.0 + 3.0 + 0.0 + 4.0)


def test_compare_fopdt_benchmark_rows_match_simulate_and_margins(tmp_path, capsys):
    scn = tdeadrc.load_scenario("fopdt-benchmark")
    rows, results = compare(scn)
    assert [r.controller for r in rows] == [c.name for c in scn.controllers]
    for r in rows:
        res = tdeadrc.simulate(scn, r.controller)
        assert r.values["itae"] == res.metrics["itae"]
        u = res.signals["u"]
        assert r.values["peak_u"] == np.abs(u).max()
        assert r.values["tv_u"] == pytest.approx(np.abs(np.diff(u)).sum(), rel=1e-15)
        # on the model matching the simulated controller: sampled-data for TDE, and for
        # LADRC-1, whose continuous design model promises 1.31 s of delay margin where the
        # sampled loop has 1.01 s
        mode = "discrete" if sampled_elements(scn, scn.controller(r.controller)) or \
            r.controller == "LADRC-1" else "continuous"
        assert any(n.startswith(f"margins: {'sampled-data' if mode == 'discrete' else mode}")
                   for n in r.notes), r.notes
        m = LinearLoop(scn, r.controller, mode).margins()
        assert r.values["phase_margin_deg"] == m.phase_margin_deg
    simc = next(r for r in rows if r.controller == "SIMC-PI")
    # the hand-written SIMC PI: ITAE 11.96, overshoot 4.8 %, Pm 61 deg, DM 4.3 s
    assert simc.values["itae"] == pytest.approx(11.96, abs=0.01)
    assert simc.values["overshoot"] == pytest.approx(4.8, abs=0.05)
    assert simc.values["phase_margin_deg"] == pytest.approx(61.0, abs=0.5)
    assert simc.values["delay_margin_s"] == pytest.approx(4.3, abs=0.05)
    best = winners(rows)
    assert set(best) >= {"itae", "phase_margin_deg"}
    assert main(["compare", "fopdt-benchmark", "--out", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (tmp_path / "compare.png").stat().st_size > 0
    assert json.loads((tmp_path / "compare.json").read_text()) == out
    assert out["best"] == best


def test_compare_refuses_bad_input(capsys):
    assert main(["compare", "paper-fig1"]) == 2
    assert "no controllers" in capsys.readouterr().err


def test_motor_position_converges_and_compares(capsys):
    scn = tdeadrc.load_scenario("motor-position")
    rows, results = compare(scn)
    assert {r.controller for r in rows} == {"SIMC-PID", "LADRC", "TDE-LADRC", "TDE-ADRC"}
    for r in rows:
        assert r.status == "converged" and r.verdict == "stable", r
        # the motor reaches the target: 2 % band around one revolution by the end
        assert abs(results[r.controller].y[-1] - 6.2832) < 0.02 * 6.2832
    assert main(["compare", "motor-position"]) == 0
    text = capsys.readouterr().out
    best = winners(rows)
    assert f"lowest ITAE: {best['itae'].split(', ')[0]}" in text


def test_report_follows_the_numbers():
    from tdeadrc.studies.compare import Row, report

    def row(name, itae, pm, status="converged"):
        vals = dict.fromkeys(("iae", "overshoot", "rise_time", "settling_time", "sse",
                              "peak_u", "tv_u", "sat_time", "gain_margin_db",
                              "delay_margin_s"))
        vals.update(itae=itae, phase_margin_deg=pm)
        return Row(name, "LADRC", status, vals, "stable")

    lines = report([row("A", 2.0, 40.0), row("B", 1.0, 60.0), row("C", 0.5, 90.0, "diverged")])
    assert lines[0] == "not converged (left out of the ranking): C (diverged)"
    assert "lowest ITAE: B (1; next A 2)" in lines
    assert "largest phase margin: B (60 deg; next A 40 deg)" in lines
    swapped = report([row("A", 1.0, 40.0), row("B", 2.0, 60.0)])
    assert "lowest ITAE: A (1; next B 2)" in swapped
    tie = report([row("A", 1.0, 40.0), row("B", 1.0001, 40.0), row("D", 3.0, 40.0)])
    assert "lowest ITAE: A, B (1; next D 3)" in tie
    assert "largest phase margin: all equal (40 deg)" in tie
