"""Tuning rules against their published closed forms; FOPDT identification."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tdeadrc.cli.main import main
from tdeadrc.scenario.config import validate_scenario
from tdeadrc.studies import tuning_rules as tr


@pytest.mark.parametrize("K,T,theta", [(1.0, 10.0, 2.0), (2.5, 3.0, 4.0), (-0.7, 1.0, 0.1)])
def test_rules_equal_closed_forms(K, T, theta):
    s = tr.simc_pi(K, T, theta)
    assert s.Kc == pytest.approx(T / (K * 2 * theta), rel=1e-15)
    assert s.Ti == pytest.approx(min(T, 8 * theta), rel=1e-15)
    s2 = tr.simc_pi(K, T, theta, tau_c=0.5)
    assert s2.Kc == pytest.approx(T / (K * (0.5 + theta)), rel=1e-15)
    a = tr.amigo_pi(K, T, theta)
    assert a.Kc == pytest.approx(0.15 / K + (0.35 - theta * T / (theta + T) ** 2) * T / (K * theta))
    assert a.Ti == pytest.approx(0.35 * theta + 13 * theta * T**2 / (T**2 + 12 * theta * T
                                                                    + 7 * theta**2))
    d = tr.amigo_pid(K, T, theta)
    assert (d.Kc, d.Ti, d.Td) == pytest.approx(((0.2 + 0.45 * T / theta) / K,
                                                (0.4 * theta + 0.8 * T) * theta / (theta + 0.1 * T),
                                                0.5 * theta * T / (0.3 * theta + T)))
    zn = tr.ziegler_nichols(K, T, theta, "PID")
    assert (zn.Kc, zn.Ti, zn.Td) == pytest.approx((1.2 * T / (K * theta), 2 * theta, theta / 2))
    assert tr.ziegler_nichols(K, T, theta, "PI").Ti == pytest.approx(3 * theta)
    # parallel form
    assert (zn.kp, zn.ki, zn.kd) == pytest.approx((zn.Kc, zn.Kc / zn.Ti, zn.Kc * zn.Td))


def test_simc_matches_the_issue_example():
    r = tr.simc_pi(1.0, 10.0, 2.0)
    assert (r.Kc, r.Ti) == (2.5, 10.0)


def test_fit_recovers_a_true_fopdt_plant():
    scn = validate_scenario({"name": "f", "simulation": {"dt": 0.05, "t_final": 60.0},
                             "plant": {"num": [2.0], "den": [5.0, 1.0], "output_delay": 1.35},
                             "controllers": [{"structure": "PID"}]})
    t, y = tr.step_of_plant(scn, amplitude=0.5)
    m = tr.fit_fopdt(t, y, step=0.5)
    assert (m.K, m.T, m.theta) == pytest.approx((2.0, 5.0, 1.35), rel=1e-8)
    assert m.rms_error < 1e-10


def test_fit_of_noisy_shifted_data_and_bad_input():
    t = np.arange(0, 50, 0.1)
    true = tr.FOPDT(-1.5, 4.0, 2.0)
    rng = np.random.default_rng(1)
    y = 3.0 + np.where(t >= 5.0, true.step(t - 5.0, 2.0), 0.0) + 0.002 * rng.standard_normal(t.size)
    m = tr.fit_fopdt(t, y, step=2.0, t_step=5.0)
    assert m.K == pytest.approx(-1.5, rel=1e-3)
    assert m.T == pytest.approx(4.0, rel=1e-2)
    assert m.theta == pytest.approx(2.0, abs=0.02)
    assert m.rms_error == pytest.approx(0.002, rel=0.2)
    with pytest.raises(ValueError, match="step"):
        tr.fit_fopdt(t, y, step=0.0)
    with pytest.raises(ValueError, match="did not change"):
        tr.fit_fopdt(t, np.zeros_like(t))


def test_cli_fit_fopdt_scenario_and_csv(tmp_path, capsys):
    t = np.arange(0, 80, 0.1)
    y = np.where(t >= 1.0, tr.FOPDT(1.0, 10.0, 2.0).step(t - 1.0, 1.0), 0.0)
    u = np.where(t >= 1.0, 1.0, 0.0)
    f = tmp_path / "step.csv"
    f.write_text("t,u,y\n" + "".join(f"{float(a)!r},{float(b)!r},{float(c)!r}\n" for a, b, c in zip(t, u, y)))
    assert main(["fit-fopdt", "--csv", str(f), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["K"], out["T"], out["theta"]) == pytest.approx((1.0, 10.0, 2.0), rel=1e-6)
    simc = out["rules"][0]
    assert simc["rule"] == "SIMC PI" and simc["kp"] == pytest.approx(2.5, rel=1e-6)
    assert main(["fit-fopdt", "paper-4.1"]) == 0
    assert "SIMC PI" in capsys.readouterr().out
    assert main(["fit-fopdt"]) == 2
    assert "one of them" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("t,y\n0,1\n0.1,x\n")
    assert main(["fit-fopdt", "--csv", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "line 3" in err and len(err.strip().splitlines()) == 1
    assert math.isfinite(out["rms_error"])
