"""What the tuner's browser tests share: the system's chromium driven by Playwright, a tuner
server in this process, a tab per test, and the command line run beside the page.

The fixtures are imported by the test modules (``from ui_browser import browser, page,
out_dir``); each module gets its own server, browser and output folder (module scope), so a
module's tests see one tuner server and open their own tabs, each with a tuner of its own.
"""

from __future__ import annotations

import io
import shutil
import socket
import tempfile
import time
from collections.abc import Iterator
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from urllib.parse import urlparse

import pytest

pn = pytest.importorskip("panel", reason="the tuner needs the extra tdeadrc[ui]")
sync_api = pytest.importorskip("playwright.sync_api")

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ARTIFACTS = Path(__file__).resolve().parent / "artifacts"

if not Path(CHROMIUM).exists():  # pragma: no cover
    pytest.fail(f"chromium is not installed ({CHROMIUM}); .ci/run installs it", pytrace=False)


@pytest.fixture(scope="module")
def out_dir():
    """The tuner server's output folder (saves and exports), removed afterwards."""
    d = Path(tempfile.mkdtemp(prefix="tuner-out-"))
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        yield b
        b.close()


@pytest.fixture
def page(browser):
    """A tab of its own (its own browser context: no state shared with other tests)."""
    ctx = browser.new_context(viewport={"width": 1500, "height": 1900}, accept_downloads=True)
    pg = ctx.new_page()
    yield pg
    ctx.close()


def serve_tuner(source: str, out_dir: Path, **kwargs) -> Iterator[str]:
    """The body of a module's ``server`` fixture: the tuner of ``source`` served from a
    thread of this process (so that its compiled loops can be inspected); yields its URL
    once the port listens and stops the server afterwards."""
    from tdeadrc.ui.server import serve

    srv, url = serve(source, threaded=True, out_dir=out_dir, **kwargs)
    u = urlparse(url)
    deadline = time.time() + 60
    while True:  # listening (a GET would start a tuner session of its own)
        try:
            socket.create_connection((u.hostname, u.port), timeout=5).close()
            break
        except OSError:
            if time.time() > deadline:
                raise
            time.sleep(0.2)
    yield url
    srv.stop()


def open_page(pg, url: str, query: str = "", wait_ms: int = 240_000) -> None:
    pg.goto(url + query)
    pg.locator("#ui-updates").wait_for(timeout=wait_ms)


def settle(pg, wait_ms: int = 240_000) -> None:
    """Wait until the page has drawn all the work asked of it: every request the server
    received (changes, picks, buttons) and every knob edit the browser sent
    (``window.tdeadrcIdle()``, :mod:`tdeadrc.ui.progress`); no quiet-spell guess."""
    pg.wait_for_function("() => window.tdeadrcIdle !== undefined && window.tdeadrcIdle()",
                         timeout=wait_ms, polling=50)


def server_widget(label: str):
    """The Panel widget labelled ``label`` of the newest tab's tuner (its own or its
    optimiser's controls), as the server holds it."""
    tuner = pn.state.cache["tuners"][-1]
    for owner in (tuner, tuner.optimiser):
        for w in vars(owner).values():
            if isinstance(w, pn.widgets.Widget) and w.name == label:
                return w
    raise LookupError(f"no widget labelled {label!r}")


def wait_server_value(label: str, value, wait_ms: int = 240_000) -> None:
    """Wait until the server holds ``value`` in the widget labelled ``label`` (a value typed
    in the browser reaches the server once the box is left): the signal a button that
    reads it waits for, instead of a pause."""
    w = server_widget(label)
    deadline = time.monotonic() + wait_ms / 1000
    while w.value != type(w.value)(value):
        assert time.monotonic() < deadline, f"{label} never reached {value!r} ({w.value!r})"
        time.sleep(0.02)


def metric(pg, controller: str, key: str) -> float | None:
    """The full-precision value behind a table cell (``None``: undefined, shown as —)."""
    cell = pg.locator(f'tr[data-controller="{controller}"] td[data-key="{key}"]').first
    v = cell.get_attribute("data-value")
    return None if v == "" else float(v)


def text_box(pg, path: str):
    """The typed-value box of a field, by its accessible name (the field path)."""
    return pg.get_by_role("textbox", name=path, exact=True)


def type_value(pg, path: str, text: str) -> None:
    """Type ``text`` into a field's box and commit it with Enter, as a user does (the
    page's ``change`` event; the wait for what follows is the caller's)."""
    box = text_box(pg, path)
    box.fill(text)
    box.press("Enter")


def cli(argv: list[str], wait_ms: int = 240_000) -> tuple[int, str, str]:
    """``tdeadrc ARGV`` in this process, while the page's computations are held off (as a
    CLI process of its own would run: the numerical libraries under the analysis are not
    safe from two threads of one process at once); ``(exit status, stdout, stderr)``."""
    from tdeadrc.cli.main import main
    from tdeadrc.ui.session import COMPUTE_LOCK

    out, err = io.StringIO(), io.StringIO()
    assert COMPUTE_LOCK.acquire(timeout=wait_ms / 1000), "the page's computation never ended"
    try:
        with redirect_stdout(out), redirect_stderr(err):
            code = main(argv)
    finally:
        COMPUTE_LOCK.release()
    return code, out.getvalue(), err.getvalue()
