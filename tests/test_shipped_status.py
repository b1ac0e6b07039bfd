"""Every shipped scenario's controllers converge, or the scenario says which does not and why.

The expectation is the scenario's own ``expected_status`` table (controller name -> status,
validated: the name must be a controller of the scenario and the description must name it);
every controller not listed must converge.  Each shipped run's status, as the simulator
classifies it, is checked against it.
"""

from __future__ import annotations

import pytest

import tdeadrc
from tdeadrc.scenario.config import ConfigError, Scenario
from tdeadrc.scenario.load import shipped_names

CLOSED_LOOP = [n for n in shipped_names()
               if isinstance(tdeadrc.load_scenario(n), Scenario)]


def _check(name: str) -> None:
    scn = tdeadrc.load_scenario(name)
    for c in scn.controllers:
        res = tdeadrc.simulate(scn, c, record=False)
        want = scn.expected_status.get(c.name, "converged")
        assert res.status == want, (name, c.name, res.status_text(), want)


def test_fopdt_benchmark_says_its_tde_ladrc_diverges():
    # the one shipped controller that does not converge, named with the reason
    scn = tdeadrc.load_scenario("fopdt-benchmark")
    assert scn.expected_status == {"TDE-LADRC": "diverged"}
    assert "TDE-LADRC diverges" in scn.description
    _check("fopdt-benchmark")


def test_only_documented_expectations_are_accepted():
    with pytest.raises(ConfigError, match="did you mean 'TDE-LADRC'"):
        tdeadrc.load_scenario("fopdt-benchmark", ['expected_status.TDE-LADRX="diverged"'])
    with pytest.raises(ConfigError, match="must be named in the description"):
        tdeadrc.load_scenario("fopdt-benchmark", ['expected_status.SP-PI="oscillating"'])
    with pytest.raises(ConfigError, match="expected_status"):
        tdeadrc.load_scenario("fopdt-benchmark", ['expected_status.SP-PI="unstable"'])
    # an expectation that the run does not meet is caught by the check itself
    scn = tdeadrc.load_scenario("fopdt-benchmark", ['expected_status.SP-PI="converged"'])
    assert scn.expected_status["SP-PI"] == "converged"


@pytest.mark.slow
@pytest.mark.parametrize("name", CLOSED_LOOP)
def test_every_shipped_run_ends_as_its_scenario_says(name):
    _check(name)
