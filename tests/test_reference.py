"""Reference profiles, profile derivatives (feedforward), steady-state error and the
noise-free output: against closed forms written here, numpy, and invariants of the loop."""

from __future__ import annotations

import math

import re

import numpy as np
import pytest

import tdeadrc
from conftest import csv_table_scenario
from tdeadrc.blocks.reference import motion_profile, ramp_profile, sine_profile
from tdeadrc.scenario.config import ConfigError
from tdeadrc.sim.build import compile_run, time_grid
from tdeadrc.sim.metrics import steady_state_error

DT = 1e-4


def _grid(t_final: float, dt: float = DT) -> np.ndarray:
    return np.arange(int(round(t_final / dt)) + 1) * dt


# ---- profiles against closed forms -------------------------------------------------------

def test_trapezoid_long_move_closed_form():
    # D = 2, v = 1, a = 4: accelerate 0.25 s, cruise D/v - v/a = 1.75 s, decelerate 0.25 s
    t = _grid(3.0)
    r, dr, ddr = motion_profile(t, 2.0, 1.0, 4.0, t_start=0.5)
    assert np.max(np.abs(dr)) == pytest.approx(1.0, abs=1e-12)
    assert np.max(np.abs(ddr)) == 4.0
    # area under the velocity = distance moved
    assert np.trapezoid(dr, t) == pytest.approx(2.0, abs=1e-3)
    # r at a few instants, written out: 0.5 a tau^2 while accelerating, then linear
    for tq, want in ((0.5 + 0.1, 0.5 * 4 * 0.1 ** 2), (0.5 + 1.0, 0.125 + 0.75),
                     (0.5 + 2.25 - 0.1, 2.0 - 0.5 * 4 * 0.1 ** 2)):
        k = int(round(tq / DT))
        assert r[k] == pytest.approx(want, abs=1e-9)
    assert np.all(r[t >= 0.5 + 2.25] == 2.0) and np.all(r[t < 0.5] == 0.0)


def test_trapezoid_short_move_is_a_triangle():
    # D = 0.5 < v^2/a = 1: peak velocity sqrt(D a) = sqrt(2), duration 2 sqrt(D/a)
    t = _grid(2.0)
    r, dr, _ = motion_profile(t, -0.5, 2.0, 4.0)
    assert np.min(dr) == pytest.approx(-math.sqrt(2.0), abs=4 * DT * 4)
    moving = t[np.abs(dr) > 0]
    assert moving[-1] == pytest.approx(2.0 * math.sqrt(0.5 / 4.0), abs=2 * DT)
    assert r[-1] == -0.5


def test_s_curve_continuity_and_limits():
    D, v, a, j = 3.0, 2.0, 5.0, 50.0
    t = _grid(3.0)
    r, dr, ddr = motion_profile(t, D, v, a, t_start=0.2, j_max=j)
    # velocity and acceleration continuous: steps no larger than the limits allow
    assert np.max(np.abs(np.diff(dr))) <= a * DT * (1 + 1e-9)
    assert np.max(np.abs(np.diff(ddr))) <= j * DT * (1 + 1e-6)
    assert np.max(dr) == pytest.approx(v, rel=1e-9) and np.max(ddr) == pytest.approx(a)
    # duration when every limit is reached: D/v + v/a + a/j
    moving = t[np.abs(dr) > 1e-12]
    assert moving[-1] - 0.2 == pytest.approx(D / v + v / a + a / j, abs=2 * DT)
    # r is the integral of dr, dr of ddr
    assert np.trapezoid(dr, t) == pytest.approx(D, abs=1e-6)
    assert np.allclose(np.cumsum(ddr) * DT, dr, atol=a * DT * 2)
    assert r[-1] == D


def test_s_curve_short_move_reduces_its_peaks():
    # so short that neither a_max nor v_max is reached: D = 2 v_p^{3/2}/sqrt(j)
    D, j = 0.01, 1000.0
    t = _grid(1.0)
    r, dr, ddr = motion_profile(t, D, 10.0, 100.0, j_max=j)
    vp = (0.5 * D * math.sqrt(j)) ** (2.0 / 3.0)
    assert np.max(dr) == pytest.approx(vp, rel=1e-3)
    assert np.max(ddr) == pytest.approx(math.sqrt(vp * j), rel=1e-3)
    assert r[-1] == D and np.trapezoid(dr, t) == pytest.approx(D, rel=1e-4)


