"""The tuner's actions in a real browser (Playwright driving the system's chromium): the
design saved and exported, other scenarios opened by address, the command's one-line error
on the terminal and the page, and the baseline, band and optimiser buttons.

The tests of the page itself are in ``test_ui.py``; these are a module of their own, with
their own server and browser, so that the two halves of the browser tests can run at once
on two test processes.  The figures are checked against ``tdeadrc run --json`` (run from
the saved file, or on the scenario opened), ``gcc`` on the exported C, and the tuner's own
baseline and band functions called directly.
"""

from __future__ import annotations

import math
import re
import shlex
import shutil
import subprocess
import sys
import time
import zipfile

import pytest

from ui_browser import ARTIFACTS, metric, sync_api, text_box, type_value
from ui_browser import browser, out_dir, page  # noqa: F401  (fixtures)
from ui_browser import serve_tuner, wait_server_value
# the page helpers of the main view's tests, with their waits
from test_ui import WAIT_MS, open_page, run_cli, updates, wait_more, wait_updates


@pytest.fixture(scope="module")
def server(out_dir):  # noqa: F811  (the fixture imported above)
    yield from serve_tuner("plant-pendulum", out_dir, controller="LADRC")


# ---- files ----------------------------------------------------------------------------
@pytest.mark.slow
def test_save_then_run_reproduces_the_page(server, page, out_dir):
    open_page(page, server)
    n = updates(page)
    type_value(page, "nlsef.omega_c", "4.5")
    wait_updates(page, n + 1)
    page.get_by_label("save as (in the output folder)").fill("my-design")
    page.get_by_role("button", name="save tuned.toml").click()
    sync_api.expect(page.locator("#action-msg")).to_contain_text("wrote", timeout=30_000)
    saved = out_dir / "my-design.toml"
    assert saved.is_file()
    cli = run_cli(f"tdeadrc run {shlex.quote(str(saved))} --json --controller LADRC")
    assert cli["runs"][0]["metrics"]["itae"] == metric(page, "LADRC", "itae")
    # a name that would leave the output folder is refused
    page.get_by_label("save as (in the output folder)").fill("../escape")
    page.get_by_role("button", name="save tuned.toml").click()
    sync_api.expect(page.locator("#action-msg")).to_contain_text("file name", timeout=30_000)
    assert not (out_dir.parent / "escape.toml").exists()


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_exported_c_compiles(server, page, tmp_path):
    open_page(page, server)
    with page.expect_download(timeout=60_000) as dl:
        page.get_by_role("button", name="export C (download)").click()
    z = tmp_path / "c.zip"
    dl.value.save_as(z)
    with zipfile.ZipFile(z) as f:
        f.extractall(tmp_path)
        names = f.namelist()
    assert {"ctrl.h", "ctrl.c", "ctrl_replay.c"} <= set(names)
    r = subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-c", "ctrl.c", "-o", "ctrl.o"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


# ---- other scenarios, by address -----------------------------------------------------
@pytest.mark.slow
def test_pid_and_smith_scenario_loads(server, page):
    open_page(page, server, "?scenario=fopdt-benchmark&controller=SP-PI")
    sync_api.expect(page.locator("#shown-controller")).to_have_text("SP-PI")
    sync_api.expect(text_box(page, "pid.kp")).to_have_value("5.0")
    sync_api.expect(text_box(page, "smith.time_factor")).to_be_visible()
    cli = run_cli("tdeadrc run fopdt-benchmark --json")
    for run in cli["runs"]:
        assert metric(page, run["controller"], "itae") == run["metrics"]["itae"]


def test_hysteresis_experiment_says_there_is_nothing_to_tune(server, page):
    page.goto(server + "?scenario=paper-fig1")
    sync_api.expect(page.get_by_role("alert")).to_contain_text("no controller to tune")


@pytest.mark.slow
def test_paper_44_loads_with_bode_and_nyquist(server, page):
    open_page(page, server, "?scenario=paper-4.4&controller=TDE-PESO-ADRC")
    cli = run_cli("tdeadrc run paper-4.4 --json")
    for run in cli["runs"]:
        assert metric(page, run["controller"], "itae") == run["metrics"]["itae"]
    sync_api.expect(page.locator("table[aria-label=margins]")).to_be_visible(timeout=WAIT_MS)
    # the analysis in the words of tdeadrc margins, its simulated confirmation a line too
    analysis = page.locator("ul[aria-label=analysis]")
    sync_api.expect(analysis.locator("li").filter(has_text="verdict: ")).to_have_count(1)
    sync_api.expect(analysis.locator("li.confirmation")).to_contain_text(
        re.compile(r"^simulation \(\d+ s runs, nominal \w+\): "), timeout=WAIT_MS)
    assert not re.search(r"[{}]", analysis.inner_text())
    ARTIFACTS.mkdir(exist_ok=True)
    page.wait_for_timeout(500)
    page.screenshot(path=str(ARTIFACTS / "ui-main-paper-4.4.png"), full_page=True)
    # the paper's fhan controller is given by gains: its design knobs are the bandwidths
    # those gains follow from, and doubling the speed halves h1 (actions.design_knobs)
    from tdeadrc.scenario.load import load_scenario
    from tdeadrc.ui.actions import design_knobs

    scn = load_scenario("paper-4.4")
    dk = design_knobs(scn, "TDE-PESO-ADRC")
    h1 = scn.controller("TDE-PESO-ADRC").nlsef.h1
    def six(v: float) -> str:  # a computed value as shown: six significant digits
        short = f"{v:.6g}"
        return repr(v) if float(short) == v else short

    for path, v in (("design.speed", dk.speed), ("design.robustness", dk.ratio)):
        sync_api.expect(text_box(page, path)).to_have_value(six(v))
        sync_api.expect(text_box(page, path)).to_have_attribute("title", repr(v))
    box = text_box(page, "design.speed")
    box.fill(repr(2 * dk.speed))
    box.press("Tab")
    sync_api.expect(text_box(page, "nlsef.h1")).to_have_value(six(h1 / 2), timeout=WAIT_MS)
    sync_api.expect(text_box(page, "nlsef.h1")).to_have_attribute("title", repr(h1 / 2))
    sync_api.expect(box).to_have_value(repr(2 * dk.speed))   # typed: as typed
    sync_api.expect(text_box(page, "design.robustness")).to_have_value(six(dk.ratio))


