"""The tuner page in a real browser: Playwright driving the system's chromium.

One server (in this process, so that the compiled loops can be inspected) and one browser
serve the whole module; each test opens its own tab, which gets its own tuner.  The page's
figures are checked against ``tdeadrc run --json`` run from the line the page itself offers
to copy, and against the compile counters of numba's dispatchers.  The page's actions
(save, export, other scenarios, the command, the buttons) are in ``test_ui_actions.py``.
"""

from __future__ import annotations

import json
import math
import re
import shlex
import time

import pytest

from ui_browser import ARTIFACTS, metric, sync_api, text_box, type_value
from ui_browser import cli as cli_in_process
from ui_browser import browser, out_dir, page  # noqa: F401  (fixtures)
from ui_browser import open_page as _open_page
from ui_browser import serve_tuner
from ui_browser import settle as _settle

WAIT_MS = 180_000  # a cold compile of a loop on a busy 2-core machine


@pytest.fixture(scope="module")
def server(out_dir):  # noqa: F811  (the fixture imported above)
    yield from serve_tuner("plant-pendulum", out_dir, controller="LADRC")


def updates(pg) -> int:
    return int(pg.locator("#ui-updates").get_attribute("data-updates"))


def open_page(pg, url: str, query: str = "") -> None:
    _open_page(pg, url, query, WAIT_MS)


def wait_updates(pg, n: int) -> None:
    sync_api.expect(pg.locator("#ui-updates")).to_have_attribute(
        "data-updates", str(n), timeout=WAIT_MS)


def settle(pg) -> int:
    """Wait until the page has drawn all the work asked of it (:func:`ui_browser.settle`);
    the number of updates drawn."""
    _settle(pg, WAIT_MS)
    return updates(pg)


def wait_more(pg, n: int) -> None:
    """Wait until the page has drawn more than ``n`` updates."""
    deadline = time.monotonic() + WAIT_MS / 1000
    while updates(pg) <= n:
        assert time.monotonic() < deadline, f"no update after {n}"
        pg.wait_for_timeout(50)


def run_cli(line: str) -> dict:
    """``tdeadrc run ... --json`` (the page's first reproduce line), in this process, while
    the page's computations are held off (:func:`ui_browser.cli`)."""
    argv = shlex.split(line)
    assert argv[:2] == ["tdeadrc", "run"], line
    code, out, _ = cli_in_process(argv[1:], WAIT_MS)
    assert code == 0
    return json.loads(out)


def repro_line(pg) -> str:
    return pg.get_by_label("reproduce this design").input_value().splitlines()[0]


def compiled_signatures() -> int:
    """Compiled versions held by every numba dispatcher of this process."""
    from numba.core.dispatcher import Dispatcher

    return sum(len(d.overloads) for d in list(Dispatcher._memo.values()))


