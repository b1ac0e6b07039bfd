"""Run status (converged / oscillating / diverged): the classifier on hand-made signals with
known envelopes, on real runs, in batches, and in every table that reports it."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import tdeadrc
from tdeadrc.analysis.stability import convergence
from tdeadrc.cli.main import main
from tdeadrc.sim import status as st

DT = 0.001
DEFAULTS = dict(tail_fraction=0.5, decay_rate=1e-3, growth_rate=1e-2, swing_tol=0.5,
                band=0.02, rest_level=1e-10)


def _classify(y: np.ndarray, scale: float = 1.0, n_done: int | None = None, **kw):
    args = {**DEFAULTS, **kw}
    n = y.shape[0]
    return st.classify(np.ascontiguousarray(y, dtype=float), n if n_done is None else n_done,
                       n, DT, scale, args["tail_fraction"], args["decay_rate"],
                       args["growth_rate"], args["swing_tol"], args["band"],
                       args["rest_level"])


def _t(t_final: float) -> np.ndarray:
    return np.arange(int(round(t_final / DT)) + 1) * DT


def _windows(t: np.ndarray, f: float = 0.5):
    """The two tail windows, transcribed from the documented definition."""
    T = t[-1]
    t0 = T * (1 - f)
    tm = 0.5 * (t0 + T)
    te = t[1:]
    return (te >= t0) & (te < tm), te >= tm, tm, T - tm


# ---- hand-made signals ---------------------------------------------------------------------

def test_decaying_exponential_converges_at_its_own_rate():
    t = _t(20.0)
    lam = 0.5
    y = 1.0 - np.exp(-lam * t)
    code, k_div, sigma, a2, swing = _classify(y, band=0.0)   # band off: the trend decides
    assert code == st.CONVERGED and k_div == -1
    # |dy/dt| = λ e^{-λt} peaks at the start of each window: σ = -λ (to the difference)
    assert sigma == pytest.approx(-lam, rel=1e-3)
    assert a2 == pytest.approx(lam * math.exp(-lam * 15.0), rel=1e-3)
    # with the default band it is settled anyway (it moves by 1e-4 over the last window)
    assert _classify(y)[0] == st.CONVERGED


def test_sustained_sine_oscillates():
    t = _t(20.0)
    y = 1.0 + 0.3 * np.sin(5.0 * t)
    code, k_div, sigma, a2, swing = _classify(y)
    assert code == st.OSCILLATING and k_div == -1
    assert abs(sigma) < 1e-3
    assert a2 == pytest.approx(0.3 * 5.0, rel=1e-3)          # max |dy/dt| = A ω
    assert swing == pytest.approx(0.6, rel=1e-4)


def test_slowly_growing_sine_diverges_below_the_bound():
    t = _t(40.0)
    y = 1.0 + 0.1 * np.exp(0.02 * t) * np.sin(5.0 * t)
    assert np.abs(y).max() < 1.3                             # far below any bound
    code, k_div, sigma, a2, swing = _classify(y)
    assert code == st.DIVERGED
    assert sigma == pytest.approx(0.02, rel=0.02)            # the envelope's own rate
    # diverged_at: first instant of the last window where |dy/dt| exceeds the first
    # window's largest value
    w1, w2, tm, _ = _windows(t)
    e = np.abs(np.diff(y)) / DT
    a1 = e[w1].max()
    k = np.flatnonzero(w2 & (e > a1))[0] + 1                 # e[j] is y[j+1] - y[j]
    assert k_div == k and tm <= k_div * DT < t[-1]
    # a slower growth than the threshold is only oscillating
    y_slow = 1.0 + 0.1 * np.exp(0.005 * t) * np.sin(5.0 * t)
    assert _classify(y_slow)[0] == st.OSCILLATING


def test_constant_offset_at_round_off_is_at_rest():
    t = _t(20.0)
    jitter = np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0) * 2e-16
    y = np.full(t.size, 0.9999) + jitter                     # a static offset of 1e-4
    code, _, sigma, a2, _ = _classify(y, band=0.0)
    assert code == st.CONVERGED and math.isnan(sigma) and a2 < 1e-10


def test_measurement_noise_inside_the_band_is_settled():
    rng = np.random.default_rng(0)
    t = _t(20.0)
    y = 1.0 + 0.001 * rng.standard_normal(t.size)
    assert _classify(y)[0] == st.CONVERGED
    # a sustained ripple of 1 % peak to peak: settled inside the 2 % band, and an
    # undamped oscillation when only the trend decides
    ripple = 1.0 + 0.005 * np.sin(5.0 * t)
    assert _classify(ripple)[0] == st.CONVERGED
    assert _classify(ripple, band=0.0)[0] == st.OSCILLATING


def test_large_decaying_oscillation_has_not_settled():
    # decays at 0.1 1/s, but still swings by about 4 at the end of the run
    t = _t(40.0)
    y = 1.0 + 40.0 * np.exp(-0.1 * t) * np.sin(5.0 * t)
    code, _, sigma, _, swing = _classify(y)
    assert sigma == pytest.approx(-0.1, rel=0.02) and swing > 0.5
    assert code == st.OSCILLATING
    # the trend alone (swing test off) calls it converging
    assert _classify(y, swing_tol=math.inf)[0] == st.CONVERGED


def test_stopped_run_is_diverged_where_it_stopped():
    y = np.zeros(1000)
    code, k_div, sigma, _, _ = _classify(y, n_done=437)
    assert code == st.DIVERGED and k_div == 437 and math.isnan(sigma)


def test_scale_is_the_reference_amplitude():
    # the same sustained ripple is settled for a step of 10, not for a step of 0.1
    t = _t(20.0)
    y = 0.05 * np.sin(5.0 * t)
    assert _classify(y + 10.0, scale=10.0)[0] == st.CONVERGED
    assert _classify(y + 0.1, scale=0.1)[0] == st.OSCILLATING


# ---- real runs ------------------------------------------------------------------------------

#: the README's first custom scenario as it was before the schema defaults became neutral:
#: TDE-ADRC with the paper's nonlinear gains (tuned for the paper's plant) on another plant
README_SCENARIO = """
name = "third-order"
description = "6/((s+1)(s+2)(s+3)) with a 50 ms output delay"