def test_ramp_slope_and_hold():
    t = _grid(2.0, 0.01)
    r, dr, _ = ramp_profile(t, -0.7, 0.5, 1.5)
    inside = (t > 0.5 + 1e-9) & (t < 1.5 - 1e-9)
    assert np.allclose(np.diff(r)[inside[1:] & inside[:-1]] / 0.01, -0.7)
    assert np.all(dr[inside] == -0.7)
    assert np.allclose(r[t >= 1.5], -0.7) and np.all(r[t <= 0.5] == 0.0)


def test_sine_derivatives_closed_form():
    t = _grid(1.0)
    A, f, off, ph = 0.3, 2.0, 0.1, 0.4
    r, dr, ddr = sine_profile(t, A, f, off, ph, 0.0)
    w = 2 * math.pi * f
    assert np.allclose(r, off + A * np.sin(w * t + ph))
    assert np.allclose(dr, A * w * np.cos(w * t + ph))
    assert np.allclose(ddr, -A * w * w * np.sin(w * t + ph))


def _ladrc(**ref) -> dict:
    return {"name": "ref-test", "simulation": {"dt": 0.001, "t_final": 4.0},
            "reference": ref, "plant": {"num": [1.0], "den": [1.0, 1.0, 0.0]},
            "controllers": [{"name": "LADRC", "structure": "LADRC",
                             "nlsef": {"omega_c": 4.0}, "eso": {"b0": 1.0}}]}


def test_table_from_csv_relative_to_the_scenario_file(tmp_path):
    scn = tdeadrc.load_scenario(csv_table_scenario(tmp_path))
    t = time_grid(scn)
    run = compile_run(scn, scn.controllers[0])
    assert np.array_equal(run.ref, np.interp(t, [0.0, 1.0, 2.5], [0.0, 2.0, -1.0]))
    # the same rows inline give the same samples; the slope is each segment's
    inline = tdeadrc.load_scenario(_ladrc(kind="table", table=[[0.0, 0.0], [1.0, 2.0],
                                                               [2.5, -1.0]]))
    r, dr, _ = inline.reference.samples(np.array([0.5, 2.0, 3.0]))
    assert np.allclose(r, [1.0, 0.0, -1.0]) and np.allclose(dr, [2.0, -2.0, 0.0])


def test_steps_levels():
    scn = tdeadrc.load_scenario(_ladrc(kind="steps", levels=[[0.5, 1.0], [2.0, -0.5]]))
    r, dr, _ = scn.reference.samples(np.array([0.0, 0.49, 0.5, 1.9, 2.0, 3.9]))
    assert list(r) == [0.0, 0.0, 1.0, 1.0, -0.5, -0.5] and not dr.any()


def test_step_reference_samples_unchanged():
    scn = tdeadrc.load_scenario("paper-4.1")
    t = time_grid(scn)
    ref = compile_run(scn, scn.controllers[0]).ref
    want = np.where(t >= scn.reference.t_start, scn.reference.amplitude, 0.0)
    assert ref.shape == t.shape and np.array_equal(ref, want)


# ---- derivatives from the profile -------------------------------------------------------

@pytest.mark.slow
def test_feedforward_improves_ramp_tracking():
    base = _ladrc(kind="ramp", slope=0.5, t_start=0.5, t_end=2.5)
    td = tdeadrc.simulate(tdeadrc.load_scenario(base))
    base["reference"]["derivatives"] = "profile"
    ff = tdeadrc.simulate(tdeadrc.load_scenario(base))
    assert td.converged and ff.converged
    assert ff.metrics["itae"] < 0.5 * td.metrics["itae"]
    # with the profile, v2 = dr/dt is what the controller is fed: during the ramp the
    # error settles to (nearly) zero instead of the constant lag of the TD path
    k = int(2.4 / 0.001)
    assert abs(ff.signals["e"][k]) < 0.1 * abs(td.signals["e"][k])


def test_profile_derivatives_realtime_and_batch_agree_with_single_runs():
    scn = tdeadrc.load_scenario("motor-position")
    assert scn.reference.derivatives == "profile"
    res = tdeadrc.simulate(scn, "LADRC")
    t = time_grid(scn)
    r, dr, ddr = scn.reference.samples(t)
    rt = tdeadrc.realtime(scn, "LADRC")
    u = rt.run(r, res.y, dr, ddr)
    assert np.array_equal(u, res.signals["u_sat"])
    from tdeadrc.sim.batch import simulate_batch

    b = simulate_batch(scn, {"controllers.LADRC.nlsef.omega_c": [25.0, 20.0]},
                       controller="LADRC", keep="y")
    assert np.array_equal(b.y[0], res.y)
    assert b.metrics_dict(0) == res.metrics