# ---- the main view ------------------------------------------------------------------------
@pytest.mark.slow  # end to end in a browser: simulates (and compiles) the page's loops
def test_main_view_then_a_typed_gain_matches_the_cli_and_keeps_every_digit(server, page):
    """The main view of a fresh page: every tunable field, a table with the metric keys of
    ``run --json`` and the CLI's figures, the badge and the margins.  Then, on the same
    page, a gain typed: the page's figures are the CLI's for the line it offers, and
    nothing compiles (gains are run-time arrays); a typed value is shown as typed, a value
    the page computed (a derived gain, the bandwidth the design knob reads) to six
    significant digits with every digit in the text box's tooltip, and the design, its
    --set line and its figures use the values themselves.  (One test, one page: the later
    parts need nothing of a fresh page, and a page costs seconds to open.)"""
    open_page(page, server)
    from tdeadrc.scenario.load import load_scenario
    from tdeadrc.ui.knobs import knobs

    scn = load_scenario("plant-pendulum")
    for k in knobs(scn, "LADRC"):  # every tunable field by its accessible name
        sync_api.expect(text_box(page, k.path)).to_be_visible()
        sync_api.expect(page.get_by_role("slider", name=f"{k.path} slider",
                                         exact=True)).to_be_attached()
    # the table: one row per controller, headers = the metric keys of run --json
    summary = run_cli("tdeadrc run plant-pendulum --json")
    keys = list(summary["runs"][0]["metrics"])
    heads = page.locator("table.metrics[aria-label=metrics] th").all_inner_texts()
    assert heads == ["controller", "status"] + keys
    for run in summary["runs"]:
        row = page.locator(f'tr[data-controller="{run["controller"]}"]')
        sync_api.expect(row).to_have_count(1)
        assert metric(page, run["controller"], "itae") == run["metrics"]["itae"]
    badge = page.locator(".badge")
    sync_api.expect(badge).to_have_attribute("data-status", "converged")
    # margins as the analysis reports them, once computed
    sync_api.expect(page.locator("table[aria-label=margins]")).to_be_visible(timeout=WAIT_MS)
    ARTIFACTS.mkdir(exist_ok=True)
    page.wait_for_timeout(500)
    page.screenshot(path=str(ARTIFACTS / "ui-main-plant-pendulum.png"), full_page=True)
    # a gain typed: the CLI's figures, nothing compiled
    settle(page)
    n = updates(page)
    before = compiled_signatures()
    type_value(page, "nlsef.omega_c", "5.5")
    wait_updates(page, n + 1)
    assert compiled_signatures() == before   # gains are run-time arrays
    line = repro_line(page)
    assert "controllers.LADRC.nlsef.omega_c=5.5" in line
    cli = run_cli(line)
    itae = [r for r in cli["runs"] if r["controller"] == "LADRC"][0]["metrics"]["itae"]
    assert math.isclose(metric(page, "LADRC", "itae"), itae, rel_tol=0, abs_tol=1e-9)
    # derived gains follow the bandwidth they come from: kp = ωc², kd = 2ωc
    sync_api.expect(text_box(page, "nlsef.kp")).to_have_value(repr(5.5 ** 2))
    sync_api.expect(text_box(page, "nlsef.kd")).to_have_value(repr(2 * 5.5))
    # computed values: six digits shown, every digit kept
    n = settle(page)
    wc = 1.2345678
    type_value(page, "nlsef.omega_c", repr(wc))
    wait_updates(page, n + 1)
    settle(page)
    sync_api.expect(text_box(page, "nlsef.omega_c")).to_have_value("1.2345678")
    # the closed forms of the bandwidth parametrisation: kp = ωc², kd = 2ωc
    for path, v in (("nlsef.kp", wc ** 2), ("nlsef.kd", 2 * wc), ("design.speed", wc)):
        shown = text_box(page, path)
        sync_api.expect(shown).to_have_value(f"{v:.6g}")
        assert float(shown.get_attribute("title")) == v
    assert f"{wc ** 2:.6g}" == "1.52416" and repr(wc ** 2) != "1.52416"
    line = repro_line(page)
    assert "controllers.LADRC.nlsef.omega_c=1.2345678" in line
    cli = run_cli(line)
    itae = [r for r in cli["runs"] if r["controller"] == "LADRC"][0]["metrics"]["itae"]
    assert math.isclose(metric(page, "LADRC", "itae"), itae, rel_tol=0, abs_tol=1e-9)


@pytest.mark.slow  # end to end in a browser: simulates (and compiles) the page's loops
def test_dragging_a_slider_changes_the_design(server, page):
    open_page(page, server)
    n = updates(page)
    old = float(text_box(page, "eso.omega_o").input_value())
    slider = page.get_by_role("slider", name="eso.omega_o slider", exact=True)
    box = slider.bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * 0.7, box["y"] + box["height"] / 2, steps=8)
    page.mouse.up()
    wait_more(page, n)
    assert settle(page) > n
    new = float(text_box(page, "eso.omega_o").input_value())
    assert new > old * 1.5   # log slider a decade either side: 0.7 of the way is ×10^0.4
    line = repro_line(page)
    assert f"controllers.LADRC.eso.omega_o={new!r}" in line
    cli = run_cli(line)
    itae = [r for r in cli["runs"] if r["controller"] == "LADRC"][0]["metrics"]["itae"]
    assert math.isclose(metric(page, "LADRC", "itae"), itae, rel_tol=0, abs_tol=1e-9)


