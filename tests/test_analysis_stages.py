"""The analysis in two steps (analysis_stages): the first step's margins are the complete
analysis' numbers, the last step is analyse's result, and stopping after the first skips
the simulated confirmation."""

from __future__ import annotations

import math

import pytest

from tdeadrc import load_scenario
from tdeadrc.analysis import confirm as confirm_mod
from tdeadrc.analysis.stability import analyse, analysis_stages

CASES = [("plant-pendulum", "LADRC"), ("fopdt-benchmark", "TDE-LADRC"),
         ("dc-motor", "ADRC-DI")]
MAIN = ("gain_margin_db", "phase_margin_deg", "delay_margin_s", "gain_crossover_rad_s",
        "phase_crossover_rad_s", "closed_loop_stable", "nyquist_encirclements", "mode",
        "model_reason", "crossings")


def _timeless(x):
    """The report without its wall times (the only entries that may differ run to run)."""
    if isinstance(x, dict):
        return {k: _timeless(v) for k, v in x.items() if k != "seconds"}
    if isinstance(x, list):
        return [_timeless(v) for v in x]
    if isinstance(x, float) and math.isnan(x):
        return "nan"
    return x


@pytest.mark.parametrize("scenario,controller", CASES)
def test_stages_end_in_analyse_and_start_with_its_margins(scenario, controller):
    scn = load_scenario(scenario)
    steps = [s.to_dict() for s in analysis_stages(scn, controller)]
    assert len(steps) == 2
    first, last = (_timeless(s) for s in steps)
    full = _timeless(analyse(scn, controller).to_dict())
    assert last == full and "pending" not in last
    assert first["pending"] and "paper-style margins" in first["pending"]
    for k in MAIN:
        assert first[k] == full[k], k
    # what is pending is not filled in yet
    assert first["paper_style"] is None and first["confirmation"] is None
    if full["confirmation"] is not None:
        assert "simulated confirmation" in first["pending"]
    if "other_model" in full and "other_model" not in first:
        assert "other-model margins" in first["pending"]


def test_stopping_after_the_first_step_runs_no_simulation(monkeypatch):
    scn = load_scenario("plant-pendulum")   # a nonlinear plant: analyse confirms it
    calls = []
    real = confirm_mod.simulated_margins
    monkeypatch.setattr(confirm_mod, "simulated_margins",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    first = next(analysis_stages(scn, "LADRC"))
    assert first.simulated is None and "simulated confirmation" in first.pending
    assert not calls
    assert analyse(scn, "LADRC").simulated is not None and calls