# ---- metrics -----------------------------------------------------------------------------

def test_steady_state_error_hand_computed():
    y = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    ref = np.full(5, 2.0)
    # samples at t = 1.0, 1.5, 2.0 (dt = 0.5): |2-2|, |2-3|, |2-4| -> mean 1
    assert steady_state_error(y, ref, 0.5, 1.0, 2.0) == 1.0
    assert math.isnan(steady_state_error(y, ref, 0.5, 0.6, 0.9))
    res = tdeadrc.simulate(tdeadrc.load_scenario("dc-motor"), "LADRC")
    tail = res.t >= 0.9 * 3.0 - 1e-9
    assert res.metrics["sse"] == pytest.approx(np.mean(np.abs(res.signals["r"] - res.y)[tail]),
                                               rel=1e-12)


def test_step_metrics_not_applicable_to_a_sine():
    res = tdeadrc.simulate(tdeadrc.load_scenario(_ladrc(kind="sine", amplitude=0.5,
                                                        frequency=0.5)))
    m = res.metrics
    assert m["rise_time"] is None and m["settling_time"] is None and m["overshoot"] is None
    assert m["itae"] > 0 and m["sse"] > 0


def test_move_metrics_measured_around_the_target():
    res = tdeadrc.simulate(tdeadrc.load_scenario("motor-position"), "LADRC")
    y, target = res.y, 6.2832
    assert res.metrics["overshoot"] == pytest.approx((y.max() - target) / target * 100, rel=1e-12)
    out = np.flatnonzero(np.abs(y - target) > 0.02 * target)
    assert res.metrics["settling_time"] == pytest.approx(res.t[out[-1]], abs=0.001)


def _noisy(**kw) -> dict:
    d = _ladrc(kind="step", amplitude=1.0)
    d["disturbance"] = {"output": [{"kind": "noise", "std": 0.01, "seed": 3, **kw}]}
    return d


def test_noise_free_output_is_y_minus_the_noise():
    res = tdeadrc.simulate(tdeadrc.load_scenario(_noisy()))
    n = np.random.default_rng(3).normal(0.0, 0.01, size=res.t.shape)
    assert np.allclose(res.signals["y_true"], res.y - n, atol=1e-15, rtol=0)
    assert res.metrics_noise_free["itae"] != res.metrics["itae"]
    assert "peak_u" not in res.metrics_noise_free
    assert tdeadrc.simulate(tdeadrc.load_scenario(_ladrc())).metrics_noise_free is None


def test_noise_free_metrics_equal_a_noiseless_run_before_the_noise_starts():
    # causality: noise that starts at 3 s cannot change anything before 3 s, so every index
    # over [0, 2.5] s of the noise-free output equals the noiseless run's
    d = _noisy(t_start=3.0)
    d["metrics"] = {"horizon": 2.5, "steady_state": [2.0, 2.5]}
    noisy = tdeadrc.simulate(tdeadrc.load_scenario(d))
    del d["disturbance"]
    clean = tdeadrc.simulate(tdeadrc.load_scenario(d))
    for k in ("itae", "iae", "ise", "sse", "rise_time"):
        assert noisy.metrics_noise_free[k] == clean.metrics[k]
    assert not np.array_equal(noisy.y, clean.y)


def test_noise_contribution_independent_of_the_reference():
    # a linear loop (LTI plant, linear LADRC, no limits) superposes: what the noise adds to
    # the true output does not depend on the reference
    def diff(amp):
        d = _noisy()
        d["reference"] = {"amplitude": amp}
        a = tdeadrc.simulate(tdeadrc.load_scenario(d))
        del d["disturbance"]
        b = tdeadrc.simulate(tdeadrc.load_scenario(d))
        return a.signals["y_true"] - b.y

    assert np.allclose(diff(1.0), diff(3.0), atol=1e-9)


# ---- bad input ---------------------------------------------------------------------------