[simulation]
dt = 0.001
t_final = 10.0

[plant]
num = [6.0]
den = [1.0, 6.0, 11.0, 6.0]
output_delay = 0.05

[[controllers]]
structure = "LADRC"
nlsef = { omega_c = 1.5 }
eso = { omega_o = 15.0, b0 = 6.0 }

[[controllers]]
structure = "TDE-ADRC"
td = { kind = "han", r0 = 100.0, h0 = 0.1 }
nlsef = { c = 0.7645, h1 = 1.0831, r = 56.035 }
eso = { b0 = 6.0, design_delay = 0.05, beta01 = 100.0, beta02 = 300.0, beta03 = 1000.0, a2 = 0.5, a3 = 0.25, delta = 0.01 }
law = { kind = "paper", g0 = 0.3097, b0dc = 1.0314 }
tde = { eta = 0.001, L = 0.001 }
"""


@pytest.mark.slow
def test_readme_custom_scenario_reports_the_swinging_loop(tmp_path):
    f = tmp_path / "third-order.toml"
    f.write_text(README_SCENARIO)
    res = tdeadrc.simulate_all(tdeadrc.load_scenario(str(f)))
    assert res["LADRC"].status == "converged"
    tde = res["TDE-ADRC"]
    late = tde.t >= 7.5
    # it swings by more than ten times the step at the end of the run
    assert np.ptp(tde.y[late]) > 10.0
    assert tde.status in ("oscillating", "diverged") and not tde.converged
    # its metrics are still computed (over the whole run) and marked by the status
    assert tde.metrics["overshoot"] > 1000.0


def test_long_plant_delay_converges_for_no_controller(capsys):
    assert main(["run", "paper-4.1", "--json", "--set", "plant.output_delay=1.0"]) == 0
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert len(runs) == 4
    assert all(r["status"] in ("oscillating", "diverged") and r["converged"] is False
               for r in runs)
    assert main(["run", "paper-4.1", "--set", "plant.output_delay=1.0"]) == 0
    out = capsys.readouterr().out
    assert "| status" in out and "converged |" not in out
    assert "4 of 4 runs did not converge" in out


@pytest.mark.parametrize("name", ["paper-4.1", "paper-4.2"])
def test_paper_nominal_runs_converge(paper_results, name):
    for ctrl, res in paper_results(name).items():
        assert res.status == "converged" and res.converged and res.diverged_at is None, ctrl
        assert convergence(res).status == res.status


def test_section_4_6_limit_cycles_are_oscillating(paper_scenario):
    scn = paper_scenario("paper-4.6")
    from tdeadrc.studies.runner import run_cases

    got = {(c.controller, c.sweep["plant.output_delay"]): c.result.status
           for c in run_cases(scn, record=False)}
    assert got[("TDE-ADRC", 0.19)] == "oscillating"
    assert all(got[("TDE-ADRC", t)] == "converged" for t in (0.11, 0.13, 0.15, 0.17))
    # TDE-PESO-ADRC with ωe = 4 swings by more than ten times the step at every τs
    assert all(got[("TDE-PESO-ADRC", t)] == "oscillating" for t in (0.11, 0.13, 0.15, 0.17))


def test_batch_status_equals_single_runs(paper_scenario):
    scn = paper_scenario("paper-4.1")
    # converged, diverging by growth (runs to the end), oscillating, and stopped at the bound
    params = {"tau_s": [0.1, 0.175, 0.19, 0.1], "eta": [0.001, 0.001, 0.001, 5.0]}
    batch = tdeadrc.simulate_batch(scn, params, controller="TDE-ADRC")
    want = []
    for tau, eta in zip(params["tau_s"], params["eta"]):
        s = tdeadrc.load_scenario("paper-4.1", [f"plant.output_delay={tau}",
                                                f"controllers.TDE-ADRC.tde.eta={eta}"])
        want.append(tdeadrc.simulate(s, "TDE-ADRC", record=False))
    assert batch.status_names() == [r.status for r in want]
    assert batch.status_names() == ["converged", "diverged", "oscillating", "diverged"]
    assert batch.converged.tolist() == [True, False, False, False]
    for i, r in enumerate(want):
        assert batch.metrics_dict(i) == r.metrics
        assert (math.isnan(batch.diverged_at[i]) if r.diverged_at is None
                else batch.diverged_at[i] == r.diverged_at)
    # the growing one ran to the end, with its metrics; the stopped one has none
    assert want[1].t.size == batch.n_steps and want[1].metrics["itae"] is not None
    assert want[3].t.size < batch.n_steps and want[3].metrics["itae"] is None
    assert batch.counts() == {"converged": 1, "oscillating": 1, "diverged": 2, "invalid": 0}


def test_divergence_bound_is_relative_to_the_reference():
    # a plant with the wrong sign runs away; the loop stops at 100 x |r|
    over = ["plant.B=[0.0, -2.0]", "reference.amplitude=0.01"]
    stopped = tdeadrc.simulate(tdeadrc.load_scenario("paper-4.1", over), "ADRC-DI",
                               record=False)
    free = tdeadrc.simulate(tdeadrc.load_scenario(
        "paper-4.1", over + ["simulation.divergence_bound=1e300"]), "ADRC-DI", record=False)
    first = int(np.flatnonzero(np.abs(free.y) > 100 * 0.01)[0])
    assert stopped.status == "diverged" and stopped.t.size == first
    assert np.array_equal(stopped.y, free.y[:first])
    assert stopped.diverged_at == pytest.approx(first * 0.001)
    # the absolute bound of earlier versions stays available
    old = tdeadrc.simulate(tdeadrc.load_scenario(
        "paper-4.1", over + ["simulation.divergence_bound=1000"]), "ADRC-DI", record=False)
    assert old.t.size == int(np.flatnonzero(np.abs(free.y) > 1000)[0])
    # an output disturbance larger than the step widens the bound with it
    dist = tdeadrc.load_scenario("paper-4.1", [
        'disturbance.output=[{kind = "step", amplitude = 5.0, t_start = 30.0}]',
        "simulation.t_final=40"])
    from tdeadrc.sim.build import compile_run

    assert compile_run(dist, dist.controllers[0]).bound == 500.0


def test_status_thresholds_are_scenario_settings():
    over = ["plant.output_delay=0.19"]
    base = tdeadrc.simulate(tdeadrc.load_scenario("paper-4.1", over), "TDE-ADRC", record=False)
    assert base.status == "oscillating"
    # a band wider than its swing calls the same run settled
    wide = tdeadrc.simulate(tdeadrc.load_scenario("paper-4.1", over + ["status.band=10"]),
                            "TDE-ADRC", record=False)
    assert wide.status == "converged" and np.array_equal(wide.y, base.y)
    with pytest.raises(tdeadrc.ConfigError, match="status.tail_fraction = 1.5"):
        tdeadrc.load_scenario("paper-4.1", ["status.tail_fraction=1.5"])


def test_result_has_no_stable_attribute_any_more(paper_results):
    res = paper_results("paper-4.1")["ADRC-DI"]
    with pytest.raises(AttributeError, match="status"):
        res.stable
    assert res.summary()["status"] == "converged" and "stable" not in res.summary()
