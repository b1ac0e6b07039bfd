"""The tuner's model without a browser: knobs and their schema bounds, the design's
overrides, baselines from the FOPDT fit and the robustness band."""

from __future__ import annotations

import math

import pytest
from pydantic import ValidationError

import tdeadrc
from tdeadrc.scenario.config import ESO, NLSEF, ConfigError
from tdeadrc.ui import actions
from tdeadrc.ui.knobs import knobs, parse_number
from tdeadrc.ui.session import Design


def test_knob_bounds_are_the_schemas():
    scn = tdeadrc.load_scenario("paper-4.4")
    ks = {k.path: k for k in knobs(scn, "TDE-PESO-ADRC")}
    # pydantic itself is the reference: a value the knob refuses, the model refuses too
    for path, model, bad, good in (("eso.a2", ESO, [0.0, 1.0001, -1.0], [1.0, 0.3]),
                                   ("nlsef.c", NLSEF, [0.0, -0.1], [1e-9, 5.0])):
        k = ks[path]
        field = path.split(".")[1]
        for v in bad:
            assert k.check(v) is not None
            with pytest.raises(ValidationError):
                model(**{field: v})
        for v in good:
            assert k.check(v) is None
            model(**{field: v})
    assert ks["nlsef.c"].log and ks["eso.b0"].log is False  # b0 may be negative
    assert ks["nlsef.c"].start == pytest.approx(0.07645) and ks["nlsef.c"].end == \
        pytest.approx(7.645)
    assert ks["eso.a2"].end == 1.0  # clipped to the schema's bound
    assert "tde.eta" in ks and "espo.omega_e" in ks and "sample_time" in ks
    assert all(not k.path.endswith(("kind", "order", "enabled")) for k in ks.values())


def test_pid_structures_show_pid_and_smith_fields_only():
    scn = tdeadrc.load_scenario("fopdt-benchmark")
    paths = {k.path for k in knobs(scn, "SP-PI")}
    assert {"pid.kp", "pid.ki", "smith.gain_factor", "smith.delay_factor"} <= paths
    assert not any(p.startswith(("eso.", "nlsef.", "td.")) for p in paths)
    assert not any(p.startswith("smith.") for p in (k.path for k in knobs(scn, "SIMC-PI")))


@pytest.mark.parametrize("text", ["abc", "nan", "inf", "", "1e400"])
def test_text_that_is_no_finite_number_is_refused(text):
    with pytest.raises(ValueError):
        parse_number(text)


def test_overrides_are_the_cli_set_arguments():
    d = Design("plant-pendulum", "LADRC")
    values = d.with_value("nlsef.omega_c", 5.5)
    scn = d.try_values(values)
    assert d.overrides() == ["controllers.LADRC.nlsef.omega_c=5.5"]
    ref = tdeadrc.load_scenario("plant-pendulum", ["controllers.LADRC.nlsef.omega_c=5.5"])
    assert scn.controller("LADRC") == ref.controller("LADRC")
    assert "--set controllers.LADRC.nlsef.omega_c=5.5" in d.cli_line()
    # refused values leave the design as it was
    with pytest.raises(ConfigError):
        d.try_values(d.with_value("eso.b0", 0.0))
    assert d.overrides() == ["controllers.LADRC.nlsef.omega_c=5.5"]


def test_design_knobs_keep_the_bandwidth_ratio():
    d = Design("plant-pendulum", "LADRC")
    dk = actions.design_knobs(d.scenario(), "LADRC")
    assert (dk.speed, dk.ratio) == (4.0, 7.5)
    v = actions.apply_design_knob(d, "speed", 8.0)
    assert v["LADRC"] == {"nlsef.omega_c": 8.0, "eso.omega_o": 60.0}
    v = actions.apply_design_knob(d, "robustness", 5.0)
    assert v["LADRC"] == {"eso.omega_o": 20.0}      # ωc stays as it is