@pytest.mark.slow  # end to end in a browser: simulates (and compiles) the page's loops
def test_the_page_says_when_nothing_is_pending(server, page):
    import panel as pn

    from tdeadrc.ui.session import Design

    open_page(page, server)
    settle(page)
    tuner = pn.state.cache["tuners"][-1]
    idle = "() => window.tdeadrcIdle()"
    prog = page.locator("#ui-progress")
    assert page.evaluate(idle) and prog.get_attribute("data-idle") == "1"
    # the first results and their complete analysis are drawn before the page says idle
    assert page.locator("#ui-analyses").get_attribute("data-complete") == "1"
    a = int(page.locator("#ui-analyses").get_attribute("data-analyses"))
    # an edit is pending from the moment the browser sends it, through its simulation
    # and its two analysis steps, until all of them are drawn
    type_value(page, "nlsef.omega_c", "4.5")
    assert not page.evaluate(idle)
    settle(page)
    assert int(page.locator("#ui-analyses").get_attribute("data-analyses")) == a + 1
    assert page.locator("#ui-analyses").get_attribute("data-complete") == "1"
    assert not tuner.pending.open and tuner.progress.finished == tuner.progress.requests
    assert "controllers.LADRC.nlsef.omega_c=4.5" in repro_line(page)
    # what is drawn is the complete analysis of the design now shown, as the CLI has it
    def numbers(report):  # all but the wall times its parts took
        def strip(v):
            if isinstance(v, dict):
                return {k: strip(x) for k, x in v.items() if k != "seconds"}
            return [strip(x) for x in v] if isinstance(v, list) else v

        return json.dumps(strip(report), sort_keys=True, default=str)

    want = Design.analyse(tuner.design.scenario(), "LADRC").report
    assert numbers(tuner.analysis.report) == numbers(want) and not tuner.analysis.pending
    # the complete analysis started once the browser had painted the margins before it
    assert tuner.progress.painted == tuner.progress.ack >= 1
    # a refused value is a request too: answered (its error shown) before idle again
    type_value(page, "nlsef.omega_c", "-1")
    settle(page)
    sync_api.expect(text_box(page, "nlsef.omega_c")).to_have_attribute("aria-invalid", "true")
    assert int(page.locator("#ui-analyses").get_attribute("data-analyses")) == a + 1
    # the counts come numbered and are sent once more a second later: the browser's model
    # of them gets a newer number; an older one arriving late (made here in the browser's
    # model, as a reordered update would arrive) changes nothing the page says
    first = page.evaluate(PROGRESS_COUNTS)
    page.wait_for_function(f"() => ({PROGRESS_COUNTS})()[0] > {first[0]}", timeout=5000,
                           polling=50)
    now = page.evaluate(PROGRESS_COUNTS)
    assert now[1:] == first[1:]
    page.evaluate(f"""() => {{ const m = ({PROGRESS_MODEL})();
                      m.counts = [m.counts[0] - 1, m.counts[1] + 5, m.counts[2], m.counts[3]]; }}""")
    assert page.evaluate(idle) and prog.get_attribute("data-idle") == "1"
    assert prog.get_attribute("data-requests") == str(now[1])


#: the browser's own model of the page's counts (tdeadrc.ui.progress.Progress.counts)
PROGRESS_MODEL = """() => {
  for (const d of window.Bokeh.documents) {
    for (const m of (d._all_models ? d._all_models.values() : d.all_models)) {
      const c = m.properties && m.properties.counts ? m.counts : undefined;
      if (Array.isArray(c) && c.length === 4) return m;
    }
  }
  return null;
}"""
PROGRESS_COUNTS = f"() => Array.from(({PROGRESS_MODEL})().counts)"


#: in the page before its scripts: every element Bokeh watches for a change of size, and
#: every message the page sends to the server, are noted once ``window.__watch`` is set
WATCH_LAYOUT = """
window.__resized = []; window.__sent = []; window.__watch = false;
const __RO = window.ResizeObserver;
window.ResizeObserver = class extends __RO {
  constructor(cb) {
    super((entries, obs) => {
      if (window.__watch) for (const e of entries) {
        const el = e.target, host = el.getRootNode && el.getRootNode().host;
        window.__resized.push(`${el.className} in ${host ? host.className : "document"}`
          + ` (${el.shadowRoot ? el.shadowRoot.textContent.slice(0, 40) : ""}): `
          + `${Math.round(e.contentRect.width)}x${Math.round(e.contentRect.height)}`);
      }
      cb(entries, obs);
    });
  }
};
const __send = WebSocket.prototype.send;
WebSocket.prototype.send = function (data) {
  if (window.__watch && typeof data === 'string') window.__sent.push(data);
  return __send.call(this, data);
};
"""

#: where each plot's frame (the area inside its axes) is, from Bokeh's own views
FRAMES = """() => [...Bokeh.index.query(v => v.model.type === 'Figure')].map(v => {
  const b = v.frame.bbox; return [v.model.title.text, b.left, b.top, b.width, b.height]; })"""


@pytest.mark.slow  # end to end in a browser: simulates (and compiles) the page's loops
def test_a_change_redraws_without_laying_out_the_page_again(server, page):
    """A change of a gain redraws the curves, the table and the margins in place: no
    element of the page changes size (in the browser a change of size lays the whole page
    out again, every plot included), no plot's frame moves (its axes keep their size
    whatever the numbers on them), and the browser sends nothing back but the edit and
    its answer that the margins are painted (no range the browser fitted to the data)."""
    page.add_init_script(WATCH_LAYOUT)
    open_page(page, server)
    # the first change brings the previous design's ghost into the legends
    type_value(page, "nlsef.omega_c", "4.4")
    settle(page)
    frames = page.evaluate(FRAMES)
    assert len(frames) == 6 and all(f[3] > 100 and f[4] > 100 for f in frames), frames
    page.evaluate("() => { window.__watch = true; }")
    for v in ("3.1", "25", "2.2"):  # ranges, tick labels and margins all change
        type_value(page, "nlsef.omega_c", v)
        settle(page)
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => setTimeout(r, 0)))")
    resized = page.evaluate("() => window.__resized")
    assert resized == [], "\n".join(resized)
    assert page.evaluate(FRAMES) == frames
    sent = page.evaluate("() => window.__sent")
    attrs = set(re.findall(r'"attr":"(\w+)"', "".join(sent)))
    assert attrs == {"edit", "painted"}, attrs
    assert "controllers.LADRC.nlsef.omega_c=2.2" in repro_line(page)


