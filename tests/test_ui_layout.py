"""The tuner's main view in a real browser: every part of it can be reached and read.

One page serves the module: the paper's Section 4.4 controller with time-delay estimation,
whose metrics table is wider than its column on a laptop-sized window and whose loop
crosses -180° dozens of times (a delay turns its phase without end).  The page is checked
against the tuner's own objects on the Python side (its results and its analysis), not
against numbers written here.
"""

from __future__ import annotations

import pytest

from ui_browser import ARTIFACTS, open_page, serve_tuner, settle, sync_api, type_value
from ui_browser import browser, out_dir  # noqa: F401  (fixtures)

WAIT_MS = 240_000  # a cold compile of the paper's loops on a busy 2-core machine
#: narrower than the metrics table of four controllers (about 1200 px), as a laptop is
VIEWPORT = {"width": 1280, "height": 1000}

#: the scroll box around an element: its nearest ancestor (across the shadow roots the page
#: is made of) that scrolls sideways, with its sizes and its overflow style
SCROLL_BOX = """(el) => {
  let e = el;
  for (;;) {
    e = e.parentElement || (e.getRootNode() && e.getRootNode().host);
    if (!e) return null;
    const o = getComputedStyle(e).overflowX;
    if (o === 'auto' || o === 'scroll') break;
  }
  window.__box = e;
  const r = e.getBoundingClientRect();
  return {overflow: getComputedStyle(e).overflowX, scrollWidth: e.scrollWidth,
          clientWidth: e.clientWidth, left: r.left, right: r.right};
}"""
#: where an element is, and how much of the scroll box (found by SCROLL_BOX) shows it
INSIDE_BOX = """(el) => {
  const r = el.getBoundingClientRect(), b = window.__box.getBoundingClientRect();
  return {left: r.left, right: r.right, top: r.top, bottom: r.bottom,
          boxLeft: b.left, boxRight: b.left + window.__box.clientWidth,
          width: innerWidth, height: innerHeight, scrollLeft: window.__box.scrollLeft};
}"""


@pytest.fixture(scope="module")
def server(out_dir):  # noqa: F811  (the fixture imported above)
    yield from serve_tuner("paper-4.4", out_dir, controller="TDE-PESO-ADRC")


@pytest.fixture(scope="module")
def tuner_page(server, browser):  # noqa: F811
    """The page, once its first results and their complete analysis are drawn, and the
    tuner behind it."""
    import panel as pn

    ctx = browser.new_context(viewport=VIEWPORT)
    pg = ctx.new_page()
    open_page(pg, server, "", WAIT_MS)
    sync_api.expect(pg.locator("#ui-analyses")).to_have_attribute(
        "data-complete", "1", timeout=WAIT_MS)
    settle(pg, WAIT_MS)
    yield pg, pn.state.cache["tuners"][-1]
    ctx.close()


@pytest.mark.slow  # end to end in a browser: simulates (and compiles) the paper's loops
def test_every_metric_column_can_be_scrolled_into_view(tuner_page):
    pg, tuner = tuner_page
    table = pg.locator("table[aria-label=metrics]")
    heads = table.locator("thead th")
    names = list(tuner.design.names)
    keys = list(tuner.current[names[-1]].result.summary()["metrics"])
    assert heads.all_inner_texts() == ["controller", "status"] + keys
    sync_api.expect(table.locator("tbody tr")).to_have_count(len(names))
    # the table is wider than the page gives it: its box scrolls sideways, the page does not
    box = table.evaluate(SCROLL_BOX)
    assert box is not None and box["overflow"] == "auto", box
    assert box["scrollWidth"] > box["clientWidth"], box
    assert box["right"] <= VIEWPORT["width"]
    assert pg.evaluate("() => document.documentElement.scrollWidth") <= VIEWPORT["width"]
    last = heads.nth(heads.count() - 1)
    assert last.evaluate(INSIDE_BOX)["right"] > box["right"]   # out of sight at first
    for i in range(heads.count()):
        th = heads.nth(i)
        # scrolled into sight (whole, to a pixel: the columns' edges fall between pixels)
        # and taking the pointer: not under the sticky name column
        th.scroll_into_view_if_needed()
        th.click(trial=True, timeout=10_000)
        sync_api.expect(th).to_be_in_viewport(ratio=0.98)
        at = th.evaluate(INSIDE_BOX)
        assert at["boxLeft"] - 1 <= at["left"] and at["right"] <= at["boxRight"] + 1, \
            (heads.nth(i).inner_text(), at)
        assert 0 <= at["top"] and at["bottom"] <= at["height"]
    # scrolled to the far right, each row still says which controller it is
    assert at["scrollLeft"] > 0
    for name in names:
        cell = table.locator(f'tr[data-controller="{name}"] td').first
        sync_api.expect(cell).to_have_text(name)
        where = cell.evaluate(INSIDE_BOX)
        assert abs(where["left"] - where["boxLeft"]) <= 1.0, where
        value = table.locator(f'tr[data-controller="{name}"] td[data-key="{keys[-1]}"]')
        value.click(trial=True, timeout=10_000)


