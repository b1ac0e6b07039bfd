"""The C99 export computes what the simulation's controller computes.

For every structure and the main options, a short run of the closed loop is simulated; its
``(t, r, y)`` is written as CSV; the exported controller and its replay harness are
compiled with the system C compiler (``cc -std=c99 -O2 -Wall -Wextra -Werror
-ffp-contract=off``) and the trace replayed.  In double precision the commands must equal
the simulation's bit for bit (``%.17g`` reads back exactly); in single precision they must
stay within :data:`FLOAT_RTOL` of ``max |u|`` over the whole run.  The controller reads the
recorded output, so what the plant does (hysteresis, the Eq. 26 disturbance, the
perturbation at 1 s) only shapes the trace: the runs use the Section 4.4 plant, which
exercises the controller hardest; the PID family runs on a first-order plant with dead time.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import tdeadrc
from conftest import with_paper_gains
from tdeadrc.cli import main as cli_main
from tdeadrc.scenario.config import Controller
from tdeadrc.scenario.load import read_raw
from tdeadrc.deploy.export_c import ExportError, export_c, render
from tdeadrc.deploy.realtime import BAD_R, BAD_Y, STATE_LOST

CC = shutil.which(os.environ.get("CC", "cc"))
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler: neither $CC nor cc found "
                                                 "on the PATH")
CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off"]
#: the float build must not compute anything in double behind the user's back
FLOAT_CFLAGS = CFLAGS + ["-Wdouble-promotion", "-Wfloat-conversion"]

#: Single precision: largest |u_float - u_double| over a run, relative to max |u|.
#: float's unit roundoff is 6e-8.  The measured y'' divides a second difference of y by
#: dt² = 1e-6 s², so rounding y to float (|y| ~ 1) alone perturbs y'' by up to ~0.2 and the
#: TDE term by eta times that; and the controller has integral action (the ESO's z3, the
#: predictor's d_hat, the recursive classical TDE), which in an open-loop replay
#: accumulates the rounding with no feedback to remove it, so the difference grows with
#: the run's length (about 1e-3 after 40 s of Section 4.4, 1e-5 to 2e-4 after the 2.5 s
#: runs here, the largest with rate limit and anti-windup).  1e-3 for these 2500-sample
#: runs leaves a margin for other float libms while any real mistake (a wrong sign, gain,
#: delay or branch) gives differences of order 1.
FLOAT_RTOL = 1e-3

#: the Section 4.4 plant for 2.5 s, with its perturbation and delay change moved to 1 s
BASE, _ = read_raw("paper-4.4")
BASE["simulation"]["t_final"] = 2.5
BASE["plant"]["switches"][0]["t"] = 1.0
BASE["plant"]["delay_schedule"][0]["t"] = 1.0
BASE["metrics"]["overshoot_windows"]["overshoot_20_22"] = [1.0, 2.5]

_SAT = {"enabled": True, "u_min": -1.0, "u_max": 1.6, "rate_max": 20.0}
_LIN = {"nlsef": {"omega_c": 1.0}, "eso": {"omega_o": 10.0, "b0": 3.0}}

#: case -> controller table; every structure, then the options
CASES: dict[str, dict] = {
    "ADRC-DI": {"structure": "ADRC-DI"},
    "PESO-ADRC": {"structure": "PESO-ADRC", "espo": {"omega_e": 4.0}},
    "TDE-ADRC": {"structure": "TDE-ADRC"},
    "TDE-PESO-ADRC": {"structure": "TDE-PESO-ADRC", "espo": {"omega_e": 4.0}},
    "LADRC": {"structure": "LADRC", **_LIN},
    "TDE-LADRC": {"structure": "TDE-LADRC", **_LIN},
    # magnitude and rate limits that bite, anti-windup on (observers see u_sat)
    "sat-rate-aw": {"structure": "TDE-ADRC", "saturation": _SAT},
    "peso-sat-rate-aw": {"structure": "TDE-PESO-ADRC", "espo": {"omega_e": 4.0},
                         "saturation": _SAT},
    "ladrc-sat-rate-aw": {"structure": "LADRC", **_LIN,
                          "saturation": {"enabled": True, "u_min": -0.5, "u_max": 1.2,
                                         "rate_max": 10.0}},
    # limits without anti-windup: the observers see the command
    "sat-command": {"structure": "TDE-PESO-ADRC", "espo": {"omega_e": 4.0},
                    "saturation": {**_SAT, "observers": "command"}},
    "classical-tde": {"structure": "TDE-ADRC",
                      "tde": {"kind": "classical", "eta": 0.01, "L": 0.02}},
    "classical-tde-ydd-eso": {"structure": "TDE-ADRC",
                              "tde": {"kind": "classical", "eta": 0.003, "L": 0.02,
                                      "ydd": "eso"}},
    "ydd-eso": {"structure": "TDE-PESO-ADRC", "espo": {"omega_e": 4.0},
                "tde": {"ydd": "eso"}},
    # model-free predictor, Euler, fed the applied control; ESO fed the applied control
    "model-free-espo": {"structure": "PESO-ADRC", "eso": {"input": "applied"},
                        "espo": {"kind": "model_free", "omega_e": 4.0, "input": "applied",
                                 "discretization": "euler"}},
    # a mismatched nominal model for the predictor, magnitude limit only
    "espo-model-sat": {"structure": "PESO-ADRC",
                       "espo": {"omega_e": 4.0, "model": {"num": [2.2],
                                                          "den": [1.0, 3.3, 2.0]}},
                       "saturation": {"enabled": True, "u_min": -0.5, "u_max": 1.5}},
    # textbook law, linear feedback, no TD, fal exponents off the fast paths (pow)
    "textbook-law": {"structure": "ADRC-DI", "law": {"kind": "textbook"},
                     "td": {"kind": "none"}, "nlsef": {"kind": "linear", "kp": 4.0, "kd": 4.0},
                     "eso": {"a2": 0.6, "a3": 0.3}},
}

#: the PID family on a first-order plant with dead time, K/(10 s + 1) e^{-2 s}, at 0.1 s
PID_BASE = {"name": "fopdt", "simulation": {"dt": 0.1, "t_final": 30.0},
            "plant": {"num": [1.0], "den": [10.0, 1.0], "output_delay": 2.0}}
_PID_SAT = {"enabled": True, "u_min": -0.5, "u_max": 2.0, "rate_max": 1.0}
_PID_FULL = {"kp": 3.0, "ki": 0.4, "kd": 2.0, "tf": 0.5, "b": 0.8, "c": 0.5}
PID_CASES: dict[str, dict] = {
    # derivative with filter, setpoint weights, back-calculation with the limits biting
    "pid-backcalc-sat": {"structure": "PID", "pid": _PID_FULL, "saturation": _PID_SAT},
    "pid-clamping-sat": {"structure": "PID", "pid": {**_PID_FULL, "anti_windup": "clamping"},
                         "saturation": _PID_SAT},
    "SP-PID": {"structure": "SP-PID", "pid": {"kp": 2.5, "ki": 0.25}},
    # filter with lead, mismatched model gain, limits biting
    "FSP-PID": {"structure": "FSP-PID", "pid": {"kp": 2.5, "ki": 0.25, "kd": 0.5, "tf": 0.2},
                "smith": {"filter_tf": 1.0, "filter_lead": 0.3, "gain_factor": 0.9},
                "saturation": _PID_SAT},
}
CASES.update(PID_CASES)
#: cases whose limiter feeds the observers what it applied: step_applied(u_sat) must
#: reproduce them
APPLIED_CASES = ["sat-rate-aw", "peso-sat-rate-aw", "ladrc-sat-rate-aw", "espo-model-sat",
                 "pid-backcalc-sat", "pid-clamping-sat", "FSP-PID"]


def scenario(case: str):
    if case in PID_CASES:
        return tdeadrc.load_scenario({**PID_BASE,
                                      "controllers": [dict(PID_CASES[case], name=case)]})
    data = dict(BASE)
    data["controllers"] = [with_paper_gains(dict(CASES[case], name=case))]
    return tdeadrc.load_scenario(data)


def _family(cases: dict[str, dict]):
    """All of ``cases`` as the controllers of one scenario, each with its own name."""
    if cases is PID_CASES:
        return tdeadrc.load_scenario({**PID_BASE, "controllers": [
            dict(spec, name=case) for case, spec in cases.items()]})
    data = dict(BASE)
    data["controllers"] = [with_paper_gains(dict(spec, name=case))
                           for case, spec in cases.items()]
    return tdeadrc.load_scenario(data)


#: every ADRC case in one scenario, and every PID case in another: their runs share their
#: family's compiled loop (the ADRC one is the paper's, compiled by the install's
#: warm-up) instead of compiling one loop per structure, which took over a minute here.
#: Either loop gives the numbers of the structure's own loop bit for bit
#: (tests/test_specialise.py), so the proof below is not weakened by it.
_FAMILIES: dict[str, object] = {}


def family_scenario(case: str):
    """The scenario of :data:`_FAMILIES` that holds ``case``'s controller."""
    key = "pid" if case in PID_CASES else "adrc"
    if key not in _FAMILIES:
        _FAMILIES[key] = _family(PID_CASES if key == "pid" else
                                 {c: v for c, v in CASES.items() if c not in PID_CASES})
    return _FAMILIES[key]