@pytest.mark.slow  # end to end in a browser: simulates (and compiles) the page's loops
def test_a_failure_of_the_page_and_bad_input_are_shown_and_keep_the_page_going(server, page,
                                                                              capfd):
    """A failure of the page's own code (not a user's error), in a worker thread or in an
    update on the event loop: its traceback on the terminal, one line on the page, the
    request it belonged to ended (the page says idle again), and the page goes on.  Then,
    on the same page (it needs nothing of a fresh one, and a page costs seconds to open):
    a value that is no number, not finite or out of its bounds is refused inline, and the
    design, its figures and its --set line stay as they were."""
    import panel as pn

    open_page(page, server)
    settle(page)
    tuner = pn.state.cache["tuners"][-1]
    n = updates(page)
    alert = page.locator("#ui-error")

    def broken(*args, **kwargs):
        raise RuntimeError("broken on purpose")

    for where, owner, name, value in (("work", tuner.design, "evaluate", "4.2"),
                                      ("plots", tuner.times, "show", "4.3")):
        setattr(owner, name, broken)
        try:
            type_value(page, "nlsef.omega_c", value)
            settle(page)   # idle again: the failed request ended
        finally:
            delattr(owner, name)   # the class's method again
        sync_api.expect(alert).to_contain_text(
            f"error in the page's {where}: RuntimeError: broken on purpose")
        assert updates(page) == n and not tuner.pending.open
        err = capfd.readouterr().err
        assert f"tdeadrc ui: error in the page's {where}: RuntimeError: broken on purpose" \
            in err and "Traceback (most recent call last)" in err and "in broken" in err
    type_value(page, "nlsef.omega_c", "4.4")
    settle(page)
    assert updates(page) == n + 1
    assert "controllers.LADRC.nlsef.omega_c=4.4" in repro_line(page)
    # bad input (a user's error, on the same page): shown inline, the design kept
    n = updates(page)
    itae = metric(page, "LADRC", "itae")
    line = repro_line(page)
    # text, NaN and a value out of the schema's bounds: refused in the page
    for text, why in (("abc", "is not a number"), ("nan", "not a finite number"),
                      ("-3", "must be > 0")):
        type_value(page, "nlsef.omega_c", text)
        err = page.get_by_role("alert").filter(has_text="nlsef.omega_c")
        sync_api.expect(err).to_contain_text(why)
        sync_api.expect(text_box(page, "nlsef.omega_c")).to_have_attribute("aria-invalid",
                                                                        "true")
    # eso.b0 has no schema bound, but 0 is refused by the scenario's own validation
    type_value(page, "eso.b0", "0")
    err = page.get_by_role("alert").filter(has_text="b0")
    sync_api.expect(err).to_contain_text("non-zero", timeout=60_000)
    page.wait_for_timeout(300)
    assert updates(page) == n
    assert metric(page, "LADRC", "itae") == itae
    assert repro_line(page) == line


@pytest.mark.slow  # end to end in a browser: simulates (and compiles) the page's loops
def test_a_diverging_design_shows_the_badge(server, page):
    open_page(page, server)
    n = updates(page)
    type_value(page, "eso.b0", "-20")   # the wrong sign of the input gain: positive feedback
    wait_updates(page, n + 1)
    badge = page.locator(".badge")
    sync_api.expect(badge).to_have_attribute("data-status", "diverged")
    sync_api.expect(badge).to_contain_text(re.compile(r"diverged at t = [0-9.]+ s"))
    cli = run_cli(repro_line(page))
    run = [r for r in cli["runs"] if r["controller"] == "LADRC"][0]
    assert run["status"] == "diverged"
    assert f"{run['diverged_at']:.4g}" in badge.inner_text()
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "ui-diverged.png"), full_page=True)


@pytest.mark.slow
def test_two_tabs_are_independent(server, browser):
    ctx = browser.new_context(viewport={"width": 1400, "height": 1600})
    a, b = ctx.new_page(), ctx.new_page()
    try:
        open_page(a, server)
        open_page(b, server)
        n = updates(a)
        type_value(a, "nlsef.omega_c", "3")
        wait_updates(a, n + 1)
        assert "nlsef.omega_c=3.0" in repro_line(a)
        assert "nlsef.omega_c" not in repro_line(b)
    finally:
        ctx.close()
