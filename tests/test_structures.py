"""Every controller structure's specialised loop computes the floats of the general loop.

The loop a run takes is specialised (:mod:`tdeadrc.sim.codegen`): its structure's flags are
fixed and the branches they rule out removed from the source (``"structure"`` level), or
only the family's flags (``"family"``).  The rest of the suite runs the family loops
(tests/conftest.py), so this module checks the source rewrite itself for every structure
and variant a user can configure: the specialised loops' Python source, run as Python
(``py_func``: nothing compiled), against the general loop's, which reads every flag at run
time, sample for sample over a short run, bit for bit.  That numba compiles a loop's source
to the same floats is checked by tests/test_specialise.py, which runs the compiled levels.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

import tdeadrc
from tdeadrc.sim import loop
from tdeadrc.sim.build import compile_run

from conftest import with_paper_gains

#: steps of each run: long enough for the observer, the predictor, the TDE term and the
#: delays (50 steps) to act; Python runs about 10 000 steps of the loop per second
STEPS = 600

PLANT = {"num": [1.0], "den": [1.0, 2.0, 1.0], "output_delay": 0.05}
LADRC = {"structure": "LADRC", "nlsef": {"omega_c": 3.0}, "eso": {"b0": 1.0, "omega_o": 15.0}}
PID = {"structure": "PID", "pid": {"kp": 2.0, "ki": 1.0, "kd": 0.3, "tf": 0.05}}
SAT = {"enabled": True, "u_min": -1.5, "u_max": 1.5}


def _adrc(structure: str, **blocks) -> dict:
    return with_paper_gains({"structure": structure, **blocks})


#: id → (controller table, scenario tables): each structure, and each variant of a block or
#: of the plant's side that the loop takes a separate branch for
CASES: dict[str, tuple[dict, dict]] = {
    "ADRC-DI": (_adrc("ADRC-DI"), {}),
    "PESO-ADRC": (_adrc("PESO-ADRC"), {}),
    "TDE-ADRC": (_adrc("TDE-ADRC"), {}),
    "TDE-PESO-ADRC": (_adrc("TDE-PESO-ADRC"), {}),
    "LADRC": (LADRC, {}),
    "TDE-LADRC": ({**LADRC, "structure": "TDE-LADRC", "tde": {"eta": 0.001, "L": 0.001}}, {}),
    "LADRC order 1": ({**LADRC, "eso": {"order": 1, "b0": 0.5, "omega_o": 5.0}}, {}),
    "LADRC order 3": ({**LADRC, "eso": {"order": 3, "b0": 1.0, "omega_o": 20.0}},
                      {"plant": {"num": [1.0], "den": [1.0, 3.0, 3.0, 1.0],
                                 "output_delay": 0.05}}),
    "LADRC ZOH observer": ({**LADRC, "eso": {**LADRC["eso"], "discretization": "zoh"}}, {}),
    "LADRC observer from the output": ({**LADRC, "eso": {**LADRC["eso"], "init": "output"}},
                                       {"plant": {**PLANT, "x0": [0.0, 0.5]}}),
    "LADRC sampled": ({**LADRC, "sample_time": 0.005}, {}),
    "LADRC profile feedforward": (LADRC, {"reference": {"kind": "s-curve", "target": 1.0,
                                                        "v_max": 2.0, "a_max": 8.0,
                                                        "j_max": 50.0,
                                                        "derivatives": "profile"}}),
    "TD off": (_adrc("TDE-PESO-ADRC", td={"kind": "none"}), {}),
    "linear NLSEF": (_adrc("ADRC-DI", nlsef={"kind": "linear", "omega_c": 3.0}), {}),
    "fal NLSEF": (_adrc("ADRC-DI", nlsef={"kind": "fal", "kp": 5.0, "kd": 2.0,
                                          "alpha1": 0.75, "alpha2": 1.25, "delta": 0.05}), {}),
    "textbook law": (_adrc("ADRC-DI", law={"kind": "textbook"}), {}),
    "ESO fed the applied input": (_adrc("TDE-ADRC", eso={"input": "applied"}), {}),
    "predictor fed the applied input": (_adrc("PESO-ADRC", espo={"input": "applied"}), {}),
    "model-free predictor": (_adrc("PESO-ADRC", espo={"kind": "model_free"}), {}),
    "Euler predictor": (_adrc("PESO-ADRC", espo={"discretization": "euler"}), {}),
    "classical TDE": (_adrc("TDE-ADRC", tde={"kind": "classical", "L": 0.002}), {}),
    "TDE from the ESO's derivative": (_adrc("TDE-ADRC", tde={"ydd": "eso"}), {}),
    "saturation, observers applied": (_adrc("TDE-PESO-ADRC", saturation=SAT), {}),
    "saturation, observers command": (
        _adrc("TDE-PESO-ADRC", saturation={**SAT, "observers": "command"}), {}),
    "rate limit": (_adrc("TDE-ADRC", saturation={**SAT, "rate_max": 20.0}), {}),
    "series hysteresis": (_adrc("TDE-PESO-ADRC"), {"hysteresis": {"enabled": True}}),
    "additive hysteresis, Euler": (_adrc("TDE-ADRC"), {"hysteresis": {
        "enabled": True, "placement": "additive", "method": "euler"}}),
    "hysteresis in a state": (_adrc("ADRC-DI"), {"hysteresis": {
        "enabled": True, "placement": "state", "state_index": 1}}),
    "state disturbance (Eq. 26)": (_adrc("TDE-PESO-ADRC"), {"disturbance": {"eq26": {
        "enabled": True}}}),
    "PID": (PID, {}),
    "PID saturated, back-calculation": ({**PID, "saturation": SAT}, {}),
    "PID saturated, clamping": ({**PID, "saturation": SAT,
                                 "pid": {**PID["pid"], "anti_windup": "clamping"}}, {}),
    "PID saturated, no anti-windup": ({**PID, "saturation": {**SAT, "rate_max": 10.0},
                                       "pid": {**PID["pid"], "anti_windup": "none"}}, {}),
    "SP-PID": ({"structure": "SP-PID", "pid": {"kp": 1.0, "ki": 0.5}}, {}),
    "FSP-PID": ({"structure": "FSP-PID", "pid": {"kp": 1.0, "ki": 0.5},
                 "smith": {"filter_tf": 0.1}}, {}),
}


def _scenario(ctrl: dict, extra: dict):
    data = {"name": "structures", "simulation": {"dt": 0.001, "t_final": 2.0},
            "plant": PLANT, "controllers": [{"name": "c", **copy.deepcopy(ctrl)}],
            **copy.deepcopy(extra)}
    return tdeadrc.load_scenario(data)


def _as_python(kernel, run) -> tuple:
    """``kernel``'s source run as Python for :data:`STEPS` steps: steps done, y, the
    recorded channels, the effort indices."""
    y = np.zeros(STEPS)
    rec = np.zeros((STEPS, loop.NREC))
    eff = np.full(loop.NEFF, np.nan)
    done = kernel.py_func(*run.kernel_args(), y, rec, eff)
    return done, y, rec, eff


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("case", list(CASES))
def test_specialised_loop_source_computes_the_general_loops_floats(case):
    ctrl, extra = CASES[case]
    scn = _scenario(ctrl, extra)
    run = compile_run(scn, scn.controllers[0])
    run.ip[loop.I_N] = STEPS
    general = _as_python(loop.general_loop(run.kernel), run)
    assert general[0] == STEPS
    # the run is not trivial: the control acts and the output moves
    assert np.ptp(general[1]) > 1e-3 and np.ptp(general[2][:, loop.R_U]) > 1e-3
    for level in loop.SPECIALISE_LEVELS:
        kernel = loop.restructured(run.kernel, run.fp, run.ip, level)
        assert kernel is not loop.general_loop(run.kernel)
        got = _as_python(kernel, run)
        assert got[0] == general[0], level
        assert np.array_equal(got[1], general[1]), level
        assert np.array_equal(got[2], general[2]), level
        assert np.array_equal(got[3], general[3], equal_nan=True), level


def test_the_cases_cover_every_flag_of_the_structure_level():
    """Every flag the structure level fixes takes each of its values in some case (a
    flag added to the loop without a case here fails this test)."""
    seen: dict[str, set] = {}
    for ctrl, extra in CASES.values():
        scn = _scenario(ctrl, extra)
        run = compile_run(scn, scn.controllers[0])
        for name, value in loop.structure(run.fp, run.ip, "structure"):
            seen.setdefault(name, set()).add(value)
    single = {name: values for name, values in seen.items() if len(values) < 2}
    assert not single, single
