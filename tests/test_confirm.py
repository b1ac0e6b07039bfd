"""Printed margins against the simulator's own runs: the model chosen, the headline figures
and their simulated brackets, the operating-point warning, tuning constraints.

Every simulated figure is checked here by running the simulator independently: one run
just inside the reported margin (it must converge), one just outside (it must not), the
status judged by the scenario's classifier on the trend of the run
(:func:`tdeadrc.analysis.stability.convergence` with ``swing = inf, band = 0``).  The
plant-gain factor is checked against a plant whose own expression or numerator carries
the factor, not against the mechanism the package uses.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import tdeadrc
from tdeadrc import cli
from tdeadrc.analysis.confirm import margin_horizon, with_plant_gain
from tdeadrc.analysis.freqresp import LinearLoop
from tdeadrc.analysis.stability import analyse, convergence, with_extra_delay
from tdeadrc.scenario.load import with_values


def _status(scn, name, extra_s=0.0, horizon=None):
    s = with_extra_delay(scn, extra_s, horizon or margin_horizon(scn))
    return convergence(tdeadrc.simulate(s, name), swing=math.inf, band=0.0).status


def _check_delay_bracket(scn, name, c):
    d = c["delay"]
    assert c["nominal_status"] == "converged"
    lo, hi = d["last_converging_s"], d["first_failing_s"]
    assert hi - lo == pytest.approx(scn.simulation.dt)
    assert _status(scn, name, lo, c["horizon_s"]) == "converged"
    assert _status(scn, name, hi, c["horizon_s"]) == d["first_failing_status"] != "converged"


def _cli_json(capsys, *argv):
    assert cli.main(["margins", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)["controllers"]


@pytest.fixture(scope="module")
def pendulum():
    return tdeadrc.load_scenario("plant-pendulum")


@pytest.fixture(scope="module")
def motor():
    return tdeadrc.load_scenario("plant-dc-motor")


# ---- the shipped pendulum: TDE gets the sampled model, and it is decided ----------------
def test_pendulum_tde_margins_are_the_sampled_loops(capsys, pendulum):
    c, = _cli_json(capsys, "plant-pendulum", "--controller", "TDE-ADRC")
    # the continuous model of TDE (eta s^2 never rolls off) cannot even be decided
    assert c["mode"] == "discrete" and "time-delay estimation" in c["model_reason"]
    assert c["other_model"]["closed_loop_stable"] is None
    assert c["verdict"] == "stable" and c["closed_loop_stable"] is True
    h, conf = c["headline"], c["confirmation"]
    _check_delay_bracket(pendulum, "TDE-ADRC", conf)
    # the headline is the linear figure only because the simulation agrees with it
    lo, hi = conf["delay"]["last_converging_s"], conf["delay"]["first_failing_s"]
    assert h["delay_source"].startswith("linear (discrete model), confirmed")
    assert lo - 0.1 * lo - 0.001 <= h["delay_margin_s"] <= hi + 0.1 * lo
    assert 0.03 < h["delay_margin_s"] < 0.04     # not the continuous 0.0016 s
    # gain: the simulated bracket, checked on a pendulum whose torque is scaled in f
    g = conf["gain"]
    k_ok, k_bad = 10 ** (g["last_converging_db"] / 20), 10 ** (g["first_failing_db"] / 20)
    p = dict(pendulum.plant.params)
    for k, want in ((k_ok, True), (k_bad, False)):
        # torque gain 1/(m l^2) times k with every other term kept: m/k and b/k
        # (b/(m l^2) and g/l unchanged), the pendulum's own parameters
        scaled = with_values(pendulum, {"plant.params": {**p, "m": p["m"] / k,
                                                         "b": p["b"] / k}})
        st = _status(scaled, "TDE-ADRC", 0.0, conf["horizon_s"])
        assert (st == "converged") is want, (k, st)
    out = capsys.readouterr()
    assert cli.main(["margins", "plant-pendulum", "--controller", "TDE-ADRC"]) == 0
    text = capsys.readouterr().out
    assert "undetermined" not in text.split("continuous model:")[0]
    assert f"headline delay margin {h['delay_margin_s']:.4g} s" in text
    assert f"extra delay {lo:.4g} s converges, {hi:.4g} s" in text
    del out


def test_compare_pendulum_shows_the_simulated_loops_margins(pendulum):
    from tdeadrc.studies.compare import compare

    rows, _ = compare(pendulum)
    r = next(r for r in rows if r.controller == "TDE-ADRC")
    assert r.verdict == "stable"                       # was "unknown" on the continuous model
    dm, dt = r.values["delay_margin_s"], pendulum.simulation.dt
    assert any("sampled-data" in n for n in r.notes)
    # the printed figure against the simulator: whole samples just inside and outside it
    assert _status(pendulum, "TDE-ADRC", math.floor(dm / dt) * dt) == "converged"
    assert _status(pendulum, "TDE-ADRC", math.ceil(dm / dt) * dt) != "converged"
    for r in rows:
        assert r.verdict in ("stable", "unstable") and r.values["delay_margin_s"] is not None


# ---- the friction motor: the linearisation at rest is optimistic, and says so -----------
def test_friction_motor_headline_is_the_simulated_margin(motor):
    a = analyse(motor, "TDE-ADRC")
    d = a.to_dict()
    h, conf = d["headline"], d["confirmation"]
    _check_delay_bracket(motor, "TDE-ADRC", conf)
    assert h["delay_source"].startswith("simulation")
    assert h["delay_margin_s"] == conf["delay"]["last_converging_s"]
    # the linearisation's figure is kept beside it, labelled, and is far more optimistic
    assert h["linear_delay_margin_s"] > 3 * h["delay_margin_s"]
    # tanh friction linearised at rest: slope Tc/w_s = 5 N m s against bv = 0.1 on the move
    op = d["operating_point"]
    J, bv, Tc, w_s = 0.01, 0.1, 0.05, 0.01
    assert op["entry"] == "A[1,1]"
    assert op["at_operating_point"] == pytest.approx(-(bv + Tc / w_s) / J)
    assert op["along_run"] == pytest.approx(-bv / J, rel=0.05)
    assert any("Jacobian at the operating point" in w for w in d["warnings"])


def test_friction_motor_gain_factor_matches_a_plant_with_scaled_torque(motor):
    """The plant-gain factor the package applies (one runtime number in the loop) and a
    plant whose torque constant is scaled give the same runs."""
    k = 1.7
    a = tdeadrc.simulate(with_plant_gain(motor, k), "LADRC")
    kt = motor.plant.params["kt"]
    b = tdeadrc.simulate(with_values(motor, {"plant.params.kt": kt * k}), "LADRC")
    np.testing.assert_allclose(a.y, b.y, rtol=1e-9, atol=1e-12)
    assert a.status == b.status


# ---- a sampled LADRC: the sampled model, its figure right to a sample --------------------
def test_sampled_ladrc_delay_margin_brackets_the_simulation():
    scn = with_values(tdeadrc.load_scenario("dc-motor"),
                      {"controllers.LADRC.sample_time": 0.004})
    a = analyse(scn, "LADRC", confirm=True)
    assert a.mode == "discrete" and "sample time Ts = 0.004" in a.model_reason
    assert a.nonlinear == []
    dm = a.margins.delay_margin_s
    assert a.discrete is not None and a.discrete.dt is None   # the continuous one beside
    c = a.simulated.to_dict()
    _check_delay_bracket(scn, "LADRC", c)
    # linear plant, linear controller: the sampled model is exact up to whole samples
    lo, hi = c["delay"]["last_converging_s"], c["delay"]["first_failing_s"]
    assert lo - scn.simulation.dt <= dm <= hi + scn.simulation.dt
    assert a.headline["delay_source"].startswith("linear (discrete model), confirmed")


# ---- a saturated loop: the linear model assumes the limits inactive ----------------------
def test_saturated_loop_margins_are_the_simulated_ones():
    scn = with_values(tdeadrc.load_scenario("dc-motor"),
                      {"controllers.LADRC.saturation.enabled": True,
                       "controllers.LADRC.saturation.u_max": 0.05,
                       "controllers.LADRC.saturation.u_min": -0.05})
    a = analyse(scn, "LADRC")
    assert "actuator saturation" in a.nonlinear and a.simulated is not None
    c = a.simulated.to_dict()
    _check_delay_bracket(scn, "LADRC", c)
    h = a.headline
    lo = c["delay"]["last_converging_s"]
    lin = h["linear_delay_margin_s"]
    if abs(lin - lo) > 0.1 * lo + scn.simulation.dt:
        assert h["delay_margin_s"] == lo and h["delay_source"].startswith("simulation")
    # the gain factor against a plant with its numerator scaled
    g = c["gain"]
    num = scn.plant.num
    for db, want in ((g["last_converging_db"], True), (g["first_failing_db"], False)):
        k = 10 ** (db / 20)
        scaled = with_values(scn, {"plant.num": [v * k for v in num]})
        assert (_status(scaled, "LADRC", 0.0, c["horizon_s"]) == "converged") is want


# ---- crossings -----------------------------------------------------------------------------
def test_every_crossing_is_reported_and_a_negative_phase_margin_explained():
    scn = with_values(tdeadrc.load_scenario("dc-motor"),
                      {"simulation.dt": 0.002, "controllers.TDE-ADRC.eso.b0": 808.0,
                       "controllers.TDE-ADRC.nlsef.omega_c": 25.0})
    a = analyse(scn, "TDE-ADRC", confirm=False)
    m = LinearLoop(scn, "TDE-ADRC", "discrete").margins()
    cr = a.crossings
    assert [x["omega_rad_s"] for x in cr["gain_crossovers"]] == pytest.approx(
        m.gain_crossovers.tolist())
    assert [x["phase_margin_deg"] for x in cr["gain_crossovers"]] == pytest.approx(
        m.phase_margins_deg.tolist())
    assert m.closed_loop_stable and (m.phase_margins_deg < 0).any()
    neg = [x for x in cr["gain_crossovers"] if x["phase_margin_deg"] < 0]
    assert neg and all(any(f"{x['omega_rad_s']:.4g} rad/s" in n for n in cr["notes"])
                       for x in neg)
    lim = [x for x in cr["gain_crossovers"] if "delay" in x["limits"]]
    assert len(lim) == 1 and lim[0]["delay_margin_s"] == pytest.approx(m.delay_margin_s)


def test_frequency_response_arrays_are_the_loops(pendulum):
    a = analyse(pendulum, "LADRC", confirm=False)
    fr = a.frequency_response(n=200)
    ll = LinearLoop(pendulum, "LADRC", a.mode)
    np.testing.assert_array_equal(fr["L"], ll.loop(fr["omega"]))
    assert fr["magnitude_db"].shape == fr["phase_deg"].shape == (200,)
    d = a.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["confirmation"] is None and any("not confirmed" in w for w in d["warnings"])
    assert "not confirmed by simulation" in d["headline"]["delay_source"]


# ---- tuning constraints on margins -------------------------------------------------------
def _quiet_tune(*a, **kw):
    import warnings

    from tdeadrc.studies.tune import tune

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return tune(*a, progress=False, **kw)


def test_tuned_gain_margin_constraint_is_confirmed_by_the_simulation():
    scn = with_values(tdeadrc.load_scenario("dc-motor"), {"simulation.dt": 0.002})
    res = _quiet_tune(scn, {"eso.b0": (400.0, 900.0)}, controller="TDE-ADRC",
                      require="gain_margin_db >= 6", seed=2, maxiter=2, popsize=3)
    chk = res.config["margins_check"]
    assert chk["model"] == "discrete" and not chk["contradicted"]
    assert chk["constraints"][0]["simulated"] is True
    # independent check: the tuned plant with its numerator scaled by the simulated
    # factors converges just below and not just above; the lower end is >= 6 dB
    g = chk["simulated"]["gain"]
    tuned = res.scenario()
    assert g["first_failing_db"] > 6.0
    num = tuned.plant.num
    h = chk["simulated"]["horizon_s"]
    for db, want in ((g["last_converging_db"], True), (g["first_failing_db"], False)):
        k = 10 ** (db / 20)
        s = with_values(tuned, {"plant.num": [v * k for v in num]})
        assert (_status(s, "TDE-ADRC", 0.0, h) == "converged") is want


@pytest.mark.slow   # two tunes on the friction motor (their loops compiled for tuning)
def test_a_constraint_the_simulation_contradicts_returns_no_design(motor, tmp_path, capsys):
    """The friction motor's linearisation at rest promises ~0.25 s of delay margin; the
    simulated loop loses stability near 0.065 s: no design meeting 0.15 s is returned."""
    from tdeadrc.studies.tally import TuneError

    with pytest.raises(TuneError, match="simulation contradicts"):
        _quiet_tune(motor, {"tde.eta": (0.018, 0.022)}, controller="TDE-ADRC",
                    require="delay_margin >= 0.15", seed=1, maxiter=1, popsize=2,
                    out=tmp_path)
    data = json.loads((tmp_path / "tune.json").read_text())
    assert data["best"] == {} and not (tmp_path / "tuned.toml").exists()
    rej = data["config"]["rejected_design"]["best"]["tde.eta"]
    # independent check of the contradiction on the rejected design
    s = with_values(motor, {"controllers.TDE-ADRC.tde.eta": rej})
    assert _status(s, "TDE-ADRC", 0.15) != "converged"
    assert LinearLoop(s, "TDE-ADRC", "discrete").margins().delay_margin_s >= 0.15
    rc = cli.main(["tune", "plant-dc-motor", "--controller", "TDE-ADRC", "--param",
                   "tde.eta=0.018:0.022", "--require", "delay_margin >= 0.15", "--maxiter",
                   "1", "--popsize", "2", "--quiet", "--out", str(tmp_path / "cli")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc != 0 and len([ln for ln in err if "error" in ln]) == 1


def test_no_undetermined_verdict_where_the_other_model_decides(pendulum):
    a = analyse(pendulum, "TDE-ADRC", mode="continuous", confirm=False)
    assert a.mode == "continuous" and a.margins.closed_loop_stable is None
    v, src = a.verdict
    assert v == "stable" and src.startswith("Nyquist count, discrete model")
    assert a.discrete.closed_loop_stable is True
    d = a.to_dict()
    for k in ("mode", "model_reason", "verdict", "verdict_source", "crossings", "headline",
              "confirmation", "operating_point", "warnings", "seconds"):
        assert k in d