def test_fhan_design_knobs_scale_the_linear_zone_poles():
    # the paper's fhan law and nonlinear ESO, given by gains (h1, c, r, β01..β03) and no
    # bandwidths: speed × k must move every linear-zone pole of the feedback and of the
    # observer k times further out, robustness × q the observer's only; written out here
    # from Han's linear zones: fhan kp = 1/h1², kd = 2c/h1; fal l_i = β0i δ^(a_i − 1)
    import numpy as np

    d = Design("paper-4.4", "TDE-PESO-ADRC")
    c0 = d.scenario().controller("TDE-PESO-ADRC")
    assert c0.nlsef.kind == "fhan" and c0.nlsef.omega_c is None and c0.eso.omega_o is None
    dk = actions.design_knobs(d.scenario(), d.controller)
    b0 = c0.eso.b0          # the paper law's scale s = 1/b0: ωc = √b0/h1
    assert dk.speed == pytest.approx(math.sqrt(b0) / c0.nlsef.h1, rel=1e-12)
    assert dk.ratio == pytest.approx(c0.eso.beta01 / 3 / dk.speed, rel=1e-12)

    def poles(c):
        nl, e = c.nlsef, c.eso
        fb = np.roots([1.0, 2 * nl.c / nl.h1, 1 / nl.h1 ** 2])
        ob = np.roots([1.0, e.beta01, e.beta02 * e.delta ** (e.a2 - 1),
                       e.beta03 * e.delta ** (e.a3 - 1)])
        return np.sort_complex(fb), np.sort_complex(ob)

    fb0, ob0 = poles(c0)
    c1 = d.try_values(actions.apply_design_knob(d, "speed", 2.5 * dk.speed)).controller(
        "TDE-PESO-ADRC")
    fb1, ob1 = poles(c1)
    np.testing.assert_allclose(fb1, 2.5 * fb0, rtol=1e-9)
    np.testing.assert_allclose(ob1, 2.5 * ob0, rtol=1e-9)
    assert c1.nlsef.c == c0.nlsef.c                          # damping kept
    assert c1.nlsef.r * c1.nlsef.h1 ** 2 == pytest.approx(c0.nlsef.r * c0.nlsef.h1 ** 2)
    assert c1.td == c0.td                                     # the reference shaping kept
    dk1 = actions.design_knobs(d.scenario(), d.controller)
    assert dk1.speed == pytest.approx(2.5 * dk.speed) and dk1.ratio == pytest.approx(dk.ratio)
    c2 = d.try_values(actions.apply_design_knob(d, "robustness", 5.0)).controller(
        "TDE-PESO-ADRC")
    fb2, ob2 = poles(c2)
    np.testing.assert_allclose(fb2, fb1, rtol=1e-12)
    np.testing.assert_allclose(ob2, 5.0 / dk.ratio * ob1, rtol=1e-9)
    assert actions.design_knobs(d.scenario(), d.controller).ratio == pytest.approx(5.0)


def test_fhan_speed_reads_back_the_bandwidth_it_was_derived_from():
    # a fhan controller set by ωc and the same controller given the h1, c, r that ωc derived
    # read the same speed and ratio, and a speed move gives the same gains both ways
    by_bw = {"name": "A", "structure": "ADRC-DI", "nlsef": {"kind": "fhan", "omega_c": 3.0},
             "eso": {"b0": 2.0, "omega_o": 12.0}, "law": {"kind": "paper"}}
    base = {"name": "fhan", "simulation": {"dt": 0.001, "t_final": 1.0},
            "plant": {"num": [2.0], "den": [1.0, 1.0, 0.0]}}
    scn_a = tdeadrc.load_scenario({**base, "controllers": [by_bw]})
    ca = scn_a.controller("A")
    by_gains = {**by_bw, "nlsef": {"kind": "fhan", "h1": ca.nlsef.h1, "c": ca.nlsef.c,
                                   "r": ca.nlsef.r},
                "eso": {"b0": 2.0, **{b: getattr(ca.eso, b) for b in
                                      ("beta01", "beta02", "beta03")}}}
    scn_b = tdeadrc.load_scenario({**base, "controllers": [by_gains]})
    ka, kb = actions.design_knobs(scn_a, "A"), actions.design_knobs(scn_b, "A")
    assert (ka.speed, ka.ratio) == (3.0, 4.0)
    assert kb.speed == pytest.approx(3.0, rel=1e-12) and kb.ratio == pytest.approx(4.0)
    va = Design(scn_a, "A")
    vb = Design(scn_b, "A")
    ga = va.try_values(actions.apply_design_knob(va, "speed", 6.0)).controller("A")
    gb = vb.try_values(actions.apply_design_knob(vb, "speed", 6.0)).controller("A")
    for block, f in (("nlsef", "h1"), ("nlsef", "c"), ("nlsef", "r"), ("eso", "beta01"),
                     ("eso", "beta02"), ("eso", "beta03")):
        assert getattr(getattr(gb, block), f) == pytest.approx(
            getattr(getattr(ga, block), f), rel=1e-12), f