def _gm_text(db: float | None) -> str:
    # as tdeadrc margins words a crossing's gain margin: four significant digits
    return "none" if db is None else f"{db:.4g} dB"


@pytest.mark.slow  # end to end in a browser: simulates (and compiles) the paper's loops
def test_phase_crossings_are_folded_under_their_count(tuner_page):
    from tdeadrc.ui.actions import FOLD_OVER

    pg, tuner = tuner_page
    crossings = tuner.analysis.report["crossings"]["phase_crossovers"]
    n = len(crossings)
    assert n > 20   # a delayed loop: its phase crosses -180° over and over
    line = pg.locator("ul[aria-label=analysis] > li.crossings[data-kind='phase crossings']")
    sync_api.expect(line).to_have_count(1)
    details = line.locator("details")
    sync_api.expect(details).to_have_count(1)
    summary = details.locator("summary")
    sync_api.expect(summary).to_have_text(f"all {n} phase crossings")
    items = details.locator("ol > li")
    sync_api.expect(items).to_have_count(n)
    # folded: the line shows a few crossings, among them those that set a margin
    assert details.get_attribute("open") is None
    sync_api.expect(items.first).to_be_hidden()
    shown = line.evaluate("li => li.firstChild.textContent")
    assert shown.startswith("phase crossings: ") and shown.count(" rad/s ") < n / 4, shown
    setting = [x for x in crossings if x["limits"]]
    assert setting
    for x in setting:
        assert f"{x['omega_rad_s']:.4g} rad/s Gm {_gm_text(x['gain_margin_db'])}" in shown
    # opened: every crossing of the analysis, in its order, each to be seen
    summary.click()
    sync_api.expect(details).to_have_attribute("open", "")
    texts = items.all_inner_texts()
    assert len(texts) == n
    for text, x in zip(texts, crossings):
        assert text.startswith(f"{x['omega_rad_s']:.4g} rad/s Gm {_gm_text(x['gain_margin_db'])}")
        assert ("limits " in text) == bool(x["limits"])
    for i in (0, n // 2, n - 1):
        items.nth(i).scroll_into_view_if_needed()
        sync_api.expect(items.nth(i)).to_be_in_viewport()
    # the gain crossings: folded only when they are as many
    gains = tuner.analysis.report["crossings"]["gain_crossovers"]
    folded = pg.locator("li.crossings[data-kind='gain crossings'] details")
    sync_api.expect(folded).to_have_count(1 if len(gains) > FOLD_OVER else 0)
    ARTIFACTS.mkdir(exist_ok=True)
    pg.screenshot(path=str(ARTIFACTS / "ui-layout-paper-4.4.png"), full_page=True)


def test_a_list_of_crossings_is_folded_only_when_long_and_loses_nothing():
    """Seven crossings are folded, six are not; folded, the line keeps the first ones and
    those that set a margin, the fold holds every one, and ``tdeadrc margins`` still prints
    the complete line (the fold is the page's alone)."""
    import html
    import re

    from tdeadrc.output.margintext import describe
    from tdeadrc.ui.actions import FOLD_OVER, SHOWN_FIRST, margins_html
    from tdeadrc.ui.session import Analysis

    def report(n: int, setting: int) -> dict:
        phase = [{"omega_rad_s": 10.0 * (i + 1), "gain_margin_db": 1.5 * i,
                  "limits": ["gain up"] if i == setting else []} for i in range(n)]
        gain = [{"omega_rad_s": 1.0, "phase_margin_deg": 40.0, "delay_margin_s": 0.5,
                 "limits": ["phase", "delay"]}]
        return {"mode": "continuous", "model_reason": "no sampled element",
                "closed_loop_stable": True, "verdict": "stable", "verdict_source": "Nyquist",
                "headline": {"delay_margin_s": 0.5, "delay_source": "linear",
                             "linear_delay_margin_s": 0.5, "gain_margin_db": 1.5,
                             "gain_source": "linear", "linear_gain_margin_db": 1.5},
                "crossings": {"gain_crossovers": gain, "phase_crossovers": phase,
                              "notes": []}, "warnings": []}

    for n in (FOLD_OVER, FOLD_OVER + 1, 40):
        setting = n - 2
        rep = report(n, setting)
        page = margins_html(Analysis(rep, None))
        texts = [f"{10.0 * (i + 1):.4g} rad/s Gm {1.5 * i:.4g} dB"
                 + (" (limits gain up)" if i == setting else "") for i in range(n)]
        full = "phase crossings: " + "; ".join(texts)
        assert full in describe(rep)   # the command line's line: every crossing
        m = re.search(r'<li class="crossings" data-kind="phase crossings">([^<]*)<details>'
                      r"<summary>all (\d+) phase crossings</summary><ol>(.*?)</ol>", page)
        if n <= FOLD_OVER:
            assert m is None and f"<li>{html.escape(full)}</li>" in page
            continue
        assert m is not None and int(m.group(2)) == n
        assert [html.unescape(t) for t in re.findall(r"<li>(.*?)</li>", m.group(3))] == texts
        shown = html.unescape(m.group(1))
        kept = texts[:SHOWN_FIRST] + [texts[setting]]
        assert shown == "phase crossings: " + "; ".join(kept[:-1]) + "; … " + kept[-1] + " …"
        # one gain crossing: a line of its own, as printed
        assert "<li>gain crossings: 1 rad/s Pm 40 deg DM 0.5 s (limits phase, delay)</li>" \
            in page


#: BokehJS's own CSS-variable lookup put back, recording each call and every value it finds
#: (``on``), or skipped again
CSS_READS = """(on) => {
  const V = window.Bokeh.require('core/visuals/visual').VisualProperties;
  const own = V.prototype.tdeadrcCssValue;
  if (!on) { V.prototype._get_css_value = function () { return ''; }; return; }
  window.__cssReads = window.__cssReads || {calls: 0, found: {}};
  V.prototype._get_css_value = function (name) {
    const v = own.call(this, name);
    window.__cssReads.calls += 1;
    if (v !== '') window.__cssReads.found[this.css_prefix + name] = v;
    return v;
  };
}"""


@pytest.mark.slow
def test_bokehs_css_lookups_are_skipped_and_would_find_nothing(tuner_page):
    """The page stops BokehJS asking the browser for CSS variables on every paint
    (:class:`tdeadrc.ui.plots.CanvasStyle`).  That changes nothing painted only while the
    lookup finds nothing (BokehJS then uses the model's own colour, width, font ...): with
    BokehJS's lookup put back, two edits repaint every plot and it finds no value for any
    line, fill or text; skipped again, the next edits do not call it."""
    pg, _ = tuner_page
    sync_api.expect(pg.locator("#ui-canvas-style")).to_have_attribute(
        "data-css-reads", "skipped")
    path = "nlsef.c"

    def edits() -> None:
        for v in ("0.7", "0.8"):
            type_value(pg, path, v)
            settle(pg, WAIT_MS)

    pg.evaluate(CSS_READS, True)
    try:
        edits()
        reads = pg.evaluate("() => window.__cssReads")
    finally:
        pg.evaluate(CSS_READS, False)
    assert reads["calls"] > 100     # every plot's lines, fills and texts were looked up
    assert reads["found"] == {}
    edits()
    assert pg.evaluate("() => window.__cssReads.calls") == reads["calls"]