def write_trace(path: Path, res, applied: bool = False) -> None:
    cols = [res.t, res.signals["r"], res.signals["y"]] + ([res.signals["u_sat"]] if applied
                                                          else [])
    with open(path, "w") as f:
        f.write("t,r,y" + (",u_applied" if applied else "") + "\n")
        for row in zip(*cols):
            f.write(",".join(repr(float(v)) for v in row) + "\n")


def compile_export(out: Path, prefix: str = "ctrl", single: bool = False,
                   extra_sources: tuple[str, ...] = (), exe: str = "replay") -> Path:
    flags = FLOAT_CFLAGS if single else CFLAGS
    srcs = [f"{prefix}.c"] + list(extra_sources or (f"{prefix}_replay.c",))
    cmd = [CC, *flags, *srcs, "-o", exe, "-lm"]
    proc = subprocess.run(cmd, cwd=out, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, f"{' '.join(cmd)}:\n{proc.stderr}"
    return out / exe


def replay_all(exe: Path, trace: Path, applied: bool = False
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The harness's ``u``, ``u_sat`` and status word per sample."""
    args = [str(exe)] + (["--applied"] if applied else []) + [str(trace)]
    proc = subprocess.run(args, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "u,u_sat,status"
    vals = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    return vals[:, 0], vals[:, 1], vals[:, 2].astype(np.int64)


def replay(exe: Path, trace: Path, applied: bool = False) -> tuple[np.ndarray, np.ndarray]:
    u, u_sat, status = replay_all(exe, trace, applied)
    assert not status.any(), "a clean trace set the guard's status"
    return u, u_sat


class Built:
    """One case simulated once and its exports compiled once (double and float)."""

    def __init__(self, case: str, root: Path):
        self.case = case
        self.scn = family_scenario(case)
        self.res = tdeadrc.simulate(self.scn, case)
        assert self.res.metrics["itae"] is not None, f"{case}: the reference run stopped"
        self.trace = root / "trace.csv"
        write_trace(self.trace, self.res)
        self.root = root
        self.dirs = {single: root / ("float" if single else "double")
                     for single in (False, True)}
        for single, out in self.dirs.items():
            export_c(self.scn, case, out, single=single)
        self._exe: dict[bool, Path | Exception] = {}

    def build(self, single: bool) -> None:
        try:
            self._exe[single] = compile_export(self.dirs[single], single=single)
        except Exception as e:               # reported by the test that needs it
            self._exe[single] = e

    def exe(self, single: bool) -> Path:
        if single not in self._exe:
            self.build(single)
        got = self._exe[single]
        if isinstance(got, Exception):
            raise got
        return got


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """Every case, simulated and compiled up front (the compilations run in parallel).

    Twenty short runs on two shared loops (:func:`family_scenario`) and forty C builds:
    the tests that use it are marked ``slow`` (``make test`` and CI run them; ``make
    test-fast`` leaves them out)."""
    if CC is None:
        pytest.skip("no C compiler: neither $CC nor cc found on the PATH")
    cache = {case: Built(case, tmp_path_factory.mktemp(case)) for case in CASES}
    with ThreadPoolExecutor(max_workers=8) as pool:
        list(pool.map(lambda job: job[0].build(job[1]),
                      [(b, single) for b in cache.values() for single in (False, True)]))
    return cache.__getitem__


# ---- the proof ---------------------------------------------------------------------------

@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("case", list(CASES))
def test_double_export_reproduces_the_simulation_bit_for_bit(built, case):
    b = built(case)
    u, u_sat = replay(b.exe(False), b.trace)
    s = b.res.signals
    assert u.shape == s["u"].shape
    bad = np.flatnonzero(u != s["u"])
    assert bad.size == 0, (f"{bad.size} samples differ, first at t = {b.res.t[bad[0]]}: "
                           f"{u[bad[0]]!r} vs {s['u'][bad[0]]!r}")
    assert np.array_equal(u_sat, s["u_sat"])
    if b.scn.controller(b.case).saturation.enabled:
        # the limits were active, so the limiter's path was exercised
        assert np.count_nonzero(s["u"] != s["u_sat"]) > 10


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("case", list(CASES))
def test_float_export_stays_within_tolerance(built, case):
    b = built(case)
    u, u_sat = replay(b.exe(True), b.trace)
    s = b.res.signals
    scale = np.max(np.abs(s["u"]))
    err = np.max(np.abs(u - s["u"])) / scale
    assert err <= FLOAT_RTOL, f"max |du| / max |u| = {err:.3g}"
    assert np.max(np.abs(u_sat - s["u_sat"])) / scale <= FLOAT_RTOL
    # it is a float computation, not the double one
    assert not np.array_equal(u, s["u"])


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("case", APPLIED_CASES)
def test_step_applied_fed_the_limited_value_reproduces_the_internal_limiter(built, case,
                                                                             tmp_path):
    b = built(case)
    trace = tmp_path / "applied.csv"
    write_trace(trace, b.res, applied=True)
    u, echo = replay(b.exe(False), trace, applied=True)
    assert np.array_equal(echo, b.res.signals["u_sat"])
    assert np.array_equal(u, b.res.signals["u"])


@pytest.mark.slow
@needs_cc
def test_step_applied_with_another_limit_changes_what_the_observers_see(built, tmp_path):
    # the applied value really reaches the observers: a tighter outside limit than the
    # exported one gives other commands (and a looser one than the simulated, too)
    b = built("sat-rate-aw")
    trace = tmp_path / "tighter.csv"
    res = b.res
    tight = np.clip(res.signals["u_sat"], -0.5, 1.0)
    with open(trace, "w") as f:
        for row in zip(res.t, res.signals["r"], res.signals["y"], tight):
            f.write(",".join(repr(float(v)) for v in row) + "\n")
    u, echo = replay(b.exe(False), trace, applied=True)
    assert np.array_equal(echo, tight)
    assert not np.allclose(u, res.signals["u"])


@pytest.mark.slow
@needs_cc
def test_replay_reads_a_result_csv_by_column_names(built, tmp_path):
    # Result.to_csv has t, y, u, ..., u_sat, r, e: the harness picks t, r, y by name
    b = built("TDE-PESO-ADRC")
    path = tmp_path / "result.csv"
    b.res.to_csv(path)
    u, _ = replay(b.exe(False), path)
    assert np.array_equal(u, b.res.signals["u"])


@pytest.mark.slow
@needs_cc
def test_replay_refuses_a_short_line(built, tmp_path):
    b = built("ADRC-DI")
    path = tmp_path / "bad.csv"
    path.write_text("t,r,y\n0.0,1.0,0.0\n0.001,1.0\n")
    proc = subprocess.run([str(b.exe(False)), str(path)], capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 2
    assert "line 3" in proc.stderr


@needs_cc
def test_exported_controller_in_a_c_plant_loop_reproduces_the_closed_loop(tmp_path):
    # the Section 4.4 plant of the C yardstick with the exported controller linked in:
    # the whole closed loop (2 s, perturbation and delay change at 1 s) equals the kernel's
    import importlib.util
    import sys

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_export_c.py"
    spec = importlib.util.spec_from_file_location("bench_export_c", path)
    bench = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = bench
    spec.loader.exec_module(bench)
    short = ["simulation.t_final=2.0", "plant.switches.0.t=1.0",
             "plant.delay_schedule.0.t=1.0", "metrics.overshoot_windows.overshoot_20_22=[1.0, 2.0]"]
    run = bench.yard.load_run(short)
    export_c(tdeadrc.load_scenario("paper-4.4", overrides=short), "TDE-PESO-ADRC", tmp_path)
    lib = bench.yard.CLoop(bench.build_export_loop(tmp_path, tmp_path / "libloop44x.so"))
    from tdeadrc.sim.loop import NEFF

    eff, eff_nb = np.full(NEFF, np.nan), np.zeros(NEFF)
    done, y = lib.run(run, eff=eff)
    done_nb, y_nb = bench.yard.numba_run(run, eff=eff_nb)
    assert done == done_nb == run.n_steps
    assert np.array_equal(y, y_nb), f"max |dy| = {np.max(np.abs(y - y_nb)):.3e}"
    assert np.array_equal(eff, eff_nb)      # the commands, as the effort indices see them


# ---- reset, set_params ---------------------------------------------------------------------

_DRIVER = r"""
#include <math.h>
#include <stdio.h>
#include "ctrl.h"
/* drv ORIGIN TRACE: A starts at 0 on (r, y); B is reset to ORIGIN and fed (r + ORIGIN,
 * y + ORIGIN); C gets set_params with the same values every sample; REST is reset to
 * ORIGIN and held at r = y = ORIGIN; ZERO is held there without the reset. */
int main(int argc, char **argv)
{
    (void)argc;
    double c;
    sscanf(argv[1], "%lf", &c);
    FILE *f = fopen(argv[2], "r");
    char line[512];
    ctrl_state a, b, cc, rest, zero;
    ctrl_init(&a, &ctrl_default_params);
    ctrl_init(&b, &ctrl_default_params);
    ctrl_reset(&b, c);
    ctrl_init(&cc, &ctrl_default_params);
    ctrl_init(&rest, &ctrl_default_params);
    ctrl_reset(&rest, c);
    ctrl_init(&zero, &ctrl_default_params);
    double dmax = 0.0, umax = 0.0, rmax = 0.0, zmax = 0.0, cmax = 0.0, z1b = 0.0;
    if (fgets(line, sizeof line, f) == NULL)
        return 1;
    int first = 1;
    while (fgets(line, sizeof line, f) != NULL) {
        double t, r, y;
        if (sscanf(line, "%lf,%lf,%lf", &t, &r, &y) != 3)
            return 1;
        double ua = ctrl_step(&a, r, y);
        double ub = ctrl_step(&b, r + c, y + c);
        ctrl_set_params(&cc, &ctrl_default_params);
        double uc = ctrl_step(&cc, r, y);
        if (first) {
            z1b = b.z1 + b.y0;
            first = 0;
        }
        dmax = fmax(dmax, fabs(ua - ub));
        umax = fmax(umax, fabs(ua));
        cmax = fmax(cmax, fabs(ua - uc));
        rmax = fmax(rmax, fabs(ctrl_step(&rest, c, c)));
        zmax = fmax(zmax, fabs(ctrl_step(&zero, c, c)));
    }
    printf("%.17g %.17g %.17g %.17g %.17g %.17g\n", dmax, umax, cmax, rmax, zmax, z1b);
    return 0;
}
"""


@pytest.mark.slow
@needs_cc
def test_reset_makes_the_output_origin_and_set_params_keeps_the_state(built, tmp_path):
    b = built("TDE-PESO-ADRC")
    export_c(b.scn, b.case, tmp_path)
    (tmp_path / "drv.c").write_text(_DRIVER)
    exe = compile_export(tmp_path, extra_sources=("drv.c",), exe="drv")
    origin = 2.5
    out = subprocess.run([str(exe), repr(origin), str(b.trace)], capture_output=True,
                         text=True, check=True).stdout.split()
    dmax, umax, cmax, rmax, zmax, z1b = map(float, out)
    # shifting r and y by the origin reset() was given changes only rounding
    assert dmax <= 1e-9 * umax
    # set_params between samples keeps every state: the same commands to the bit
    assert cmax == 0.0
    # after reset(origin) a loop resting at the origin stays quiet ...
    assert rmax == 0.0
    # ... while a controller started at 0 would kick
    assert zmax > 1.0
    # the ESO's output estimate starts at the origin
    assert z1b == pytest.approx(origin, abs=1e-2)


# ---- what the generated code is made of ---------------------------------------------------

#: the only functions the controller may call
LIBM = {"sqrt", "pow", "frexp", "ldexp", "sqrtf", "powf", "frexpf", "ldexpf"}


@needs_cc
@pytest.mark.skipif(shutil.which("nm") is None, reason="no nm on the PATH")
@pytest.mark.parametrize("single", [False, True], ids=["double", "float"])
def test_controller_object_needs_only_libm_and_has_no_mutable_globals(tmp_path, single):
    scn = scenario("peso-sat-rate-aw")
    export_c(scn, "peso-sat-rate-aw", tmp_path, prefix="motor", single=single)
    for name in ("motor.h", "motor.c"):
        includes = re.findall(r"#include\s*(\S+)", (tmp_path / name).read_text())
        assert set(includes) <= {"<math.h>", "<stdint.h>", '"motor.h"'}, includes
    flags = FLOAT_CFLAGS if single else CFLAGS
    subprocess.run([CC, *flags, "-c", "motor.c", "-o", "motor.o"], cwd=tmp_path, check=True)
    undefined = subprocess.run(["nm", "-u", "motor.o"], cwd=tmp_path, capture_output=True,
                               text=True, check=True).stdout.split()
    undefined = {s for s in undefined if s != "U"}
    assert undefined <= LIBM, undefined - LIBM
    syms = subprocess.run(["nm", "--defined-only", "motor.o"], cwd=tmp_path,
                          capture_output=True, text=True, check=True).stdout.splitlines()
    kinds = {ln.split()[-1]: ln.split()[-2] for ln in syms}
    # nothing writable (data, bss, common, small data); the only exported data is the
    # read-only default parameter set (the rest are the compiler's local constants)
    writable = {k: v for k, v in kinds.items() if v in "DdBbCGgSsV"}
    assert not writable, writable
    assert {k for k, v in kinds.items() if v in "RD"} == {"motor_default_params"}
    assert kinds["motor_default_params"] == "R"


@needs_cc
def test_controller_has_no_recursion(tmp_path):
    # the call graph GCC writes (-fcallgraph-info) has no cycle
    scn = scenario("TDE-PESO-ADRC")
    export_c(scn, "TDE-PESO-ADRC", tmp_path)
    proc = subprocess.run([CC, *CFLAGS, "-O0", "-fcallgraph-info", "-c", "ctrl.c",
                           "-o", "ctrl.o"], cwd=tmp_path, capture_output=True, text=True,
                          check=False)
    if proc.returncode != 0:
        pytest.skip(f"compiler has no -fcallgraph-info: {proc.stderr.strip()[:200]}")
    text = (tmp_path / "ctrl.ci").read_text()
    edges = re.findall(r'edge:\s*\{\s*sourcename:\s*"([^"]+)"\s*targetname:\s*"([^"]+)"',
                       text)
    assert edges, "no call edges found"
    graph: dict[str, set[str]] = {}
    for a, b in edges:
        graph.setdefault(a, set()).add(b)

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        for nxt in graph.get(start, ()):
            if nxt == goal or (nxt not in seen and (seen.add(nxt) or reaches(nxt, goal, seen))):
                return True
        return False
    assert not [f for f in graph if reaches(f, f, set())]


@needs_cc
def test_params_struct_has_a_comment_per_field_and_the_tuned_values(tmp_path):
    scn = scenario("TDE-PESO-ADRC")
    export_c(scn, "TDE-PESO-ADRC", tmp_path)
    h = (tmp_path / "ctrl.h").read_text()
    body = h[h.index("typedef struct {"):h.index("} ctrl_params;")]
    fields = re.findall(r"\n\s*ctrl_real (\w+)", body)
    comments = re.findall(r"/\* [^*]*\[[^\]]*\][^*]*\*/", body)
    assert len(fields) == len(comments) >= 15
    c = (tmp_path / "ctrl.c").read_text()
    ctrl = scn.controllers[0]
    assert f".eta = {ctrl.tde.eta!r}," in c
    assert f".c = {ctrl.nlsef.c!r}," in c
    assert f".b0 = {ctrl.eso.b0!r}," in c
    assert "#define CTRL_ND 100u" in h                     # tau_d = 0.1 s at 1 ms


# ---- refusals ------------------------------------------------------------------------------

def test_unsupported_structure_is_refused_by_name(tmp_path):
    scn = scenario("ADRC-DI")
    ctrl = scn.controllers[0].model_copy(update={"structure": "MPC"})
    with pytest.raises(ExportError, match=r"structure = 'MPC' has no C export"):
        export_c(scn, ctrl, tmp_path)
    assert not list(tmp_path.iterdir())


def test_first_order_ladrc_is_refused_by_name(tmp_path):
    # the ADRC template is the second-order loop; eso.order = 1 has no C transcription
    scn = scenario("LADRC")
    ctrl = scn.controllers[0]
    first = ctrl.model_copy(update={"eso": ctrl.eso.model_copy(update={"order": 1})})
    with pytest.raises(ExportError, match=r"eso\.order = 1 is not supported"):
        export_c(scn, first, tmp_path)
    assert not list(tmp_path.iterdir())


def test_pid_export_carries_the_tuned_gains_and_the_model_delay(tmp_path):
    scn = scenario("FSP-PID")
    export_c(scn, "FSP-PID", tmp_path)
    c = (tmp_path / "ctrl.c").read_text()
    assert ".kp = 2.5," in c and ".ki = 0.25," in c and ".filter_tf = 1.0," in c
    assert ".lead_ratio = 0.3," in c                      # lambda / T_f = 0.3 / 1.0
    assert "#define CTRL_NSM 20u" in (tmp_path / "ctrl.h").read_text()   # 2 s at 0.1 s


def test_unknown_option_value_is_refused_by_name(tmp_path):
    scn = scenario("TDE-ADRC")
    ctrl = scn.controllers[0]
    odd = ctrl.model_copy(update={"tde": ctrl.tde.model_copy(update={"kind": "adaptive"})})
    with pytest.raises(ExportError, match=r"tde\.kind = 'adaptive'"):
        export_c(scn, odd, tmp_path)


def test_a_field_the_exporter_does_not_know_is_refused_unless_at_its_default(tmp_path):
    class Extended(Controller):
        order: int = 3

    scn = scenario("ADRC-DI")
    data = scn.controllers[0].model_dump()
    export_c(scn, Extended(**data), tmp_path / "default")       # default: same controller
    with pytest.raises(ExportError, match=r"option order = 4 is not supported"):
        export_c(scn, Extended(**data, order=4), tmp_path / "other")


@pytest.mark.parametrize("prefix", ["1ctrl", "my-ctrl", "int", "", "_x", "a" * 41])
def test_bad_prefix_is_refused(tmp_path, prefix):
    with pytest.raises(ExportError, match="prefix"):
        export_c(scenario("ADRC-DI"), "ADRC-DI", tmp_path, prefix=prefix)


def test_float_export_refuses_a_value_beyond_float_range(tmp_path):
    data = dict(BASE)
    data["controllers"] = [with_paper_gains({"structure": "TDE-ADRC",
                                             "saturation": {"enabled": True, "u_max": 1e39}})]
    scn = tdeadrc.load_scenario(data)
    with pytest.raises(ExportError, match=r"saturation\.u_max = 1e\+39"):
        export_c(scn, "TDE-ADRC", tmp_path, single=True)
    export_c(scn, "TDE-ADRC", tmp_path)                           # fine in double


def test_render_keeps_nested_branches_and_refuses_template_bugs():
    text = "a\n//@if x\nb\n//@if !y\nc @{v}\n//@else\nd\n//@endif\n//@else\ne\n//@endif\nf\n"
    assert render(text, {"x": True, "y": False}, {"v": "1"}) == "a\nb\nc 1\nf\n"
    assert render(text, {"x": True, "y": True}, {"v": "1"}) == "a\nb\nd\nf\n"
    assert render(text, {"x": False, "y": False}, {}) == "a\ne\nf\n"
    with pytest.raises(RuntimeError, match="unknown flag"):
        render("//@if z\n//@endif\n", {}, {})
    with pytest.raises(RuntimeError, match="unclosed"):
        render("//@if x\n", {"x": True}, {})
    with pytest.raises(RuntimeError, match="no value"):
        render("@{w}\n", {}, {})


# ---- command line --------------------------------------------------------------------------

def test_cli_export_writes_the_three_files(tmp_path, capsys):
    rc = cli_main(["export", "paper-4.4", "--controller", "TDE-ADRC", "--out", str(tmp_path),
                   "--prefix", "motor", "--float", "--set",
                   "controllers.TDE-ADRC.tde.eta=0.002"])
    assert rc == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["motor.c", "motor.h",
                                                          "motor_replay.c"]
    text = (tmp_path / "motor.c").read_text()
    assert ".eta = 0.002f," in text
    assert "motor_replay.c" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--controller", "TDE-ADRC", "--prefix", "9lives"], "prefix = '9lives'"),
    (["--controller", "NOPE"], "--controller 'NOPE'"),
    ([], "has 4 controllers"),
    (["--controller", "TDE-ADRC", "--set", "controllers.TDE-ADRC.tde.kind=adaptive"],
     "tde.kind"),
])
def test_cli_export_bad_input_is_one_line_and_status_2(tmp_path, capsys, argv, message):
    rc = cli_main(["export", "paper-4.4", "--out", str(tmp_path), *argv])
    assert rc == 2
    err = capsys.readouterr().err
    assert message in err
    assert err.count("\n") <= 3 and "Traceback" not in err


# ---- the bad-input guard, in Python and in C ----------------------------------------------

def corrupt(r: np.ndarray, y: np.ndarray, big: float = 1e308) -> tuple[np.ndarray, np.ndarray]:
    """A sensor's bad day, at the same fractions of any run: a NaN burst of 20 samples,
    an inf and a -inf spike, a huge finite value, a NaN reference and a sensor stuck at
    one value for an eighth of the run."""
    r, y = r.copy(), y.copy()
    n = y.shape[0]
    at = [int(f * n) for f in (0.12, 0.28, 0.44, 0.52, 0.6, 0.72)]
    y[at[0]:at[0] + 20] = np.nan
    y[at[1]] = np.inf
    y[at[1] + 1] = -np.inf
    y[at[2]] = big
    r[at[3]] = np.nan
    y[at[4]:at[5]] = y[at[4]]
    return r, y


def write_rows(path: Path, t, r, y) -> None:
    with open(path, "w") as f:
        f.write("t,r,y\n")
        for row in zip(t, r, y):
            f.write(",".join(repr(float(v)) for v in row) + "\n")


def python_replay(scn, name, r, y, **guard):
    ctrl = tdeadrc.realtime(scn, name, **guard)
    out = np.array([ctrl.step(a, b) for a, b in zip(r, y)])
    return ctrl, out


GUARD_CASES = ["TDE-PESO-ADRC", "sat-rate-aw", "ladrc-sat-rate-aw", "pid-backcalc-sat",
               "FSP-PID"]


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("case", GUARD_CASES)
def test_guard_hold_in_c_is_bit_identical_to_python_and_skips_bad_samples(built, case,
                                                                          tmp_path):
    b = built(case)
    s = b.res.signals
    r, y = corrupt(s["r"], s["y"])
    trace = tmp_path / "bad.csv"
    write_rows(trace, b.res.t, r, y)
    _, u_c, st_c = replay_all(b.exe(False), trace)
    ctrl = tdeadrc.realtime(b.scn, case)
    u_py, st_py = [], []
    for a, v in zip(r, y):
        u_py.append(ctrl.step(a, v))
        st_py.append(ctrl.status)
    u_py, st_py = np.array(u_py), np.array(st_py)
    assert np.array_equal(u_c, u_py)
    assert np.array_equal(st_c, st_py)
    bad = ~(np.isfinite(r) & np.isfinite(y) & (np.abs(y) <= 1e9))
    assert np.array_equal(st_py != 0, bad)
    assert np.all(st_py[np.isnan(y)] == BAD_Y) and np.all(st_py[np.isnan(r)] == BAD_R)
    assert ctrl.fault_count == bad.sum() == 24
    assert np.all(np.isfinite(u_py))
    sat = b.scn.controller(b.case).saturation
    if sat.enabled:
        assert np.all((u_py >= sat.u_min) & (u_py <= sat.u_max))
    # hold: a rejected sample repeats the value before it
    j = np.flatnonzero(bad)
    assert np.array_equal(u_py[j], u_py[j - 1])
    # a rejected sample is one that never happened: the good samples give what the
    # controller gives on the trace with the bad samples taken out (before the stuck
    # sensor, which is finite and so accepted, they are the simulation's own commands)
    clean = tdeadrc.realtime(b.scn, case).run(r[~bad], y[~bad])
    assert np.array_equal(u_py[~bad], clean)
    first = int(np.flatnonzero(bad)[0])
    assert np.array_equal(u_py[:first], s["u_sat"][:first])


@needs_cc
def test_guard_safe_policy_and_a_lost_state_agree_between_c_and_python(tmp_path):
    # safe: the fallback is u_safe; and with the limit raised to 1.7e308, such a sample
    # passes the guard and overflows the observers: STATE_LOST latches until reset
    (tmp_path / "b").mkdir()
    b = Built("sat-rate-aw", tmp_path / "b")
    s = b.res.signals
    for name, guard, big in (("safe", {"on_bad_input": "safe", "u_safe": 0.25}, 1e308),
                             ("lost", {"input_limit": 1.7e308}, 1.7e308)):
        out = tmp_path / name
        export_c(b.scn, "sat-rate-aw", out, **guard)
        exe = compile_export(out)
        r, y = corrupt(s["r"], s["y"], big=big)
        trace = out / "bad.csv"
        write_rows(trace, b.res.t, r, y)
        _, u_c, st_c = replay_all(exe, trace)
        ctrl = tdeadrc.realtime(b.scn, "sat-rate-aw", **guard)
        u_py, st_py = [], []
        for a, v in zip(r, y):
            u_py.append(ctrl.step(a, v))
            st_py.append(ctrl.status)
        assert np.array_equal(u_c, np.array(u_py)) and np.array_equal(st_c, np.array(st_py))
        assert np.all(np.isfinite(u_c))
        if name == "safe":
            assert np.all(u_c[np.isnan(y)] == 0.25)
        else:
            j = int(np.flatnonzero(y == big)[0])
            assert np.all(st_c[j:] & STATE_LOST) and not (st_c[:j] & STATE_LOST).any()
            assert np.all(u_c[j:] == u_c[j - 1])            # held from then on
            ctrl.reset()
            assert ctrl.step(1.0, 0.0) == s["u_sat"][0] and ctrl.status == 0


def test_guard_settings_are_checked_before_export(tmp_path):
    scn = scenario("sat-rate-aw")
    for kw, msg in (({"on_bad_input": "ignore"}, "on_bad_input = 'ignore'"),
                    ({"u_safe": 5.0}, r"u_safe = 5.0: outside the actuator limits"),
                    ({"u_safe": float("nan")}, "u_safe = nan"),
                    ({"input_limit": 0.0}, "input_limit = 0.0")):
        with pytest.raises(tdeadrc.InputError, match=msg):
            export_c(scn, "sat-rate-aw", tmp_path, **kw)
    assert not list(tmp_path.iterdir())


#: Single precision over the paper's full 40 s Section 4.4 run (40,001 samples): the drift
#: measured when this was written, per controller, as documented in the generated header
#: and the deployment guide.  The test allows 1.5x the measured figure (other libms round
#: differently) and checks that the drift does grow with the run's length.
FLOAT_DRIFT_FULL_RUN = {"ADRC-DI": 6.4e-4, "TDE-ADRC": 6.8e-4, "PESO-ADRC": 3.3e-3,
                        "TDE-PESO-ADRC": 1.43e-3}


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("name", list(FLOAT_DRIFT_FULL_RUN))
def test_float_export_drift_over_the_full_section_4_4_run(name, tmp_path):
    scn = tdeadrc.load_scenario("paper-4.4")
    res = tdeadrc.simulate(scn, name)
    assert res.t.shape[0] == 40001
    trace = tmp_path / "trace.csv"
    write_trace(trace, res)
    export_c(scn, name, tmp_path, single=True)
    u, _ = replay(compile_export(tmp_path, single=True), trace)
    s = res.signals["u"]
    err = np.abs(u - s) / np.max(np.abs(s))
    full, first = err.max(), err[:3000].max()
    assert full <= 1.5 * FLOAT_DRIFT_FULL_RUN[name], f"{name}: {full:.3g}"
    assert first <= 1e-4, f"{name}: {first:.3g} after 3,000 samples"
    assert full > 5 * first          # it accumulates: the figure is the full run's


@needs_cc
@pytest.mark.parametrize("name", ["a /* b", "x */ y", "tri??/graph", "back\\slash", "/*/"])
def test_names_that_would_break_a_comment_still_compile_pedantic(name, tmp_path):
    # was: "/*" copied into a comment, and -Werror (-Wcomment) failed on all three files
    # scenario names may hold any text (controller names may not hold / or \\)
    data = dict(BASE, name=name)
    data["controllers"] = [with_paper_gains({"structure": "TDE-ADRC", "name": "c*"})]
    export_c(tdeadrc.load_scenario(data), "c*", tmp_path)
    for src in ("ctrl.c", "ctrl_replay.c"):
        proc = subprocess.run([CC, *CFLAGS, "-pedantic", "-fsyntax-only", src], cwd=tmp_path,
                              capture_output=True, text=True, check=False)
        assert proc.returncode == 0, proc.stderr
    assert "/*" not in (tmp_path / "ctrl.h").read_text().split("*/", 1)[0][2:]


@pytest.mark.slow
@needs_cc
def test_replay_line_and_column_limits_are_exact(built, tmp_path):
    exe = built("ADRC-DI").exe(False)

    def run(data: bytes):
        path = tmp_path / "t.csv"
        path.write_bytes(data)
        return subprocess.run([str(exe), str(path)], capture_output=True, check=False)

    pad = b" " * (65535 - len(b"0,1,0"))
    assert run(b"0,1,0" + pad + b"\n").returncode == 0                 # 65,535: accepted
    p = run(b"0,1,0" + pad + b" \n")
    assert p.returncode == 2 and b"line 1: longer than 65535 characters" in p.stderr
    p = run(b"0,1,0\n0.001,1\x00,0\n")
    assert p.returncode == 2 and b"line 2: NUL byte at column 8" in p.stderr
    p = run(b",".join([b"c"] * 65) + b"\n")
    assert p.returncode == 2 and b"line 1: more than 64 columns" in p.stderr
    p = run(b",".join([b"0"] * 65) + b"\n")
    assert p.returncode == 2 and b"line 1: more than 64 columns" in p.stderr
