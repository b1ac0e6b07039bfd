"""Simulation check of the delay margin, linear-zone report, paper-style mode, CLI, report."""

import json
import math

import pytest

import tdeadrc
from tdeadrc import cli
from tdeadrc.analysis.freqresp import LinearLoop, hysteresis_small_signal_gain
from tdeadrc.analysis.stability import (
    convergence,
    linear_zone_report,
    simulated_delay_margin,
    with_extra_delay,
)
from tdeadrc.paper.tables import PAPER_MARGINS


@pytest.mark.parametrize("ctrl", ["ADRC-DI", "TDE-ADRC"])
def test_simulated_loss_of_stability_matches_delay_margin(paper_scenario, ctrl):
    scn = paper_scenario("paper-4.1")
    pred = LinearLoop(scn, ctrl).margins().delay_margin_s
    sw = simulated_delay_margin(scn, ctrl, predicted_s=pred)
    assert sw.nominal.converging
    assert sw.simulated_s is not None and sw.last_converging_s is not None
    assert sw.simulated_s - sw.last_converging_s == pytest.approx(0.001)
    # the linear model is exact in the linear zones, which the threshold runs never leave
    assert sw.zones.inside_at_end
    assert abs(sw.simulated_s - pred) <= 0.02 * pred + sw.resolution_s
    assert sw.agrees(0.02)


def test_convergence_verdicts(paper_scenario):
    scn = paper_scenario("paper-4.1")
    ok = convergence(tdeadrc.simulate(with_extra_delay(scn, 0.0, 30.0), "TDE-ADRC"))
    bad = convergence(tdeadrc.simulate(with_extra_delay(scn, 0.09, 30.0), "TDE-ADRC"))
    assert ok.converging and not bad.converging
    assert bad.growth_rate is None or bad.growth_rate > -1e-3


def test_with_extra_delay_rounds_to_samples(paper_scenario):
    s = with_extra_delay(paper_scenario("paper-4.1"), 0.0123, 5.0)
    assert s.plant.output_delay == pytest.approx(0.1123)
    assert s.simulation.delay_rounding == "round" and s.simulation.t_final == 5.0


def test_linear_zone_report(paper_results, paper_scenario):
    res = paper_results("paper-4.1")["ADRC-DI"]
    z = linear_zone_report(res)
    names = [x.name for x in z.zones]
    assert names == ["fal (ESO)", "fhan (NLSEF)", "fhan (TD)"]
    assert z.inside_at_end
    # the nominal 4.1 run never leaves any linear zone: the linear analysis is exact for it
    assert all(x.last_exit_s is None and x.max_excursion <= 1.0 for x in z.zones)
    # beyond the delay margin the oscillation grows out of fal's zone (|z1 − ŷ| > δ)
    far = tdeadrc.simulate(with_extra_delay(paper_scenario("paper-4.1"), 0.2, 30.0),
                           "TDE-PESO-ADRC")
    fz = linear_zone_report(far)
    assert not fz.inside_at_end and fz.zones[0].max_excursion > 1.0
    hz = linear_zone_report(paper_results("paper-4.2")["ADRC-DI"])
    assert not hz.inside_at_end and hz.nonlinear_blocks == ["hysteresis (series)"]
    assert hysteresis_small_signal_gain(paper_scenario("paper-4.2")) == 0.35


def test_paper_style_is_far_from_loop_margins(paper_scenario):
    scn = paper_scenario("paper-4.1")
    for name, paper in PAPER_MARGINS.items():
        ll = LinearLoop(scn, name)
        true, ps = ll.margins(), ll.paper_style_margins()
        # the paper's delay margin is an order of magnitude above the loop's ...
        assert paper["delay_margin_s"] > 10 * true.delay_margin_s
        # ... and within 35 % of what the closed-loop reading gives
        assert abs(ps.delay_margin_s / paper["delay_margin_s"] - 1.0) < 0.35
        assert ps.phase_margin_deg > 120.0 > true.phase_margin_deg


REQUIRED = ("gain_margin_db", "phase_crossover_rad_s", "phase_margin_deg",
            "gain_crossover_rad_s", "delay_margin_s", "nyquist_encirclements",
            "closed_loop_stable")


def _no_nan(s):
    def bad(x):
        raise ValueError(f"non-standard JSON constant {x}")
    return json.loads(s, parse_constant=bad)


