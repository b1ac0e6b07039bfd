"""`tdeadrc compare`: one table per scenario, numbers equal to the individual paths."""

from __future__ import annotations

import json

import numpy as np
import pytest

import tdeadrc
from tdeadrc.analysis.modelchoice import sampled_elements
from tdeadrc.analysis.freqresp import LinearLoop
from tdeadrc.cli.main import main
from tdeadrc.studies.compare import Row, cell, compare, ranking, report, table, winners

#: SIMC PI of fopdt-benchmark behind a +-1.5 actuator: its command peaks at kp = 2.5 (and
#: higher), so the limits act for seconds
SATURATED = ["controllers.SIMC-PI.saturation.enabled=true",
             "controllers.SIMC-PI.saturation.u_min=-1.5",
             "controllers.SIMC-PI.saturation.u_max=1.5"]


def test_effort_is_of_the_signal_the_plant_receives(capsys):
    # compare, run and the API give one effort: of u_sat (after the limits), by numpy on
    # the recorded signals; the command's own figures under *_cmd
    scn = tdeadrc.load_scenario("fopdt-benchmark", overrides=SATURATED)
    scn = scn.model_copy(update={"controllers": [scn.controller("SIMC-PI"),
                                                 scn.controller("LADRC-1")]})
    rows, results = compare(scn)
    for r in rows:
        res = results[r.controller]
        u, us, dt = res.signals["u"], res.signals["u_sat"], scn.simulation.dt
        assert r.values["peak_u"] == res.metrics["peak_u"] == np.abs(us).max()
        assert r.values["tv_u"] == pytest.approx(np.abs(np.diff(us)).sum(), rel=1e-12)
        assert r.values["int_u2"] == pytest.approx((us ** 2).sum() * dt, rel=1e-12)
        assert r.values["peak_u_cmd"] == np.abs(u).max()
        assert r.values["tv_u_cmd"] == pytest.approx(np.abs(np.diff(u)).sum(), rel=1e-12)
        assert r.values["int_u2_cmd"] == pytest.approx((u ** 2).sum() * dt, rel=1e-12)
    simc, ladrc = rows
    assert simc.values["peak_u"] == 1.5 < 2.5 <= simc.values["peak_u_cmd"]
    assert simc.values["sat_time"] > 1.0
    # without limits, the two sides are the same numbers
    assert ladrc.values["peak_u"] == ladrc.values["peak_u_cmd"]
    assert ladrc.values["tv_u"] == ladrc.values["tv_u_cmd"]
    text = table(rows)
    assert "peak |u_sat|" in text and "peak |u_cmd|" in text
    assert "| 1.5000 |" in text.splitlines()[2]
    assert main(["run", "fopdt-benchmark", "--controller", "SIMC-PI", "--json"]
                + [a for o in SATURATED for a in ("--set", o)]) == 0
    run = json.loads(capsys.readouterr().out)
    got = run[0]["metrics"] if isinstance(run, list) else run["runs"][0]["metrics"]
    assert got["peak_u"] == simc.values["peak_u"] and got["tv_u"] == simc.values["tv_u"]
    assert got["peak_u_cmd"] == simc.values["peak_u_cmd"]


def test_compare_fopdt_benchmark_rows_match_simulate_and_margins(tmp_path, capsys):
    scn = tdeadrc.load_scenario("fopdt-benchmark")
    rows, results = compare(scn)
    assert [r.controller for r in rows] == [c.name for c in scn.controllers]
    for r in rows:
        res = tdeadrc.simulate(scn, r.controller)
        assert r.values["itae"] == res.metrics["itae"]
        assert r.values["peak_u"] == res.metrics["peak_u"]
        assert r.values["tv_u"] == res.metrics["tv_u"]
        if res.metrics["itae"] is not None:   # a completed run: of the recorded u_sat
            us = res.signals["u_sat"]
            assert r.values["peak_u"] == np.abs(us).max()
            assert r.values["tv_u"] == pytest.approx(np.abs(np.diff(us)).sum(), rel=1e-12)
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


@pytest.mark.slow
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


def _row(name, overshoot, itae=1.0, status="converged", single_move=True):
    vals = dict.fromkeys(("iae", "rise_time", "settling_time", "sse", "peak_u", "tv_u",
                          "sat_time", "gain_margin_db", "phase_margin_deg",
                          "delay_margin_s"))
    vals.update(itae=itae, overshoot=overshoot)
    return Row(name, "LADRC", status, vals, "stable", single_move=single_move)


def test_rankings_tie_below_numerical_noise():
    # 0 % and 5e-5 % of overshoot are the same response to within the reach tolerance
    # (1e-4 %): a tie, in the JSON `best` and in the sentences alike
    rows = [_row("A", 5e-5), _row("B", 0.0), _row("C", 0.5)]
    vals, tied = ranking(rows, "overshoot")
    assert tied == ["B", "A"] and vals[-1] == (0.5, "C")
    assert winners(rows)["overshoot"] == "B, A"
    assert "least overshoot: B, A (0 %; next C 0.5 %)" in report(rows)
    # a real difference is not a tie; within 0.1 % relative is
    assert ranking([_row("A", 0.0), _row("B", 2e-4)], "overshoot")[1] == ["A"]
    assert ranking([_row("A", 1.0, 10.0), _row("B", 1.0, 10.009)], "itae")[1] == ["A", "B"]
    assert ranking([_row("A", 1.0, 10.0), _row("B", 1.0, 10.02)], "itae")[1] == ["A"]


def test_not_reached_is_shown_and_left_out_of_the_ranking():
    rows = [_row("A", None), _row("B", 2.0)]
    assert cell(rows[0], "overshoot") == "not reached"
    assert cell(rows[1], "overshoot") == "2.0000"
    assert winners(rows)["overshoot"] == "B"
    assert "least overshoot: B (2 %)" in report(rows)
    # no single move (a sine, a staircase): no overshoot to speak of, an empty cell
    assert cell(_row("S", None, single_move=False), "overshoot") == "–"
    # a run stopped at the divergence bound has no indices at all
    assert cell(_row("D", None, itae=None, status="diverged"), "overshoot") == "–"


def test_a_run_short_of_its_set_point_reports_no_overshoot(capsys):
    # b0 four times too large: the first-order LADRC creeps up and is still short of the
    # set point at the end (checked on the recorded output): overshoot None, "not reached"
    scn = tdeadrc.load_scenario("fopdt-benchmark", overrides=[
        "controllers.LADRC-1.eso.b0=0.4", "controllers.LADRC-1.nlsef.omega_c=0.05",
        "simulation.t_final=30.0"])
    res = tdeadrc.simulate(scn, "LADRC-1")
    assert res.y.max() < 1.0 - 1e-6
    assert res.metrics["overshoot"] is None
    assert main(["run", "fopdt-benchmark", "--controller", "LADRC-1",
                 "--set", "controllers.LADRC-1.eso.b0=0.4",
                 "--set", "controllers.LADRC-1.nlsef.omega_c=0.05",
                 "--set", "simulation.t_final=30.0"]) == 0
    assert "not reached" in capsys.readouterr().out