def test_a_pid_says_in_one_line_why_it_has_no_design_knobs():
    import warnings

    pytest.importorskip("panel")
    from tdeadrc.ui.page import Tuner

    with warnings.catch_warnings():   # the page uses no deprecated Panel API
        warnings.simplefilter("error", DeprecationWarning)
        warnings.simplefilter("error", PendingDeprecationWarning)
        pid = Tuner("fopdt-benchmark", controller="SP-PI")
        fhan = Tuner("paper-4.4", controller="TDE-PESO-ADRC")
    assert actions.design_knobs(pid.design.scenario(), "SP-PI").why
    assert pid.design_why.visible and "PID" in pid.design_why.object
    assert not pid.speed.visible and not pid.robust.visible
    assert not fhan.design_why.visible and fhan.speed.visible and fhan.robust.visible
    assert float(fhan.speed.shown) == pytest.approx(
        actions.design_knobs(fhan.design.scenario(), "TDE-PESO-ADRC").speed)
    assert "nlsef.h1" in fhan.speed.note and "eso.beta01" in fhan.robust.note


@pytest.mark.slow  # compiles loops of its own
def test_simc_baseline_is_the_closed_form_of_the_fit():
    # 1/(10 s + 1) e^{-2 s}: SIMC with τc = θ gives kp = T/(K (τc + θ)) = 2.5, ki = kp/T
    d = Design("fopdt")
    table, how = actions.baseline_controller(d, "SIMC PI")
    m = actions.fopdt_of(d)
    assert m.K == pytest.approx(1.0, rel=1e-3) and m.T == pytest.approx(10.0, rel=1e-2)
    assert m.theta == pytest.approx(2.0, abs=0.11)
    kp = m.T / (m.K * 2 * m.theta)
    assert table["pid"]["kp"] == pytest.approx(kp, rel=1e-12)
    assert table["pid"]["ki"] == pytest.approx(kp / min(m.T, 8 * m.theta), rel=1e-12)
    ev, _ = actions.baseline(d, "SIMC PI")
    assert ev.result.status == "converged"


@pytest.mark.slow  # compiles loops of its own
def test_band_equals_single_runs_of_its_variants():
    d = Design("fopdt-benchmark", "LADRC-1")
    params, what = actions.band_params(d, 20.0, 10.0, 4)
    assert set(params) == {"plant.output_delay", "plant.num.0"} or \
        set(params) == {"plant.input_delay", "plant.num.0"}
    b = actions.band(d, 20.0, 10.0, 4)
    assert b.n == 4
    # the worst ITAE over the variants, against tdeadrc.simulate of each variant
    scn = d.scenario()
    itaes = []
    for i in range(4):
        sets = [f"{k}={v[i]!r}" for k, v in params.items()]
        r = tdeadrc.simulate(tdeadrc.load_scenario("fopdt-benchmark", sets), "LADRC-1")
        itaes.append(r.metrics["itae"])
    assert b.worst["itae"] == max(itaes)
    assert math.isfinite(b.lo.min()) and (b.lo <= b.hi).all()
    assert scn is not None