# ---- the command ------------------------------------------------------------------------
@pytest.mark.slow
def test_cli_bad_scenario_is_one_line_on_the_terminal_and_the_page(tmp_path, browser):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[plant]\nnum = [1.0]\nden = [1.0, 1.0]\n'
                   '[[controllers]]\nstructure = "LADRC"\neso = {b0 = 1.0, omega_o = -3}\n')
    proc = subprocess.Popen([sys.executable, "-m", "tdeadrc.cli", "ui", str(bad), "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    try:
        err = proc.stderr.readline().strip()
        assert err.startswith("tdeadrc ui: error: ") and "omega_o" in err, err
        out = proc.stdout.readline()
        m = re.search(r"at (http://127\.0\.0\.1:\d+/)", out)
        assert m, out
        url = m.group(1)
        ctx = browser.new_context()
        pg = ctx.new_page()
        for _ in range(100):
            try:
                pg.goto(url)
                break
            except sync_api.Error:
                time.sleep(0.2)
        sync_api.expect(pg.get_by_role("alert")).to_have_text(err, timeout=30_000)
        ctx.close()
    finally:
        proc.terminate()
        proc.wait(timeout=30)


#: the texts of the browser's own models that hold the actions' message (what the page's
#: Bokeh document received, whether or not its element shows it)
BROWSER_MESSAGE_MODELS = """() => {
  const out = [];
  for (const d of (window.Bokeh ? window.Bokeh.documents : [])) {
    const models = d._all_models ? d._all_models.values() : d.all_models;
    for (const m of models) {
      const t = m.text;
      if (typeof t === 'string' && t.includes('action-msg')) out.push(t);
    }
  }
  return out;
}"""


def expect_message(msg, text: str) -> None:
    """Wait for the actions' message to say ``text``; when it does not, the failure says
    what the server holds for that message (a lost update shows as the server's newer
    text), what the browser's own model of it holds (received but not shown, or never
    received), the server's open requests and the page's own failures."""
    import panel as pn

    try:
        sync_api.expect(msg).to_contain_text(text, timeout=WAIT_MS)
    except AssertionError as e:
        t = pn.state.cache["tuners"][-1]
        try:
            browser = msg.page.evaluate(BROWSER_MESSAGE_MODELS)
        except Exception as err:  # noqa: BLE001  (the diagnosis must not hide the failure)
            browser = f"unreadable: {err}"
        raise AssertionError(f"{e}\non the server: message {t.action_msg.object!r}, "
                             f"open requests {sorted(t.pending.open)}, failures "
                             f"{t.failures}; in the browser's models: {browser!r}") from None


@pytest.mark.slow
def test_baseline_band_and_optimiser_buttons(server, page):
    open_page(page, server, "?scenario=fopdt-benchmark&controller=LADRC-1")
    msg = page.locator("#action-msg")
    # baseline: a row of its own, its ITAE that of tdeadrc.simulate on the rule's gains
    page.get_by_role("button", name="add baseline").click()
    expect_message(msg, "SIMC PI from FOPDT fit")
    from tdeadrc.ui import actions
    from tdeadrc.ui.session import Design

    ev, _ = actions.baseline(Design("fopdt-benchmark", "LADRC-1"), "SIMC PI")
    assert metric(page, "baseline: baseline-SIMC-PI", "itae") == ev.result.metrics["itae"]
    # band: simulate_batch over 4 variants; the worst-case row is the largest ITAE
    page.get_by_label("band: variants").fill("4")
    page.get_by_label("band: variants").press("Tab")
    wait_server_value("band: variants", 4, WAIT_MS)   # what the button reads
    page.get_by_role("button", name="robustness band").click()
    expect_message(msg, "band of 4 variants")
    band = actions.band(Design("fopdt-benchmark", "LADRC-1"), 20.0, 20.0, 4)
    assert metric(page, "worst of 4 variants", "itae") == band.worst["itae"]
    # optimiser: two generations, then the design is the best point found
    n = updates(page)
    page.get_by_label("optimiser generations").fill("2")
    page.get_by_label("optimiser generations").press("Tab")
    wait_server_value("optimiser generations", 2, WAIT_MS)
    page.get_by_role("button", name="run optimiser").click()
    expect_message(msg, "ITAE")
    wait_more(page, n)
    text = msg.inner_text()
    best = float(re.search(r"ITAE ([0-9.e+-]+)", text).group(1))
    assert math.isclose(metric(page, "LADRC-1", "itae"), best, rel_tol=1e-5)