def test_cli_json_schema(capsys):
    assert cli.main(["margins", "paper-4.1", "--json"]) == 0
    data = _no_nan(capsys.readouterr().out)
    assert data["scenario"] == "paper-4.1"
    assert [c["controller"] for c in data["controllers"]] == [
        "ADRC-DI", "TDE-ADRC", "PESO-ADRC", "TDE-PESO-ADRC"]
    for c in data["controllers"]:
        for k in REQUIRED:
            assert k in c
        assert isinstance(c["nyquist_encirclements"], int)
        assert c["closed_loop_stable"] is True
        # the delay margin is the smallest over all crossovers, so at most that of this one
        assert 0 < c["delay_margin_s"] <= math.radians(c["phase_margin_deg"] % 360) / \
            c["gain_crossover_rad_s"] + 1e-12


def test_cli_single_controller_with_override(capsys):
    assert cli.main(["margins", "paper-4.1", "--controller", "TDE-ADRC", "--json",
                     "--set", "plant.output_delay=0.15"]) == 0
    c = _no_nan(capsys.readouterr().out)["controllers"][0]
    # TDE (L = one sample, measured ÿ by a second difference): the sampled-data model
    assert c["mode"] == "discrete" and "time-delay estimation" in c["model_reason"]
    base = LinearLoop(tdeadrc.load_scenario("paper-4.1"), "TDE-ADRC", "discrete").margins()
    assert c["delay_margin_s"] == pytest.approx(base.delay_margin_s - 0.05, abs=1e-9)


@pytest.mark.parametrize("argv,needle", [
    (["margins", "paper-4.1", "--controller", "NOPE"], "--controller 'NOPE'"),
    (["margins", "paper-4.1", "--controller", "TDE-ADRC", "--set",
      "controllers.TDE-ADRC.eso.b0=300"], "never crosses 0 dB"),
    (["margins", "no-such-file.toml"], "no-such-file.toml"),
    (["margins", "paper-4.1", "--actuator-gain", "zero"], "--actuator-gain"),
    (["margins", "paper-4.1", "--set", "controllers.TDE-ADRC.tde.kind=\"classical\""],
     "tde.kind"),
])
def test_cli_bad_input(capsys, argv, needle):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    # warnings about the scenario come first, one line each (b0 = 300 breaks the paper law)
    lines = [ln for ln in err.splitlines() if not ln.startswith("warning: ")]
    assert needle in err and len(lines) == 1 and "Traceback" not in err


# slow: Section 4.7's part of the report end to end (analyses, sweeps, figures)
@pytest.mark.slow
def test_report_part(tmp_path):
    from tdeadrc.paper.section47 import report_part

    msgs = []
    part = report_part(tmp_path, msgs.append)
    assert len(part.files) == 4 and all(p.exists() and p.stat().st_size > 10_000
                                        for p in part.files)
    assert "Section 4.7" in part.title and "paper-style" in part.markdown
    recs = [r for r in part.records if r["metric"] == "delay_margin_s"
            and r["controller"] == "TDE-ADRC" and r["experiment"] == "4.7/4.1"]
    assert recs and recs[0]["paper"] == 1.6 and recs[0]["closed_loop_stable"] is True
    sim = [r for r in part.records if r["metric"] == "simulated_extra_delay_at_loss_s"]
    assert sim and all(r["status"] == "converged" and r["converged"] is True for r in sim)
    assert recs[0]["value"] < 0.1
    json.dumps(part.records, allow_nan=False)
    assert msgs


