"""The tuner's optimiser with constraints, its robustness band and the whole walk-through,
in a real browser (Playwright driving the system's chromium).

The outside references: ``tdeadrc tune`` run with the same arguments (its printed
constraint status, best point, objective and error line), ``tdeadrc run`` on the saved
file, ``gcc`` on the exported C, and :func:`tdeadrc.simulate_batch` on a pendulum whose
plant-gain factor is written into its own equations (not the package's gain mechanism).
"""

from __future__ import annotations

import json
import math
import re
import shlex
import shutil
import subprocess
import time
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

from ui_browser import ARTIFACTS, metric, sync_api, text_box, type_value
from ui_browser import browser, out_dir, page  # noqa: F401  (fixtures)
from ui_browser import cli as _cli
from ui_browser import open_page as _open_page
from ui_browser import serve_tuner
from ui_browser import settle as _settle
from ui_browser import wait_server_value

WAIT_MS = 240_000  # a cold compile and a confirmed margin search on a busy 2-core machine


# ---- fixtures and helpers -----------------------------------------------------------------
@pytest.fixture(scope="module")
def server(out_dir):  # noqa: F811  (the fixture imported above)
    yield from serve_tuner("dc-motor", out_dir, controller="LADRC")


def counter(pg, ident: str) -> int:
    loc = pg.locator(f"#{ident}")
    if loc.count() == 0:
        return 0
    return int(loc.get_attribute(f"data-{ident.removeprefix('ui-')}"))


def open_page(pg, url: str, query: str = "") -> None:
    _open_page(pg, url, query, WAIT_MS)


def wait_counter(pg, ident: str, above: int) -> None:
    deadline = time.monotonic() + WAIT_MS / 1000
    while counter(pg, ident) <= above:
        assert time.monotonic() < deadline, f"{ident} never passed {above}"
        pg.wait_for_timeout(100)


def settle(pg) -> None:
    """Until the page has drawn all the work asked of it (:func:`ui_browser.settle`)."""
    _settle(pg, WAIT_MS)


def set_field(pg, label: str, value) -> None:
    box = pg.get_by_label(label, exact=True)
    box.fill(str(value))
    box.press("Tab")
    wait_server_value(label, value)


def cli(argv: list[str]) -> tuple[int, str, str]:
    """``tdeadrc ARGV`` in this process beside the page (:func:`ui_browser.cli`)."""
    return _cli(argv, WAIT_MS)


def tune_argv(pg, controller: str, require: list[str], gens: int, pop: int, seed: int,
              out: Path) -> list[str]:
    """``tdeadrc tune`` arguments of the search the page runs from its current design: the
    bandwidths ωc and ωo shown on the page, each within a factor 3, and the page's own
    ``--set`` values."""
    line = pg.get_by_label("reproduce this design").input_value().splitlines()[0]
    sets = shlex.split(line)[6:]          # tdeadrc run SOURCE --json --controller NAME ...
    argv = ["tune", "dc-motor", "--controller", controller] + sets
    for path in ("nlsef.omega_c", "eso.omega_o"):
        v = float(text_box(pg, path).get_attribute("title"))   # every digit of the value
        argv += ["--param", f"{path}={v / 3.0!r}:{v * 3.0!r}"]
    argv += ["--popsize", str(pop), "--maxiter", str(gens), "--seed", str(seed)]
    for r in require:
        argv += ["--require", r]
    return argv + ["--quiet", "--out", str(out)]


def run_optimiser(pg, require: str, gens: int, pop: int, seed: int) -> None:
    pg.get_by_label("optimiser constraints", exact=True).fill(require)
    pg.get_by_label("optimiser constraints", exact=True).press("Tab")
    set_field(pg, "optimiser generations", gens)
    set_field(pg, "optimiser population", pop)
    set_field(pg, "optimiser seed", seed)
    pg.get_by_role("button", name="run optimiser").click()
    sync_api.expect(pg.locator("#tune-met, #tune-rejected")).to_be_visible(timeout=WAIT_MS)