def test_notebook_tuner_is_a_panel_object_and_refuses_a_bad_scenario():
    pn = pytest.importorskip("panel")
    import tdeadrc.ui

    view = tdeadrc.ui.tuner("fopdt-benchmark", controller="SP-PI")
    assert isinstance(view, pn.viewable.Viewable)
    with pytest.raises(ConfigError, match="no-such-scenario"):
        tdeadrc.ui.tuner("no-such-scenario")


@pytest.mark.slow   # compiles the dc-motor loop of its own
def test_margins_section_says_what_tdeadrc_margins_prints(capsys):
    # the page's analysis section, from the report the page gets, against the lines the
    # command line prints for the same loop (its simulated confirmation included): the
    # same sentences, no Python dict on the page
    import html as html_mod
    import re

    from tdeadrc.analysis.stability import analyse
    from tdeadrc.cli.main import main
    from tdeadrc.ui.session import Analysis

    assert main(["margins", "dc-motor", "--controller", "LADRC", "--simulate"]) == 0
    printed = [ln.strip() for ln in capsys.readouterr().out.splitlines()[2:]]
    rep = analyse(tdeadrc.load_scenario("dc-motor"), "LADRC", confirm=True,
                  simulate_sweep=True).to_dict()
    page = actions.margins_html(Analysis(rep, None))
    # a long list of crossings is folded: its line is the complete list under the fold
    folded = re.findall(r'<li class="crossings" data-kind="([a-z ]+)">[^<]*<details>'
                        r"<summary>all (\d+) \1</summary><ol>(.*?)</ol></details></li>", page)
    phase = rep["crossings"]["phase_crossovers"]
    assert len(phase) > actions.FOLD_OVER and ("phase crossings", str(len(phase))) in [
        f[:2] for f in folded]
    items = [f"{kind}: " + "; ".join(map(html_mod.unescape, re.findall(r"<li>(.*?)</li>", ol)))
             for kind, _, ol in folded]
    page = re.sub(r'<li class="crossings".*?</details></li>', "", page)
    items += [html_mod.unescape(t) for t in re.findall(r"<li[^>]*>(.*?)</li>", page)]
    conf = [html_mod.unescape(t) for t in
            re.findall(r'<li class="confirmation">(.*?)</li>', page)]
    assert len(conf) == 1 and conf[0].startswith("simulation (10 s runs, nominal converged)")
    dl = rep["confirmation"]["delay"]
    assert f"extra delay {dl['last_converging_s']:.4g} s converges" in conf[0]
    # the run count and seconds differ between the two computations: compared without
    def untimed(s):
        return re.sub(r" \(\d+ runs, [\d.e+-]+ s\)$", "", s)

    assert sorted(map(untimed, items)) == sorted(map(untimed, printed))
    assert not any(re.search(r"[{}]|': ", t) for t in items), items


@pytest.mark.slow   # compiles the dc-motor loop of its own
def test_band_holds_the_controller_as_designed():
    # dc-motor's LADRC takes its ESO design delay from the plant's delay: in the band the
    # plant's delay varies and the controller must not follow it; each variant against
    # tdeadrc.simulate of the plant variant with the nominal design delay given
    d = Design("dc-motor", "LADRC")
    nominal = d.scenario().controller("LADRC").eso.design_delay
    assert "eso.design_delay" in d.scenario().controller("LADRC").derived()
    params, _ = actions.band_params(d, 50.0, 0.0, 3)
    assert params["eso.design_delay"] == [nominal] * 3
    b = actions.band(d, 50.0, 0.0, 3)
    itaes = []
    for v in params["plant.input_delay"]:
        scn = tdeadrc.load_scenario("dc-motor", [f"plant.input_delay={v!r}",
                                                 f"controllers.LADRC.eso.design_delay="
                                                 f"{nominal!r}"])
        itaes.append(tdeadrc.simulate(scn, "LADRC").metrics["itae"])
    assert len(set(params["plant.input_delay"])) == 3
    assert b.worst["itae"] == max(itaes)