@pytest.mark.parametrize("ref, words", [
    ({"kind": "steps", "levels": [[1.0, 1.0], [0.5, 2.0]]}, ["levels", "increase"]),
    ({"kind": "trapezoid", "target": 1.0, "v_max": 0.0, "a_max": 1.0}, ["v_max", "0"]),
    ({"kind": "trapezoid", "target": 1.0, "v_max": 1.0}, ["a_max"]),
    ({"kind": "table", "file": "/nonexistent/profile.csv"}, ["file", "cannot be read"]),
    ({"kind": "steps", "levels": [[1.0, 1.0], [9.0, 2.0]]}, ["levels[1]", "t_final"]),
    ({"kind": "s-curve", "target": 100.0, "v_max": 1.0, "a_max": 1.0, "j_max": 1.0},
     ["move ends", "t_final"]),
    ({"kind": "ramp", "slope": 1.0, "target": -1.0}, ["target", "never reaches"]),
    ({"kind": "sine", "frequency": 1.0, "slope": 2.0}, ["slope", "not used"]),
    ({"kind": "step", "derivatives": "tdx"}, ["derivatives"]),
])
def test_bad_reference_one_line_errors(ref, words):
    with pytest.raises(ConfigError) as e:
        tdeadrc.load_scenario(_ladrc(**ref))
    lines = str(e.value).splitlines()
    assert len(lines) == 2, lines      # the header and one line for the one problem
    for w in words:
        assert w in lines[1]