def test_cli_paper_style_is_opt_in(capsys):
    argv = ["margins", "paper-4.1", "--controller", "TDE-ADRC"]
    assert cli.main(argv) == 0
    assert "paper-style" not in capsys.readouterr().out
    assert cli.main(argv + ["--paper-style"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "paper-style" in x)
    assert cli.main(argv + ["--json"]) == 0
    ps = json.loads(capsys.readouterr().out)["controllers"][0]["paper_style"]
    # the printed numbers are the JSON's, to the 4 digits shown
    assert f"Gm {ps['gain_margin_db']:.4g} dB" in line
    assert f"DM {ps['delay_margin_s']:.4g} s" in line


def test_cli_margins_out_writes_a_figure_per_controller(tmp_path, capsys):
    out = tmp_path / "figs"
    assert cli.main(["margins", "paper-4.1", "--out", str(out), "--json"]) == 0
    cap = capsys.readouterr()
    names = [c["controller"] for c in json.loads(cap.out)["controllers"]]
    listed = [ln[len("wrote "):] for ln in cap.err.splitlines() if ln.startswith("wrote ")]
    assert sorted(p.name for p in out.iterdir()) == sorted(f"stability_{n}.png" for n in names)
    assert {str(p) for p in out.iterdir()} == set(listed)
    for p in out.iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_margins_out_refused_before_computing(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("")
    assert cli.main(["margins", "paper-4.1", "--out", str(afile)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--out" in err and len(err.splitlines()) == 1


def _png_pixels(path):
    from PIL import Image
    import numpy as np

    return np.asarray(Image.open(path).convert("RGBA"))


@pytest.mark.parametrize("ctrl", ["TDE-ADRC", "PESO-ADRC"])
def test_stability_figure_minor_ticks_are_matplotlibs(paper_scenario, ctrl, tmp_path,
                                                      monkeypatch):
    """The figure with its minor ticks drawn flat is, pixel for pixel, the one matplotlib
    draws with a tick artist per minor tick."""
    import numpy as np

    import tdeadrc.output.plotting as plotting
    from tdeadrc.analysis.plots import stability_figure
    from tdeadrc.analysis.stability import analyse

    scn = paper_scenario("paper-4.1")
    c = next(k for k in scn.controllers if k.name == ctrl)
    a = analyse(scn, c, mode="continuous", confirm=False, paper=PAPER_MARGINS.get(c.structure))
    draw = stability_figure.uncached
    flattened = []
    real = plotting.flat_minor_ticks

    def spy(ax, which="both"):
        real(ax, which)
        flattened.append(type(ax.xaxis.get_minor_locator()).__name__)

    monkeypatch.setattr(plotting, "flat_minor_ticks", spy)
    flat = _png_pixels(draw(LinearLoop(scn, c), a.margins, tmp_path / "flat.png", ctrl,
                            a.paper))
    # both Bode plots had their minor ticks flattened
    assert flattened == ["NullLocator", "NullLocator"]
    monkeypatch.setattr(plotting, "flat_minor_ticks", lambda ax, which="both": None)
    own = _png_pixels(draw(LinearLoop(scn, c), a.margins, tmp_path / "own.png", ctrl,
                           a.paper))
    assert own.shape == flat.shape == (624, 1320, 4)
    assert np.array_equal(own, flat)


@pytest.mark.parametrize("ctrl", ["TDE-ADRC", "PESO-ADRC"])
def test_stability_figure_margin_labels_stay_inside_their_plot(paper_scenario, ctrl, tmp_path,
                                                               monkeypatch):
    """Every margin label is drawn inside the Bode plot it annotates (PESO-ADRC's phase
    crossover lies near the right end of its axis, and its label once ran into the Nyquist
    plot's tick labels; the phase margin's label once crossed the top of its plot)."""
    import tdeadrc.output.files as files
    from tdeadrc.analysis.plots import stability_figure
    from tdeadrc.analysis.stability import analyse

    scn = paper_scenario("paper-4.1")
    c = next(k for k in scn.controllers if k.name == ctrl)
    a = analyse(scn, c, mode="continuous", confirm=False, paper=PAPER_MARGINS.get(c.structure))
    figs = []
    real = files.save_figure

    def keep(fig, path, *args, **kw):
        figs.append(fig)
        return real(fig, path, *args, **kw)

    monkeypatch.setattr(files, "save_figure", keep)
    stability_figure.uncached(LinearLoop(scn, c), a.margins, tmp_path / "f.png", ctrl, a.paper)
    (fig,) = figs
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    labels = [(ax, t) for ax in fig.axes for t in ax.texts
              if t.get_text().startswith(("Gm ", "Pm "))]
    assert any(t.get_text().startswith("Gm ") for _, t in labels)
    for ax, t in labels:
        box, frame = t.get_window_extent(renderer), ax.get_window_extent(renderer)
        assert frame.x0 <= box.x0 and box.x1 <= frame.x1, (t.get_text(), box, frame)
        assert frame.y0 <= box.y0 and box.y1 <= frame.y1, (t.get_text(), box, frame)
