"""Speed of the tuner page, measured in the browser (Playwright on the system chromium).

* change → redraw: a typed value is committed in the page (its ``change`` event) and the
  clock runs, in the page, until the update counter the page redraws with the plots and the
  table has moved (stage 1), until the chosen model's margins are drawn (stage 2, the
  first step of ``analysis_stages``, computed beside the simulation and drawn after the
  plots) and until the complete analysis (paper-style numbers, simulated confirmation) is
  drawn (stage 3); stages 1 and 2 are timed twice: when the page's document holds the
  new numbers (the animation frame in which they are first seen, before that frame's
  painting) and when they are on the screen (a task queued from that frame, which runs
  once the frame is rendered: Bokeh's canvases painted, style, layout and the hand-over to
  the compositor); the second is the figure a user sees; median and 95th percentile over
  ``--repeat`` changes for paper-4.4
  TDE-PESO-ADRC (40 s at 1 ms) and plant-pendulum LADRC; each stage's wall time is split at
  the last message the browser received before it showed (server and network, then the
  browser's own work);
* rapid moves: ``--burst`` slider moves 10 ms apart; how many redraws they cost and whether
  the last one is what is shown (stale work is dropped, not queued);
* a robustness band of 50 variants: click to message, timed in the page, beside the batch's
  own time and the same click driven by Playwright from here;
* opening a page with a warm compile cache (navigation to first table, and to margins).

* processor time (``--cpu N``): what the server and each browser process spend on one
  change until its margins are painted, and the floor that puts under the painted time
  on this machine's cores.

    python benchmarks/bench_ui.py [--repeat 30] [--burst 20] [--band-repeat 5] [--case NAME]
        [--after-plots] [--open-repeat N] [--cpu N]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import time

import panel as pn
from playwright.sync_api import sync_playwright

from tdeadrc.ui.server import serve

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
CASES = [("paper-4.4", "TDE-PESO-ADRC", "nlsef.c", 0.7645),
         ("plant-pendulum", "LADRC", "nlsef.omega_c", 4.0)]

# finds an element by id through the open shadow roots Panel renders into
FIND = """
// when the page's websocket last received a message and how many bytes (the server's
// answer reaches the browser here; what follows is the browser's own work)
window.__msgs = [];
const __WS = window.WebSocket;
window.WebSocket = class extends __WS {
  constructor(...args) {
    super(...args);
    this.addEventListener('message', (e) => {
      const n = typeof e.data === 'string' ? e.data.length : (e.data.byteLength || e.data.size || 0);
      window.__msgs.push([performance.now(), n]);
    });
  }
};
// the root each id was last found in is looked in first: the clock polls every animation
// frame, and a walk through every shadow root each time took the page's own main thread
// (over 100 ms per change on a busy machine, delaying the messages it measures)
window.__roots = {};
window.__deep = (id) => {
  const known = window.__roots[id];
  if (known && known.host && known.host.isConnected) {
    const hit = known.getElementById(id);
    if (hit) return hit;
  }
  const walk = (root) => {
    const hit = root.getElementById ? root.getElementById(id) : root.querySelector('#' + id);
    if (hit) { window.__roots[id] = root; return hit; }
    for (const el of root.querySelectorAll('*')) {
      if (el.shadowRoot) { const f = walk(el.shadowRoot); if (f) return f; }
    }
    return null;
  };
  return walk(document);
};
// when the page first showed its metrics table, its first knob and its margins, from the start of the
// navigation [ms], polled every animation frame (Panel shows an HTML pane once its styles
// have loaded, so the element has to be visible, not only present)
window.__shown = {};
(function poll() {
  const find = (root, sel) => {
    const hit = root.querySelector(sel);
    if (hit) return hit;
    for (const el of root.querySelectorAll('*')) {
      if (el.shadowRoot) { const f = find(el.shadowRoot, sel); if (f) return f; }
    }
    return null;
  };
  for (const [key, sel] of [['table', 'table[aria-label=metrics] tbody tr'],
                            ['controls', 'input.knob-text'],
                            ['margins', 'table[aria-label=margins]']]) {
    if (window.__shown[key] === undefined && document.body) {
      const hit = find(document, sel);
      if (hit && hit.checkVisibility({visibilityProperty: true})) window.__shown[key] = performance.now();
    }
  }
  if (Object.keys(window.__shown).length < 3) requestAnimationFrame(poll);
})();
// an element's counter attribute (-1 while the element is not there)
window.__count = (id, attr) => { const e = window.__deep(id); return e ? +e.getAttribute(attr) : -1; };
window.__box = (label) => {
  const walk = (root) => {
    for (const el of root.querySelectorAll('input')) if (el.getAttribute('aria-label') === label) return el;
    for (const el of root.querySelectorAll('*')) {
      if (el.shadowRoot) { const f = walk(el.shadowRoot); if (f) return f; }
    }
    return null;
  };
  return walk(document);
};
"""

CHANGE = """
async ([label, value, upto]) => {
  const count = window.__count;
  const u0 = count('ui-updates', 'data-updates'), a0 = count('ui-analyses', 'data-analyses');
  const p0 = count('ui-analyses', 'data-partial');
  window.__a0 = a0;
  const box = window.__box(label);
  window.__msgs = [];
  const t0 = performance.now();
  box.value = String(value);
  box.dispatchEvent(new Event('change'));
  let t1 = null, t2 = null, t3 = null, p1 = null, p2 = null;
  // a task queued from an animation frame runs once that frame's rendering is done: the
  // frame's own callbacks (Bokeh paints its canvases in them), style, layout, paint and
  // the hand-over to the compositor; its time is when the change is on the screen
  const painted = (set) => setTimeout(() => set(performance.now()), 0);
  // upto = 'margins': return once the margins are painted (the complete analysis follows)
  while (((upto !== 'margins' && t3 === null) || p1 === null || p2 === null)
         && performance.now() - t0 < 60000) {
    await new Promise(requestAnimationFrame);
    const now = performance.now();
    if (t1 === null && count('ui-updates', 'data-updates') > u0) {
      t1 = now;
      painted((t) => { p1 = t; });
      // the last message before the plots showed: the plots' update
      const before = window.__msgs.filter(m => m[0] <= now);
      window.__plotmsg = before.length ? [before[before.length - 1][0] - t0, before.reduce((a, m) => a + m[1], 0)] : [NaN, 0];
    }
    const margins = () => {
      // the last message before the margins showed: the margins' update
      const before = window.__msgs.filter(m => m[0] <= now);
      window.__marginmsg = before.length ? before[before.length - 1][0] - t0 : NaN;
    };
    if (t2 === null && count('ui-analyses', 'data-partial') > p0) {
      t2 = now; margins(); painted((t) => { p2 = t; });
    }
    if (t3 === null && count('ui-analyses', 'data-analyses') > a0) {
      t3 = now;
      if (t2 === null) { t2 = now; margins(); painted((t) => { p2 = t; }); }
    }
  }
  return [t1 - t0, t2 - t0, t3 - t0, window.__plotmsg[0], window.__plotmsg[1],
          window.__marginmsg, p1 - t0, p2 - t0];
}
"""

# after CHANGE with upto = 'margins': wait for that change's complete analysis
COMPLETE = """
async () => {
  const t0 = performance.now();
  while (window.__count('ui-analyses', 'data-analyses') <= window.__a0
         && performance.now() - t0 < 60000) await new Promise(r => setTimeout(r, 20));
}
"""

BURST = """
async ([label, n, pause]) => {
  const count = () => window.__count('ui-updates', 'data-updates');
  const u0 = count();
  const range = window.__box(label + ' slider');
  let last = null;
  for (let i = 0; i < n; i++) {
    range.value = String(300 + 20 * i);
    range.dispatchEvent(new Event('input'));
    last = window.__box(label).value;
    await new Promise(r => setTimeout(r, pause));
  }
  const t0 = performance.now();
  let quiet = performance.now(), seen = count();
  while (performance.now() - quiet < 2500 && performance.now() - t0 < 60000) {
    await new Promise(r => setTimeout(r, 50));
    if (count() !== seen) { seen = count(); quiet = performance.now(); }
  }
  return [seen - u0, last];
}
"""

# a click on the band button, timed in the page: from the click to the band's message shown
# (a Playwright click and wait from this process add their own round trips to the browser)
BAND = """
async () => {
  const find = (root) => {
    for (const el of root.querySelectorAll('button')) if (el.textContent.trim() === 'robustness band') return el;
    for (const el of root.querySelectorAll('*')) if (el.shadowRoot) { const f = find(el.shadowRoot); if (f) return f; }
    return null;
  };
  const btn = find(document);
  const t0 = performance.now();
  btn.click();
  let tw = null, td = null;
  while (td === null && performance.now() - t0 < 300000) {
    await new Promise(requestAnimationFrame);
    const m = window.__deep('action-msg');
    const txt = m ? m.textContent : '';
    if (tw === null && txt.startsWith('working')) tw = performance.now() - t0;
    if (tw !== null && txt.startsWith('band of')) td = performance.now() - t0;
  }
  return [tw, td];
}
"""


_HZ = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _kind(cmdline: bytes) -> str:
    """What a process below this one is: the browser's own processes by ``--type``."""
    if b"--type=renderer" in cmdline:
        return "renderer"
    if b"--type=gpu" in cmdline:
        return "gpu"
    if b"--type=" in cmdline:
        return "other browser"
    return "browser" if b"chrom" in cmdline else "driver"