# ---- constraints ------------------------------------------------------------------------
@pytest.mark.slow  # end to end in a browser: simulates (and compiles) the page's loops
def test_a_bad_constraint_is_refused_and_a_rejected_design_is_not_applied(server, page,
                                                                         tmp_path):
    """A constraint with an unknown index is refused in the page with the CLI's own
    message, and the optimiser does not start; a search whose best candidate the
    simulation contradicts leaves the design on the page unchanged."""
    open_page(page, server)
    box = page.get_by_label("optimiser constraints", exact=True)
    box.fill("gain_margin_db >= 6\novershot <= 0.2")
    box.press("Tab")
    err = page.locator("#require-error")
    sync_api.expect(err).to_contain_text("unknown index 'overshot'", timeout=30_000)
    code, _, stderr = cli(["tune", "dc-motor", "--controller", "LADRC", "--param",
                           "nlsef.omega_c=5:20", "--require", "gain_margin_db >= 6",
                           "--require", "overshot <= 0.2", "--quiet", "--out",
                           str(tmp_path)])
    assert code == 2
    assert stderr.strip() == "tdeadrc tune: error: " + err.inner_text().strip()
    # refused: the optimiser does not start, and the design is untouched
    n = counter(page, "ui-updates")
    page.get_by_role("button", name="run optimiser").click()
    sync_api.expect(page.locator("#action-msg")).to_contain_text("fix the constraints")
    assert counter(page, "ui-updates") == n
    box.fill("gain_margin_db >= 6")
    box.press("Tab")
    sync_api.expect(err).to_have_count(0)
    # a rejected design is not applied (on the same page: the refused constraint left the
    # design as it was, and a page costs seconds to open)
    settle(page)
    n = counter(page, "ui-updates")
    type_value(page, "nlsef.omega_c", "10")
    wait_counter(page, "ui-updates", n)
    settle(page)
    itae = metric(page, "LADRC", "itae")
    repro = page.get_by_label("reproduce this design").input_value()
    # the best candidate of this search has 6 dB on the linear model, but its simulated
    # loop stops converging at a plant gain below 6 dB: the design is no solution
    req = ["gain_margin_db >= 6"]
    argv = tune_argv(page, "LADRC", req, 2, 5, 0, tmp_path)
    n = counter(page, "ui-updates")
    run_optimiser(page, "\n".join(req), 2, 5, 0)
    rejected = page.locator("#tune-rejected")
    sync_api.expect(rejected).to_be_visible()
    code, _, stderr = cli(argv)
    assert code == 1
    why = stderr.strip().removeprefix("tdeadrc tune: error: ")
    assert why != stderr.strip()
    assert f"rejected design: {why} (the design on the page is unchanged)" in \
        rejected.inner_text()
    assert "the simulation contradicts it" in why
    sync_api.expect(page.locator("[data-constraint]")).to_have_text("rejected")
    # the search is a request of the page's until its outcome and any design it applies
    # are drawn: once nothing is pending, a rejected design would have been drawn already
    settle(page)
    assert counter(page, "ui-updates") == n
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "ui-rejected-dc-motor.png"), full_page=True)
    assert metric(page, "LADRC", "itae") == itae
    assert page.get_by_label("reproduce this design").input_value() == repro


# ---- the walk-through -------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_from_open_page_to_a_tuned_margin_checked_saved_and_exported_design(
        server, page, out_dir, tmp_path):
    """``tdeadrc ui dc-motor`` to a tuned, margin-checked design, saved and exported,
    without the CLI (the CLI is only the reference)."""
    open_page(page, server)
    settle(page)
    # 1. a knob: a faster loop than the recipe's
    n = counter(page, "ui-updates")
    type_value(page, "nlsef.omega_c", "15")
    wait_counter(page, "ui-updates", n)
    settle(page)
    assert "controllers.LADRC.nlsef.omega_c=15.0" in \
        page.get_by_label("reproduce this design").input_value()
    # 2. a short seeded optimisation with a margin constraint
    req = ["gain_margin_db >= 6", "overshoot <= 20"]
    argv = tune_argv(page, "LADRC", req, 2, 5, 0, tmp_path / "tune")
    n, a = counter(page, "ui-updates"), counter(page, "ui-analyses")
    run_optimiser(page, "\n".join(req), 2, 5, 0)
    met = page.locator("#tune-met")
    sync_api.expect(met).to_be_visible()
    # the page offers the same search as a CLI line
    assert shlex.split(page.locator("#tune-cli").inner_text()) == \
        ["tdeadrc"] + argv[:-3]
    code, stdout, stderr = cli(argv)
    assert code == 0, stderr
    line = [ln.strip() for ln in stdout.splitlines() if ln.strip().startswith(
        "constraints met:")]
    assert line == [met.inner_text().strip()]
    assert "gain_margin_db >= 6 (met on the" in line[0] and "confirmed by simulation" in line[0]
    assert "overshoot <= 20 (met on every variant)" in line[0]
    rows = page.locator("table[aria-label='constraint status'] tr td:first-child")
    assert rows.all_inner_texts() == req
    # the tuned point is applied to the page: its knobs and ITAE are the CLI's
    wait_counter(page, "ui-updates", n)
    settle(page)
    best = dict(re.findall(r"^\s+(nlsef\.omega_c|eso\.omega_o)\s+= (\S+)\s", stdout, re.M))
    assert set(best) == {"nlsef.omega_c", "eso.omega_o"}
    for path, v in best.items():   # the value itself, shown to six significant digits
        assert text_box(page, path).get_attribute("title") == v
        assert float(text_box(page, path).input_value()) == float(f"{float(v):.6g}")
    cli_itae = float(re.search(r"^\s+itae: (\S+) \(", stdout, re.M).group(1))
    assert math.isclose(metric(page, "LADRC", "itae"), cli_itae, rel_tol=0, abs_tol=1e-9)
    # 3. the margins of the tuned design, on the page
    wait_counter(page, "ui-analyses", a)
    margins = page.locator("table[aria-label=margins]")
    sync_api.expect(margins).to_be_visible()
    gm = float(margins.locator("td[data-key=gain_margin_db]").inner_text())
    assert gm >= 6.0 - 0.005     # shown to 4 digits
    sync_api.expect(margins.locator("td[data-key=closed_loop_stable]")).to_have_text("True")
    ARTIFACTS.mkdir(exist_ok=True)
    page.wait_for_timeout(500)
    page.screenshot(path=str(ARTIFACTS / "ui-walkthrough-dc-motor.png"), full_page=True)
    # 4. save tuned.toml: tdeadrc run on it reproduces the page
    page.get_by_label("save as (in the output folder)").fill("tuned")
    page.get_by_role("button", name="save tuned.toml").click()
    sync_api.expect(page.locator("#action-msg")).to_contain_text("wrote", timeout=60_000)
    saved = out_dir / "tuned.toml"
    assert saved.is_file()
    code, stdout, stderr = cli(["run", str(saved), "--json", "--controller", "LADRC"])
    assert code == 0, stderr
    run = json.loads(stdout)["runs"][0]
    assert run["status"] == "converged"
    assert math.isclose(run["metrics"]["itae"], metric(page, "LADRC", "itae"), rel_tol=0,
                        abs_tol=1e-9)
    # 5. export C: it compiles warning-free
    with page.expect_download(timeout=120_000) as dl:
        page.get_by_role("button", name="export C (download)").click()
    z = tmp_path / "c.zip"
    dl.value.save_as(z)
    with zipfile.ZipFile(z) as f:
        f.extractall(tmp_path / "c")
    sources = sorted(p.name for p in (tmp_path / "c").glob("*.c"))
    assert "ctrl.c" in sources
    for src in sources:
        r = subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-c", src, "-o",
                            src[:-2] + ".o"], cwd=tmp_path / "c", capture_output=True,
                           text=True)
        assert r.returncode == 0, r.stderr


