"""The README recipe ("TDE-ADRC on your plant") converges on plants that are not the paper's.

Each run must settle inside its run (2 % band), end at the reference, overshoot little,
and have stopped moving: the envelope of |dy/dt| over the last quarter of the run is a tiny
fraction of its peak and smaller than over the quarter before (a decaying, not a sustained,
oscillation).  These checks are computed here from the output alone.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import tdeadrc
from tdeadrc.scenario.config import ConfigError

ROOT = Path(__file__).resolve().parent.parent


def _converged(res, max_overshoot: float) -> None:
    """Settled within the first half of the run, at the reference, and still."""
    scn = res.scenario
    amp, t_final = scn.reference.amplitude, scn.simulation.t_final
    y, t = res.y, res.t
    assert (res.status != "diverged"), res.name
    ts = res.metrics["settling_time"]
    assert ts is not None and ts < 0.5 * t_final, (res.name, ts)
    assert res.metrics["overshoot"] < max_overshoot, res.name
    speed = np.abs(np.diff(y)) / (t[1] - t[0])
    n = speed.size
    last, before = speed[3 * n // 4:].max(), speed[n // 2: 3 * n // 4].max()
    assert last < 0.6 * before and last < 1e-3 * speed.max(), res.name
    assert abs(y[-1] - amp) < 1e-4 * abs(amp), res.name


@pytest.mark.parametrize("name", ["dc-motor", "fopdt"])
def test_shipped_user_plants_converge(name):
    scn = tdeadrc.load_scenario(name)
    assert {c.structure for c in scn.controllers} == {"LADRC", "ADRC-DI", "TDE-ADRC"}
    runs = tdeadrc.simulate_all(scn, record=False)
    for res in runs.values():
        _converged(res, max_overshoot=15.0)


def test_dc_motor_recipe_values():
    # ωc = 0.25/τ for τ = 20 ms; b0 = C·A·B = 200 raised by 25 % for a 6 dB gain margin
    # (twice that for TDE-ADRC); the rest derived
    scn = tdeadrc.load_scenario("dc-motor")
    for c in scn.controllers:
        assert c.nlsef.omega_c == pytest.approx(0.25 / 0.02)
        assert c.eso.omega_o == pytest.approx(5 * 12.5) and c.eso.design_delay == 0.02
        assert c.eso.b0 == (500.0 if c.uses_tde else 250.0)


@pytest.mark.parametrize("name", ["dc-motor", "fopdt"])
def test_recipe_leaves_a_gain_margin(name):
    from tdeadrc.analysis.freqresp import linearize

    scn = tdeadrc.load_scenario(name)
    for c in scn.controllers:
        m = linearize(scn, c.name).margins()
        assert m.closed_loop_stable and m.gain_margin_db > 6.0, (c.name, m.gain_margin_db)


@pytest.mark.parametrize("name, omega_c, t_final", [("dc-motor", 10.0, 4.0),
                                                     ("dc-motor", 15.0, 4.0),
                                                     ("fopdt", 0.2, 300.0),
                                                     ("fopdt", 0.3, 300.0)])
def test_recipe_tolerates_the_bandwidth_off_by_20_percent(name, omega_c, t_final):
    scn = tdeadrc.load_scenario(name, [f"controllers.{i}.nlsef.omega_c={omega_c}"
                                       for i in range(3)] + [f"simulation.t_final={t_final}"])
    for res in tdeadrc.simulate_all(scn, record=False).values():
        _converged(res, max_overshoot=15.0)


def _readme_scenario() -> dict:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("### Your own scenario", 1)[1]
    block = re.search(r"```toml\n(.*?)```", section, re.S).group(1)
    return tomllib.loads(block)


def test_readme_example_converges():
    scn = tdeadrc.load_scenario(_readme_scenario())
    assert any(c.uses_tde for c in scn.controllers)
    for res in tdeadrc.simulate_all(scn, record=False).values():
        _converged(res, max_overshoot=5.0)


# slow: the shipped example end to end, in a process of its own
@pytest.mark.slow
def test_custom_plant_example_converges(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "custom_plant_ladrc.py")],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 2 and all("status=converged" in ln and "nan" not in ln for ln in lines)
    settle = [float(re.search(r"settling=([0-9.]+) s", ln).group(1)) for ln in lines]
    assert all(s < 10.0 for s in settle)  # of a 20 s run


def test_load_scenario_takes_a_python_control_plant():
    control = pytest.importorskip("control")
    from tdeadrc.plants.lti import LTIPlant
    from tdeadrc.scenario.load import load_scenario

    paper = load_scenario("paper-4.1")
    ref = tdeadrc.simulate(paper, "TDE-ADRC", record=False)
    sys_ = control.tf([2], [1, 3, 2])
    data = paper.given()
    data["plant"] = LTIPlant.from_control(sys_, output_delay=0.1)
    got = tdeadrc.simulate(load_scenario(data), "TDE-ADRC", record=False)
    # another realisation of the same 2/(s^2+3s+2) e^{-0.1 s}: equal up to rounding
    np.testing.assert_allclose(got.y, ref.y, rtol=1e-9, atol=1e-12)
    # a bare control system is taken with no delay
    data["plant"] = sys_
    bare = load_scenario(data)
    assert bare.plant.output_delay == 0.0 and bare.plant.input_delay == 0.0
    ref0 = tdeadrc.simulate(load_scenario(paper, "plant.output_delay=0"), "TDE-ADRC",
                            record=False)
    np.testing.assert_allclose(tdeadrc.simulate(bare, "TDE-ADRC", record=False).y, ref0.y,
                               rtol=1e-9, atol=1e-12)
    data["plant"] = control.tf([[[1]], [[1]]], [[[1, 1]], [[1, 2]]])  # two outputs
    with pytest.raises(ConfigError, match="SISO"):
        load_scenario(data)