def process_cpu() -> dict[str, float]:
    """Processor time so far [s] (user + system, all threads) of this process (the
    tuner's server runs here, beside Playwright's client) and, summed by kind, of the
    processes started below it: Playwright's driver and the browser's processes, a
    renderer's main thread (where BokehJS runs, one task after another) apart from its
    other threads ("renderer": compositor, raster, ...).  Linux ``/proc``; a process that
    ended in between is not counted."""
    procs: dict[int, tuple[int, float, bytes]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            with open(f"/proc/{d}/cmdline", "rb") as f:
                cmd = f.read()
        except OSError:
            continue
        procs[int(d)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / _HZ, cmd)
    kids: dict[int, list[int]] = {}
    for pid, (ppid, _, _) in procs.items():
        kids.setdefault(ppid, []).append(pid)
    me = os.getpid()
    out = {"server": procs[me][1] if me in procs else time.process_time()}
    todo = [me]
    while todo:
        for c in kids.get(todo.pop(), []):
            k = _kind(procs[c][2])
            out[k] = out.get(k, 0.0) + procs[c][1]
            todo.append(c)
            if k == "renderer":   # its main thread (the task whose id is the process's)
                try:
                    with open(f"/proc/{c}/task/{c}/stat") as f:
                        t = f.read().rsplit(")", 1)[1].split()
                    main = (int(t[11]) + int(t[12])) / _HZ
                    out["renderer main thread"] = out.get("renderer main thread", 0.0) + main
                    out[k] -= main
                except OSError:
                    pass
    return out


def cpu_per_change(pg, field: str, v0: float, n: int) -> str:
    """``n`` changes, each with the processor time every process used from the change
    until the margins were painted (the complete analysis, which follows, is waited
    for before the next change and not counted); a report of the means per change.

    On ``os.cpu_count()`` cores no schedule can paint the margins sooner than all that
    work divided by the cores: the report gives that floor next to the painted times.
    """
    rows, painted = [], []
    for i in range(n):
        value = v0 * (0.9 + 0.2 * (i % 7) / 6)
        c0 = process_cpu()
        r = pg.evaluate(CHANGE, [field, f"{value:.6g}", "margins"])
        c1 = process_cpu()
        pg.evaluate(COMPLETE)
        rows.append({k: 1e3 * (c1[k] - c0.get(k, 0.0)) for k in c1})
        painted.append((r[6], r[7]))
    # means: the kernel counts processor time in ticks of 10 ms, a mean over the changes
    # resolves it, a median of ticks would not
    mean = {k: sum(r.get(k, 0.0) for r in rows) / n for k in {k for r in rows for k in r}}
    kinds = sorted(mean, key=lambda k: -mean[k])
    total = sum(mean.values())
    cores = os.cpu_count() or 1
    med = statistics.median
    return (f"  processor time from a change to its margins painted (mean of {n} changes): "
            + ", ".join(f"{k} {mean[k]:.0f} ms" for k in kinds)
            + f"; all {total:.0f} ms, so at least {total / cores:.0f} ms on {cores} cores; "
            f"painted: plots median {med(p[0] for p in painted):.0f} ms (mean "
            f"{statistics.mean(p[0] for p in painted):.0f}), margins median "
            f"{med(p[1] for p in painted):.0f} ms (mean "
            f"{statistics.mean(p[1] for p in painted):.0f})")


def pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def open_page(ctx, url: str):
    pg = ctx.new_page()
    pg.add_init_script(FIND)
    t0 = time.perf_counter()
    pg.goto(url)
    pg.locator("#ui-updates").wait_for(timeout=300_000)
    t1 = time.perf_counter()
    pg.locator("#ui-analyses").wait_for(state="attached", timeout=300_000)
    t2 = time.perf_counter()
    # the changes start once the page has drawn all it was asked (the first results'
    # complete analysis too); a page without that signal gets a quiet second instead
    pg.wait_for_function("() => window.tdeadrcIdle === undefined || window.tdeadrcIdle()",
                         timeout=300_000, polling=50)
    pg.wait_for_timeout(1000 if pg.evaluate("() => window.tdeadrcIdle === undefined") else 0)
    nav = pg.evaluate("""() => { const n = performance.getEntriesByType('navigation')[0];
        return [n.responseStart, n.responseEnd, n.domContentLoadedEventEnd, n.loadEventEnd,
                window.__shown.table, window.__shown.margins, window.__shown.controls]; }""")
    pg.open_breakdown = (f"first byte of the page (the server built the document) "
                         f"{nav[0] / 1e3:.2f} s, page received {nav[1] / 1e3:.2f} s, "
                         f"scripts parsed {nav[2] / 1e3:.2f} s, load event {nav[3] / 1e3:.2f} s, "
                         f"table shown {nav[4] / 1e3:.2f} s, field knobs shown "
                         f"{nav[6] / 1e3:.2f} s, margins shown {nav[5] / 1e3:.2f} s "
                         "(from the start of the navigation, in the page)")
    pg.open_in_page = (nav[4] / 1e3, nav[5] / 1e3, nav[6] / 1e3)
    return pg, t1 - t0, t2 - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--burst", type=int, default=20)
    ap.add_argument("--band-repeat", type=int, default=5,
                    help="band clicks timed in the page (paper-4.4)")
    ap.add_argument("--case", choices=[c[0] for c in CASES], action="append",
                    help="only these scenarios (default: all)")
    ap.add_argument("--after-plots", action="store_true",
                    help="start each change's analysis once its plots are sent, not beside "
                         "its simulation (tdeadrc.ui.page.ANALYSE_BESIDE_SIMULATION)")
    ap.add_argument("--open-repeat", type=int, default=0,
                    help="only page opens: this many per scenario (warm cache), alternating "
                         "the first results sent with the page and sent once it is shown "
                         "(tdeadrc.ui.page.FIRST_RESULTS_WAIT_S)")
    ap.add_argument("--verbose", action="store_true", help="each page open's timeline")
    ap.add_argument("--cpu", type=int, default=0,
                    help="only this many changes per scenario, with the processor time of "
                         "the server and of each browser process up to the margins painted")
    a = ap.parse_args()
    if a.after_plots:
        from tdeadrc.ui import page

        page.ANALYSE_BESIDE_SIMULATION = False
    print("load average (1, 5, 15 min) at the start: %.1f %.1f %.1f" % os.getloadavg())
    srv, url = serve("plant-pendulum", threaded=True, out_dir=".")
    time.sleep(1.0)
    exe = shutil.which("chromium") or "/usr/bin/chromium"
    try:
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path=exe, args=ARGS, headless=True)
            ctx = b.new_context(viewport={"width": 1500, "height": 1900})
            for scen, ctrl, field, v0 in CASES:
                if a.case and scen not in a.case:
                    continue
                q = f"{url}?scenario={scen}&controller={ctrl}"
                pg, _, _ = open_page(ctx, q)          # warms the compile cache
                pg.close()
                if a.open_repeat:
                    from tdeadrc.ui import page as page_module

                    wait = page_module.FIRST_RESULTS_WAIT_S
                    got: dict[str, list] = {}
                    for i in range(2 * a.open_repeat):
                        mode = ("with the page", "once shown")[i % 2]
                        page_module.FIRST_RESULTS_WAIT_S = wait if i % 2 == 0 else 0.0
                        pg, t_table, t_margins = open_page(ctx, q)
                        got.setdefault(mode, []).append(pg.open_in_page)
                        if a.verbose:
                            made = pn.state.cache["tuners"][-1]
                            print(f"  {mode}: {pg.open_breakdown}; on the server: " + ", ".join(
                                f"{k} {v:.2f} s" for k, v in made.opened_s.items()))
                        pg.close()
                    page_module.FIRST_RESULTS_WAIT_S = wait
                    for mode, xs in got.items():
                        print(f"{scen} / {ctrl}: page open, first results sent {mode}: table "
                              f"shown median {statistics.median(x[0] for x in xs):.2f} s "
                              f"(max {max(x[0] for x in xs):.2f}), field knobs "
                              f"{statistics.median(x[2] for x in xs):.2f} s, margins "
                              f"{statistics.median(x[1] for x in xs):.2f} s, over {len(xs)} "
                              "opens (in the page, from the start of the navigation)")
                    continue
                if a.cpu:
                    pg, _, _ = open_page(ctx, q)
                    for i in range(3):   # the first changes of a page are not typical
                        pg.evaluate(CHANGE, [field, f"{v0 * (0.95 + 0.01 * i):.6g}"])
                    print(f"{scen} / {ctrl}:")
                    print(cpu_per_change(pg, field, v0, a.cpu))
                    pg.close()
                    continue
                pg, t_table, t_margins = open_page(ctx, q)
                print(f"{scen} / {ctrl}: page open (warm cache) {t_table:.2f} s to the "
                      f"table, {t_margins:.2f} s to the margins")
                print(f"  page open breakdown: {pg.open_breakdown}")
                made = pn.state.cache["tuners"][-1]
                print("  on the server, from the page's making: " + ", ".join(
                    f"{k} {v:.2f} s" for k, v in made.opened_s.items()))
                s1, s2, s3, s1d, s2d = [], [], [], [], []
                server: dict[str, list[float]] = {}
                tuner = pn.state.cache["tuners"][-1]   # the server runs in this process
                for i in range(a.repeat):
                    value = v0 * (0.9 + 0.2 * (i % 7) / 6)
                    c0 = time.process_time()
                    d1, d2, d3, dm, nbytes, dg, q1, q2 = pg.evaluate(
                        CHANGE, [field, f"{value:.6g}"])
                    for k, v in (("browser wall: change -> last message before plots", dm),
                                 ("browser wall: that message -> plots shown", d1 - dm),
                                 ("browser wall: change -> last message before margins", dg),
                                 ("browser wall: that message -> margins shown", d2 - dg)):
                        server.setdefault(k, []).append(v)
                    server.setdefault("kB received up to the plots", []).append(nbytes / 1e3)
                    s1.append(q1)
                    s2.append(q2)
                    s3.append(d3)
                    s1d.append(d1)
                    s2d.append(d2)
                    ev = tuner.current[ctrl]
                    for k, v in (("server process CPU, whole change", time.process_time() - c0),
                                 ("CPU simulate", ev.cpu_s),
                                 ("wall simulate", ev.elapsed_s),
                                 ("wall edit received -> plots changed", tuner.last_latency_s),
                                 ("wall edit received -> margins sent",
                                  getattr(tuner, "margins_latency_s", None) or float("nan")),
                                 ("CPU plots: change document", tuner.ui_times["plots"][0]),
                                 ("CPU plots: serialise", tuner.ui_times["plots"][1]),
                                 ("CPU analysis step 1 (margins)", tuner.analysis_s.get(
                                     "margins", float("nan"))),
                                 ("CPU analysis step 2 (rest)", tuner.analysis_s["analysis"]),
                                 ("CPU margins: change + serialise", sum(tuner.ui_times.get(
                                     "margins", (float("nan"), 0)))),
                                 ("CPU complete: change + serialise",
                                  sum(tuner.ui_times["analysis"]))):
                        server.setdefault(k, []).append(1e3 * v)
                for what, xs in (("plots and table painted", s1),
                                 ("margins of the chosen model painted", s2),
                                 ("plots and table in the document", s1d),
                                 ("margins of the chosen model in the document", s2d),
                                 ("complete analysis (confirmed) in the document", s3)):
                    print(f"  change -> {what}: median {statistics.median(xs):.0f} ms, "
                          f"95th percentile {pct(xs, 0.95):.0f} ms"
                          + (f" ({a.repeat} changes)" if xs is s1 else ""))
                if a.verbose:
                    for k in ("browser wall: change -> last message before plots",
                              "browser wall: that message -> plots shown",
                              "wall edit received -> plots changed"):
                        print(f"  {k}, each change [ms]: " + " ".join(
                            f"{v:.0f}" for v in server[k]))
                    print("  change -> plots, each change [ms]: " + " ".join(
                        f"{v:.0f}" for v in s1))
                print("  breakdown (medians; CPU: processor time of the thread on the server; "
                      "wall: clocks, waits included): " + "; ".join(
                    f"{k} {statistics.median(v):.1f}" + ("" if k.startswith("kB") else " ms")
                    for k, v in server.items()))
                n, last = pg.evaluate(BURST, [field, a.burst, 10])
                shown = pg.evaluate("(l) => window.__box(l).value", field)
                print(f"  {a.burst} slider moves 10 ms apart: {n} redraws; last value "
                      f"{last} shown: {shown == last}")
                if scen == "paper-4.4":
                    pg.get_by_label("band: variants").fill("50")
                    pg.get_by_label("band: variants").press("Enter")
                    pg.wait_for_timeout(300)
                    msg = pg.locator("#action-msg")
                    times, batch, outside, driven = [], [], [], []
                    for _ in range(a.band_repeat):
                        _, td = pg.evaluate(BAND)
                        times.append(td / 1e3)
                        batch.append(tuner.band.elapsed_s)
                        outside.append(td / 1e3 - tuner.band.elapsed_s)
                    for _ in range(3):   # as a test drives it: Playwright's click and waits
                        t0 = time.perf_counter()
                        pg.get_by_role("button", name="robustness band").click()
                        msg.filter(has_text="working").wait_for(timeout=60_000)
                        msg.filter(has_text="band of").wait_for(timeout=300_000)
                        driven.append(time.perf_counter() - t0)
                    print("  band of 50 variants, click to message in the page: "
                          + ", ".join(f"{t:.2f} s" for t in times)
                          + " (the first compiles the batch loop if cold); batch "
                          + ", ".join(f"{1e3 * t:.0f}" for t in batch) + " ms; the rest "
                          + "(click to server, variants, envelope, drawing) "
                          + ", ".join(f"{1e3 * t:.0f}" for t in outside) + " ms")
                    print("  the same driven from here (Playwright click, then waits for "
                          "'working' and for the message; their round trips included): "
                          + ", ".join(f"{t:.2f} s" for t in driven) + f"; {msg.inner_text()}")
                pg.close()
            b.close()
        print("load average (1, 5, 15 min) at the end: %.1f %.1f %.1f" % os.getloadavg())
    finally:
        srv.stop()


if __name__ == "__main__":
    main()