# ---- robustness band on a nonlinear plant -------------------------------------------------
def _pendulum_with_gain_parameter():
    """plant-pendulum with the plant-gain factor written into its equation: the torque
    term ``u/(m l^2)`` becomes ``kg*u/(m l^2)`` with a parameter ``kg``."""
    import tdeadrc

    text = Path(tdeadrc.__file__).parent / "scenario" / "shipped" / "plant-pendulum.toml"
    data = tomllib.loads(text.read_text())
    f = data["plant"]["f"]
    assert f[1].endswith("+ u/(m*l^2)")
    f[1] = f[1].replace("+ u/(m*l^2)", "+ kg*u/(m*l^2)")
    data["plant"]["params"]["kg"] = 1.0
    return tdeadrc.load_scenario(data)


def compiled_signatures() -> int:
    from numba.core.dispatcher import Dispatcher

    return sum(len(d.overloads) for d in list(Dispatcher._memo.values()))


@pytest.mark.slow
def test_pendulum_band_varies_delay_and_gain(server, page):
    import tdeadrc

    open_page(page, server, "?scenario=plant-pendulum&controller=LADRC")
    settle(page)
    set_field(page, "band: delay ± %", 10)
    set_field(page, "band: gain ± %", 30)
    set_field(page, "band: variants", 9)
    msg = page.locator("#action-msg")
    page.get_by_role("button", name="robustness band").click()
    sync_api.expect(msg).to_contain_text("band of 9 variants", timeout=WAIT_MS)
    assert "plant-gain factor × 0.7…1.3" in msg.inner_text()
    worst = metric(page, "worst of 9 variants", "itae")
    # reference: the batch over the same 3 x 3 variants of a pendulum whose gain factor is
    # a parameter of its own equation
    scn = _pendulum_with_gain_parameter()
    delays = [round(0.02 * a / 0.001) * 0.001 for a in (0.9, 1.0, 1.1)]
    gains = [0.7, 1.0, 1.3]
    grid = [(d, k) for d in delays for k in gains]
    from tdeadrc.ui.session import COMPUTE_LOCK

    with COMPUTE_LOCK:
        ref = tdeadrc.simulate_batch(scn, {"plant.input_delay": [d for d, _ in grid],
                                           "plant.params.kg": [k for _, k in grid]},
                                     controller="LADRC")
    itae = ref.metric("itae")
    assert ref.converged.all()
    assert math.isclose(worst, float(itae.max()), rel_tol=1e-9)
    # the worst case is not the nominal gain: the gain was varied
    assert grid[int(np.argmax(itae))][1] != 1.0
    # the worst case's metrics are shown in the table, each the largest over the variants
    for key in ("iae", "overshoot"):
        assert math.isclose(metric(page, "worst of 9 variants", key),
                            float(np.nanmax(ref.metric(key))), rel_tol=1e-9, abs_tol=1e-12)
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "ui-band-plant-pendulum.png"), full_page=True)
    # another gain range compiles nothing: the factor is a run-time number
    before = compiled_signatures()
    set_field(page, "band: gain ± %", 15)
    page.get_by_role("button", name="robustness band").click()
    sync_api.expect(msg).to_contain_text("gain factor × 0.85…1.15", timeout=WAIT_MS)
    assert compiled_signatures() == before