def test_bad_csv_content(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("t,r\n0,0\n1,abc\n")
    with pytest.raises(ConfigError, match=r"line 3, column 2: not a number") as e:
        tdeadrc.load_scenario(_ladrc(kind="table", file=str(p)))
    assert "abc" not in str(e.value)          # the content is not echoed


def _table(tmp_path, data: bytes):
    p = tmp_path / "t.csv"
    p.write_bytes(data)
    return tdeadrc.load_scenario(_ladrc(kind="table", file=str(p))).reference.rows


def test_csv_byte_order_mark_and_the_header_rule(tmp_path):
    # a BOM before a header-less table: the first row is data, not a header
    assert _table(tmp_path, "\ufeff0,0\n1,2\n".encode()) == [(0.0, 0.0), (1.0, 2.0)]
    assert _table(tmp_path, "\ufefft,r\n0,0\n1,2\n".encode()) == [(0.0, 0.0), (1.0, 2.0)]
    # a typo in the first row of a header-less table is an error, not a dropped row
    with pytest.raises(ConfigError, match=r"line 1, column 2: not a number"):
        _table(tmp_path, b"0,0x\n1,2\n")
    with pytest.raises(ConfigError, match=r"line 2: 3 columns"):
        _table(tmp_path, b"t,r\n0,0,5\n")


def test_csv_size_limits_are_checked_before_reading(tmp_path):
    from tdeadrc.scenario.config import CSV_MAX_BYTES, CSV_MAX_LINE

    with pytest.raises(ConfigError, match="not a regular file"):
        tdeadrc.load_scenario(_ladrc(kind="table", file="/dev/zero"))
    with pytest.raises(ConfigError, match=rf"line 1: longer than {CSV_MAX_LINE}"):
        _table(tmp_path, b"1" * (CSV_MAX_LINE + 1))
    assert _table(tmp_path, b"0,1." + b"0" * (CSV_MAX_LINE - 4) + b"\n") == [(0.0, 1.0)]
    big = tmp_path / "big.csv"
    with open(big, "wb") as f:
        f.truncate(CSV_MAX_BYTES + 1)                       # sparse: no disk used
    with pytest.raises(ConfigError, match=rf"{CSV_MAX_BYTES + 1} bytes, more than"):
        tdeadrc.load_scenario(_ladrc(kind="table", file=str(big)))
    with pytest.raises(ConfigError, match=r"line 2: a NUL byte"):
        _table(tmp_path, b"0,0\n1,\x002\n")
    with pytest.raises(ConfigError, match=r"line 2: not UTF-8"):
        _table(tmp_path, b"0,0\n1,\xff\n")


def test_csv_error_names_the_file_and_line_not_its_content(tmp_path):
    # a table path outside the scenario's folder: whatever it holds stays private
    p = tmp_path / "elsewhere.csv"
    p.write_text("zzsecret:x:0:0:zzsecret:/home:/bin/sh\nqqhidden:x:1:1:qqhidden\n")
    with pytest.raises(ConfigError) as e:
        tdeadrc.load_scenario(_ladrc(kind="table", file=str(p)))
    msg = str(e.value)
    assert "elsewhere.csv" in msg and "line 2, column 1: not a number" in msg
    assert "zzsecret" not in msg and "qqhidden" not in msg


def test_exports_refuse_profile_derivatives(tmp_path):
    from tdeadrc.deploy.export import to_statespace
    from tdeadrc.deploy.export_c import ExportError, export_c

    d = _ladrc(kind="ramp", slope=0.5, t_end=2.0, derivatives="profile")
    scn = tdeadrc.load_scenario(d)
    with pytest.raises(ConfigError, match="reference.derivatives = 'profile'"):
        to_statespace(scn, "LADRC")
    with pytest.raises(ExportError, match="reference.derivatives = 'profile'"):
        export_c(scn, "LADRC", tmp_path)
    d["reference"]["derivatives"] = "td"
    to_statespace(tdeadrc.load_scenario(d), "LADRC")    # the same loop without: accepted


@pytest.mark.parametrize("ss, words", [([2.0, 1.0], "t0 must be < t1"),
                                       ([1.0, 9.0], r"steady_state\[1\] = 9.0: is after the end of the run")])
def test_bad_steady_state_window(ss, words):
    d = _ladrc()
    d["metrics"] = {"steady_state": ss}
    with pytest.raises(ConfigError, match=words):
        tdeadrc.load_scenario(d)


def test_status_judges_the_tracking_error_of_a_moving_reference():
    # a stable loop following a sine (with feedforward): y keeps swinging by the sine's
    # amplitude, its error settles; an unstable one (observer too slow for the gain) is
    # still caught
    d = _ladrc(kind="sine", amplitude=0.5, frequency=0.2, derivatives="profile")
    d["simulation"]["t_final"] = 40.0
    d["controllers"][0]["nlsef"]["omega_c"] = 10.0
    res = tdeadrc.simulate(tdeadrc.load_scenario(d))
    tail = res.t >= 20.0
    assert np.ptp(res.y[tail]) > 0.9          # y swings ...
    assert np.ptp(res.signals["e"][tail]) < 0.02 * 0.5   # ... its error does not
    assert res.status == "converged"
    from tdeadrc.analysis.stability import convergence
    from tdeadrc.sim.batch import simulate_batch

    assert convergence(res).status == "converged"
    b = simulate_batch(tdeadrc.load_scenario(d), {"controllers.LADRC.nlsef.omega_c": [10.0]})
    assert b.status_names() == ["converged"]
    d["controllers"][0]["eso"]["omega_o"] = 2.0
    d["controllers"][0]["nlsef"]["omega_c"] = 20.0
    bad = tdeadrc.simulate(tdeadrc.load_scenario(d))
    assert bad.status != "converged"


def test_paper_law_feedforward_in_the_laws_scale():
    # with g0·b0DC = 1/b0 the paper's law u_A = u0 − g0 b0DC z3 is the textbook law
    # (u0' − z3)/b0 with u0 = u0'/b0 (derived gains are scaled so); the acceleration
    # feedforward must be scaled the same way for the two to give the same command
    d = _ladrc(kind="trapezoid", target=1.0, v_max=1.0, a_max=4.0, t_start=0.2,
               derivatives="profile")
    d["controllers"][0]["eso"]["b0"] = 2.0
    d["plant"]["num"] = [2.0]
    text = tdeadrc.simulate(tdeadrc.load_scenario(d))
    d["controllers"][0]["law"] = {"kind": "paper", "g0": 0.5, "b0dc": 1.0}
    paper = tdeadrc.simulate(tdeadrc.load_scenario(d))
    assert np.allclose(paper.signals["u"], text.signals["u"], rtol=0, atol=1e-9)
    assert paper.metrics["itae"] == pytest.approx(text.metrics["itae"], rel=1e-9)


@pytest.mark.parametrize("sets,field", [
    (["reference.j_max=1e-300"], "j_max = 1e-300"),
    (["reference.j_max=1e-200"], "j_max = 1e-200"),
])
def test_move_limits_whose_timing_overflows_are_one_line_errors(sets, field, capsys):
    # was: "internal error: OverflowError: (34, 'Numerical result out of range')", exit 1
    from tdeadrc.cli.main import main

    argv = ["run", "motor-position", "--controller", "LADRC"]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "internal error" not in err
    assert re.search(rf"reference: {field}: the move's segment times overflow", err), err