def test_an_action_message_said_earlier_never_replaces_a_newer_one():
    # "working…" is said on the event loop when a button is pressed and shown once the
    # loop gets to it; a job quicker than that says its answer first: the answer stays
    pytest.importorskip("panel")
    from tdeadrc.ui.page import Tuner

    t = Tuner("fopdt-benchmark", controller="LADRC-1")
    waiting = []
    t._ui = lambda fn, *args, **kwargs: waiting.append(fn)   # the loop, not yet run
    t._say("working…")
    t._say("band of 4 variants")
    for fn in reversed(waiting):      # the answer's update runs first
        fn()
    assert "band of 4 variants" in t.action_msg.object
    waiting.clear()
    t._say("working…")                # the next press: in order, both are shown in turn
    waiting.pop(0)()
    assert "working…" in t.action_msg.object


def test_an_action_that_fails_in_the_page_ends_its_message_and_request(capfd):
    # not a user's error but a failure of the page's own code: the message says so
    # instead of staying "working…", the request ends, the traceback is on the terminal
    import time

    pytest.importorskip("panel")
    from tdeadrc.ui.page import Tuner

    t = Tuner("fopdt-benchmark", controller="LADRC-1")

    def broken() -> str:
        raise RuntimeError("broken on purpose")

    before = set(t.pending.open)    # outside a server the first results' request stays
    t._submit_action(broken)
    deadline = time.monotonic() + 120   # after the first results, which may compile
    while (t.pending.open != before or not t.failures) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert t.pending.open == before
    assert "failed: RuntimeError: broken on purpose" in t.action_msg.object
    assert "working" not in t.action_msg.object
    assert t.failures == ["tdeadrc ui: error in the page's work: RuntimeError: broken on "
                          "purpose"]
    assert "Traceback (most recent call last)" in capfd.readouterr().err


def test_the_newest_action_message_is_sent_once_more_and_only_while_newest():
    # the browser was seen to miss an answer the server held: the newest message goes out
    # a second time a moment later, the same text marked data-sent="2"; a message that a
    # newer one has replaced meanwhile is not sent again
    pytest.importorskip("panel")
    from tdeadrc.ui import page, progress

    t = page.Tuner("fopdt-benchmark", controller="LADRC-1")
    t._loop = object()      # as in a server: resends are asked for
    later = []
    t._ui = lambda fn, *args, **kwargs: fn()
    t._later = lambda fn, ms=0, failed=None: later.append((ms, fn))
    t._say("band of 4 variants")
    first = t.action_msg.object
    assert [ms for ms, _ in later] == [progress.RESEND_MS]
    later.pop()[1]()
    assert t.action_msg.object == first.replace('role="status"', 'role="status" data-sent="2"')
    assert later == []      # sent twice, not for ever
    t._say("working…")
    t._say("saved tuned.toml")
    stale, newest = later[0][1], later[1][1]
    stale()                 # the resend of "working…": replaced meanwhile, not sent
    assert "saved tuned.toml" in t.action_msg.object and "data-sent" not in t.action_msg.object
    newest()
    assert "saved tuned.toml" in t.action_msg.object and 'data-sent="2"' in t.action_msg.object


def test_the_pending_counts_are_numbered_and_sent_once_more_while_newest():
    # each update of the counts the browser is told carries a new number; the newest is
    # sent once more a second later, and one that newer counts replaced is not
    pytest.importorskip("panel")
    from tdeadrc.ui import progress

    marker = progress.Progress()
    later = []
    pending = progress.Pending(marker, lambda fn: fn(), lambda fn, ms: later.append((ms, fn)))
    gen = pending.begin()
    assert marker.counts == [1, 1, 0, 0]
    pending.end(gen)
    assert marker.counts == [2, 1, 1, 0]
    assert [ms for ms, _ in later] == [progress.RESEND_MS] * 2
    later[0][1]()                     # the first counts' resend: replaced, not sent
    assert marker.counts == [2, 1, 1, 0]
    later[1][1]()                     # the newest: the same counts, a new number
    assert marker.counts == [3, 1, 1, 0]
    assert len(later) == 2            # sent twice, not for ever
    marker.counts = [1, 9, 0, 0]      # what a browser might send back changes nothing sent
    gen = pending.begin()
    assert marker.counts == [4, 2, 1, 0]
