"""The tuner page: controls, live plots, metrics, margins and actions, in Panel.

One :class:`Tuner` per browser tab (nothing is shared but the compiled loops).  Work is
done off the event loop by :class:`~tdeadrc.ui.worker.NewestWorker` threads, so rapid
slider moves never queue up stale simulations: the time plots and the table are drawn as
soon as the simulation is done; the margins, computed beside the simulation, follow in two
steps (the chosen model's, then the complete analysis), unless a newer change has arrived
meanwhile.  Each update reaches
the browser as one message.  The module is long because the page's layout, its event
handlers and its drawing share one tab's state; the parts without that state live in
``session``, ``plots``, ``knobwidget``, ``worker``, ``progress`` and ``actions``.

No analysis or simulation is done here: :class:`tdeadrc.ui.session.Design` calls the
package's public functions, and :mod:`tdeadrc.ui.actions` the baseline rules, the batch,
the tuner and the exporters.
"""

from __future__ import annotations

import html
import io
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any, Callable

import panel as pn

from ..scenario.config import ConfigError
from . import actions
from .knobs import Knob, parse_number, shown
from .knobwidget import KnobWidget
from .optimiser import OptimiserControls
from .plots import PAGE_CSS, CanvasStyle, FrequencyPlots, TimePlots
from .progress import RESEND_MS, Pending, Progress
from .session import Analysis, Design, Evaluation, format_metric, metric_keys
from .worker import NewestWorker as _Worker

#: the sections below the table are sent this long after the first results [ms], so that
#: the browser paints the main view before it builds them (on a busy machine it takes the
#: browser over a second to apply the first results; sent sooner, the frequency plots and
#: the buttons queued behind them and the main view showed seconds later)
REST_DELAY_MS = 1000

#: the page waits at most this long for its first results, simulated while it is made,
#: to send them with it [s] (a warm compile cache takes a fraction of it; a cold one sends
#: the page at once and the results once they are computed)
FIRST_RESULTS_WAIT_S = 2.0

#: the frequency plots, the margins and the buttons are added this long after the browser
#: has shown a page that came with its first results [ms]
REST_DELAY_SHOWN_MS = 0

#: a change's analysis starts beside its simulation (True), or once its plots are on their
#: way (False: the analysis then never competes with the simulation and the plots for the
#: interpreter lock, and the margins come later by the simulation's and the plots' time);
#: benchmarks/bench_ui.py --after-plots measures the other order
ANALYSE_BESIDE_SIMULATION = True

#: the complete analysis (paper-style numbers, simulated confirmation) waits at most this
#: long for the browser to say it has painted the chosen model's margins [s] (a tab in
#: the background paints nothing)
PAINT_WAIT_S = 2.0

#: fixed sizes of the elements redrawn on every change [px] (see :meth:`Tuner._build`)
BADGE_WIDTH = 340
MARGINS_HEIGHT = 720

#: errors whose message is meant for the user (shown as they are)
USER_ERRORS = (ConfigError, ValueError, KeyError, OSError, actions.ActionError)


def _message(e: BaseException) -> str:
    text = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
    return " ".join(str(text).split())


class Tuner:
    """The page for one scenario (see the module docstring).

    Parameters
    ----------
    source : str, Path, mapping or Scenario
        What :func:`tdeadrc.load_scenario` accepts.
    out_dir : path
        Folder that saves and exports go into (and nowhere else).
    controller : str, optional
        Controller shown first.
    error_line : callable, optional
        Formats a load error as the CLI prints it (``tdeadrc ui: error: ...``).
    """

    # the server's event loop and its thread (None outside a server): see _ui
    _loop = None
    _loop_thread = None

    def __init__(self, source: Any, out_dir: str | Path = ".", controller: str | None = None,
                 error_line: Callable[[BaseException], str] | None = None) -> None:
        self.out_dir = Path(out_dir)
        self.error_line = error_line or (lambda e: f"error: {_message(e)}")
        self.load_error: str | None = None
        self.design: Design | None = None
        try:
            self.design = Design(source, controller)
        except USER_ERRORS as e:
            self.load_error = self.error_line(e)
        self.current: dict[str, Evaluation] = {}
        self.previous: Evaluation | None = None
        self.baseline: Evaluation | None = None
        self.analysis: Analysis | None = None
        self.band: actions.Band | None = None
        self.updates = 0
        self.analyses = 0
        self.analyses_partial = 0
        self._freq_shown = None
        self.last_latency_s: float | None = None
        #: from the edit's arrival to the serialised update of the chosen model's margins
        #: [s], the last one drawn (benchmarks/bench_ui.py)
        self.margins_latency_s: float | None = None
        #: per kind of update ("plots", "margins"): processor time changing the document
        #: and serialising the changes [s], the last one drawn
        self.ui_times: dict[str, tuple[float, float]] = {}
        #: processor time of each analysis step, the last one computed [s]
        self.analysis_s: dict[str, float] = {}
        self._doc = None
        #: when the page's steps happened, from its making [s] (benchmarks/bench_ui.py)
        self._t_made = time.perf_counter()
        self.opened_s: dict[str, float] = {}
        #: the failures of the page's own code, as printed on the terminal (:meth:`_report`)
        self.failures: list[str] = []
        self._worker = _Worker(on_error=lambda e: self._report("work", e))
        self._analysis_worker = _Worker(on_error=lambda e: self._report("analysis", e))
        #: what the browser is told is pending (tdeadrc.ui.progress): requests received,
        #: those not yet drawn, the newest knob edit received
        self.progress = Progress(visible=True, width=0, height=0, margin=0)
        self.pending = Pending(self.progress, self._ui, self._later_in_server)
        self.widgets: dict[str, KnobWidget] = {}
        self.knob_specs: dict[str, Knob] = {}
        #: the value the user last typed (or dragged) into each knob, by path: shown as
        #: typed while it is in force (the others to a few significant digits)
        self._typed: dict[str, float] = {}
        #: the update line's text, and whether the browser has shown the page ("sent",
        #: "shown"; see _show_knobs)
        self._info = ""
        self._page = "sent"
        #: the first results, simulated while the page is made: (scenario, when asked)
        self._first: tuple[Any, float] | None = None
        self._first_done = threading.Event()
        if self.design is not None and self.design.tunable:
            self._worker.submit(self._job_first)
        self._build()

    # ---- layout ------------------------------------------------------------------------
    def _build(self) -> None:
        pn.extension(raw_css=[PAGE_CSS])
        d = self.design
        if d is None or not d.tunable:
            why = (self.load_error if d is None else
                   f"scenario {d.base.name!r} is an open-loop hysteresis experiment: it has "
                   "no controller to tune (try `tdeadrc run` on it)")
            self.layout = pn.Column(
                pn.pane.Markdown("## tdeadrc tuner"), self.progress,
                pn.pane.HTML(f'<div class="load-error" role="alert">{html.escape(why)}</div>',
                             name="load error"), sizing_mode="stretch_width")
            return
        scn = d.base
        self.title = pn.pane.HTML(self._title_html(), sizing_mode="stretch_width")
        # the elements redrawn on every change have a size that does not follow their text:
        # in the browser, an element that changes size lays out the whole document again
        # (every plot included), which cost more than the update itself
        self.badge = pn.pane.HTML(self._badge_html("pending", "computing…"),
                                  width=BADGE_WIDTH, height=30)
        self.info = pn.pane.HTML("", sizing_mode="stretch_width", height=22)
        self.picker = pn.widgets.Select(label="controller", options=d.names,
                                        value=d.controller, width=300)
        self.picker.param.watch(self._on_pick, "value")
        self.knob_box = pn.Column(sizing_mode="stretch_width")
        self.speed = KnobWidget(path="design.speed", log=True)
        self.robust = KnobWidget(path="design.robustness", log=True)
        self.design_why = pn.pane.HTML("", sizing_mode="stretch_width", visible=False)
        for w, kind in ((self.speed, "speed"), (self.robust, "robustness")):
            w.param.watch(lambda ev, kind=kind: self._on_design_knob(kind, ev.new), "edit")
        self.rule = pn.widgets.Select(label="baseline rule", options=list(actions.BASELINES),
                                      width=180)
        self.base_btn = pn.widgets.Button(label="add baseline", color="default")
        self.base_btn.on_click(lambda e: self._submit_action(self._do_baseline))
        self.band_delay = pn.widgets.FloatInput(label="band: delay ± %", value=20.0, start=0,
                                                end=90, width=130)
        self.band_gain = pn.widgets.FloatInput(label="band: gain ± %", value=20.0, start=0,
                                               end=90, width=130)
        self.band_n = pn.widgets.IntInput(label="band: variants", value=9, start=2, end=400,
                                          width=110)
        self.band_btn = pn.widgets.Button(label="robustness band")
        self.band_btn.on_click(lambda e: self._submit_action(self._do_band))
        self.band_from = pn.widgets.Select(label="band source",
                                           options=actions.band_sources(d), width=260)
        self.optimiser = OptimiserControls(self)
        self.save_name = pn.widgets.TextInput(label="save as (in the output folder)",
                                              value="tuned", width=200)
        self.save_btn = pn.widgets.Button(label="save tuned.toml")
        self.save_btn.on_click(lambda e: self._submit_action(self._do_save))
        self.export = pn.widgets.FileDownload(callback=self._do_export, filename="ctrl-c.zip",
                                              label="export C (download)", color="default")
        # the actions' messages in the order said (:meth:`_say`)
        self._said_lock = threading.Lock()
        self._said = self._said_shown = 0
        self.action_msg = pn.pane.HTML("", sizing_mode="stretch_width", height=40,
                                       styles={"overflow-y": "auto"})
        self.repro = pn.widgets.TextAreaInput(label="reproduce this design", value="",
                                              height=110, sizing_mode="stretch_width",
                                              disabled=False)
        self.copy_btn = pn.widgets.Button(label="copy CLI line")
        self.copy_btn.js_on_click(args={"area": self.repro}, code=(
            "const t = area.value.split('\\n')[0]; "
            "if (navigator.clipboard) navigator.clipboard.writeText(t).catch(() => {});"))
        # one line per row (its cells do not wrap, the pane scrolls sideways): the table's
        # height changes with its rows only, not with the numbers (see the badge above)
        self.table = pn.pane.HTML("", sizing_mode="stretch_width", name="metrics",
                                  styles={"overflow-x": "auto"})
        # fixed height: the pending line of the first step and the complete analysis' lines
        # would otherwise change its height twice per change (see the badge above)
        self.margins = pn.pane.HTML("", sizing_mode="stretch_width", name="margins",
                                    height=MARGINS_HEIGHT, styles={"overflow-y": "auto"})
        self.times = TimePlots(d.names)
        #: the frequency plots, made with the sections below the table (:meth:`_show_rest`)
        self.freq: FrequencyPlots | None = None
        sidebar = pn.Column(
            self.picker, pn.pane.Markdown("**Design knobs**"), self.speed, self.robust,
            self.design_why,
            pn.pane.Markdown("**Fields of the controller**"), self.knob_box,
            width=340, scroll=True, height=900)
        self._actions_row = pn.Column(
            pn.Row(self.rule, self.base_btn),
            pn.Row(self.band_from, self.band_delay, self.band_gain, self.band_n,
                   self.band_btn),
            self.optimiser.layout,
            pn.Row(self.save_name, self.save_btn, self.export),
            self.action_msg, pn.Row(self.repro, self.copy_btn, sizing_mode="stretch_width"),
            sizing_mode="stretch_width")
        # what the page first shows: the design knobs, the time plots and the table (with
        # the first results when they are ready); the field knobs, the frequency plots, the
        # margins and the actions follow once the browser has shown it
        #: a failure of the page's own code (:meth:`_report`), shown until the page is closed
        self.error_box = pn.pane.HTML("", sizing_mode="stretch_width", visible=False)
        self.main = pn.Column(
            pn.Row(self.title, self.badge, sizing_mode="stretch_width"), self.error_box,
            self.info,
            pn.pane.Bokeh(self.times.y, sizing_mode="stretch_width"),
            pn.pane.Bokeh(self.times.u, sizing_mode="stretch_width"),
            pn.pane.Bokeh(self.times.d, sizing_mode="stretch_width"),
            pn.pane.Markdown("**Metrics** (one row per controller; columns as `tdeadrc run "
                             "--json`)"), self.table, self.progress,
            CanvasStyle(width=0, height=0, margin=0), sizing_mode="stretch_width")
        self.layout = pn.Row(sidebar, self.main, sizing_mode="stretch_width")
        # the field knobs (one element each, up to two dozen) are placed in the sidebar
        # once the page is shown: the page the browser builds first holds the plots and
        # the table, and the sidebar, of fixed size, takes the knobs without laying the
        # rest of the page out again
        self._set_knobs(scn, show=False)
        # the first results go out with the page when they are ready in time (a warm
        # compile cache): the browser then lays the page out once, with its curves and its
        # table, instead of laying it out empty and again when they arrive; the request
        # they open ends with their analysis, so the page is not idle before it is drawn
        self._first_gen = self.pending.begin()
        self._first_drawn = self._first_done.wait(FIRST_RESULTS_WAIT_S) and \
            self._first is not None
        if self._first_drawn:
            try:
                self._draw(*self._first)
            except Exception as e:  # noqa: BLE001  (drawn again once shown, and reported)
                self._report("first results", e, on_page=False)
                self._first_drawn = False
        self.opened_s["page made"] = time.perf_counter() - self._t_made
        self._started = False

    def _start(self) -> None:
        """Compute the first results (once the page is shown, in a server)."""
        if not self._started:
            self._started = True
            self.opened_s["shown (first results asked)"] = time.perf_counter() - self._t_made
            gen = self._first_gen
            self._later(self._show_knobs, 0, failed=lambda: self.pending.end(gen))
            if self._first_drawn:   # drawn in the page: its analysis follows
                seq, scn = self._worker.seq, self._first[0]
                self._later(lambda: (self._show_rest(), self._analyse(seq, scn, gen=gen)),
                            REST_DELAY_SHOWN_MS, failed=lambda: self.pending.end(gen))
                return
            self._worker.submit(lambda seq: self._job_initial(seq, gen),
                                dropped=lambda: self.pending.end(gen))

    def _later(self, fn: Callable[[], None], ms: int = REST_DELAY_MS,
               failed: Callable[[], None] | None = None) -> None:
        """Run ``fn`` on the event loop ``ms`` after now (at once outside a server); when
        it raises, the error is reported (:meth:`_report`) and ``failed`` runs."""
        def run() -> None:
            try:
                fn()
            except Exception as e:  # noqa: BLE001  (the page says so; the server goes on)
                self._report("update", e)
                if failed is not None:
                    failed()

        try:
            self._doc.add_timeout_callback(run, ms) if self._doc is not None else run()
        except Exception as e:  # noqa: BLE001  (the tab was closed; the notebook shows it)
            self._report("update", e, on_page=False)
            if failed is not None:
                failed()

    def _later_in_server(self, fn: Callable[[], None], ms: int) -> None:
        """:meth:`_later` in a server; nothing outside one (a notebook has no resends)."""
        if self._loop is not None:
            self._later(fn, ms)

    def _show_rest(self) -> None:
        """Add the frequency plots, the margins and the actions below the table (once)."""
        if self.freq is not None:
            return
        self.freq = FrequencyPlots()
        rows = [pn.Row(pn.pane.Bokeh(self.freq.mag, sizing_mode="stretch_width"),
                       pn.pane.Bokeh(self.freq.phase, sizing_mode="stretch_width"),
                       sizing_mode="stretch_width"),
                pn.Row(pn.pane.Bokeh(self.freq.nyq, sizing_mode="stretch_width"),
                       self.margins, sizing_mode="stretch_width"),
                self._actions_row]
        if self._doc is None:
            return self.main.extend(rows)
        with pn.io.hold(self._doc):
            self.main.extend(rows)

    def _title_html(self) -> str:
        d = self.design
        return (f"<h2 style='margin:4px 0'>{html.escape(d.base.name)} — "
                f"<span id='shown-controller'>{html.escape(d.controller)}</span></h2>"
                f"<div style='color:#555;font-size:12px'>"
                f"{html.escape(d.base.description.strip().splitlines()[0] if d.base.description else '')}"
                "</div>")

    @staticmethod
    def _badge_html(status: str, text: str) -> str:
        return (f'<span class="badge badge-{status}" role="status" aria-label="status" '
                f'data-status="{status}">{html.escape(text)}</span>')

    # ---- threads and the document ------------------------------------------------------
    def _ui(self, fn: Callable[[], None], then: Callable[[], None] | None = None,
            label: str = "", failed: Callable[[], None] | None = None) -> None:
        """Run ``fn`` on the page's event loop (or at once, outside a server), then ``then``.

        Every change ``fn`` makes to the document goes to the browser as one message (the
        document is held while ``fn`` runs), so the page lays itself out once per update,
        not once per changed property.  ``then`` runs once that message is on its way to
        the browser (the margins of a change wait for it, so that they never show before
        its plots; the analysis' next step waits for it, so that it does not slow the
        message down).

        When ``fn`` raises, or cannot be scheduled on a tab that is still open, the error
        is printed on the terminal with its traceback and shown on the page
        (:meth:`_report`), and ``failed`` runs instead of ``then`` (it ends the requests
        that were waiting for this update, so the page does not stay pending).
        """
        doc = self._doc
        if doc is None:
            try:
                fn()
            except Exception as e:  # noqa: BLE001  (the page says so; the server goes on)
                self._report(label or "update", e, on_page=False)
                if failed is not None:
                    failed()
                return
            if then is not None:
                then()
            return

        def run() -> None:
            t0 = time.thread_time()
            try:
                with pn.io.hold(doc):
                    fn()
                    t1 = time.thread_time()
            except Exception as e:  # noqa: BLE001  (the page says so; the server goes on)
                self._report(label or "update", e)
                if failed is not None:
                    failed()
                return
            if label:  # where an update's time goes on the server (benchmarks/bench_ui.py)
                self.ui_times[label] = (t1 - t0, time.thread_time() - t1)
                self.opened_s.setdefault(f"first {label} sent", time.perf_counter()
                                         - self._t_made)
            if then is not None:
                if self._loop is not None:
                    # Bokeh writes the update to the browser only after this callback has
                    # returned; ``then`` (which may wake a thread for its next long step,
                    # whose hold on the interpreter lock would slow that write tenfold on a
                    # busy machine) runs once the write has been handed to the socket
                    self._loop.add_callback(then)
                else:
                    then()

        def schedule() -> None:
            try:
                doc.add_next_tick_callback(run)
            except Exception as e:  # noqa: BLE001
                ctx = getattr(doc, "session_context", None)
                if ctx is not None and not getattr(ctx, "destroyed", False):
                    self._report(label or "update", e, on_page=False)
                # a closed tab: nobody waits for its updates
                if failed is not None:
                    failed()

        loop = self._loop
        if loop is None or threading.current_thread() is self._loop_thread:
            return schedule()
        # from a worker thread, the callback is registered by the event loop itself, between
        # two of its callbacks: registered while the loop holds the document for an update,
        # the "callback added" event would be collected by that hold and the callback lost
        loop.add_callback(schedule)

    def _report(self, where: str, e: BaseException, on_page: bool = True) -> None:
        """A failure of the page's own code (never a user's error): its traceback on the
        terminal, one line on the page (from any thread; ``on_page=False``: the terminal
        only, the page cannot be updated)."""
        line = f"tdeadrc ui: error in the page's {where}: {type(e).__name__}: {_message(e)}"
        print(line + "\n" + "".join(traceback.format_exception(e)).rstrip(), file=sys.stderr,
              flush=True)
        self.failures.append(line)
        if not on_page or not hasattr(self, "error_box"):
            return
        text = (f"{line.removeprefix('tdeadrc ui: ')} (the server goes on; the traceback is "
                "on its terminal)")
        box = f'<div role="alert" id="ui-error" class="load-error">{html.escape(text)}</div>'

        def show() -> None:
            self.error_box.object = box
            self.error_box.visible = True

        if self._doc is None or self._loop is None or \
                threading.current_thread() is self._loop_thread:
            # on the event loop (an update failed there) or outside a server: at once, held
            # so that it goes out as one message
            if self._doc is not None:
                with pn.io.hold(self._doc):
                    show()
            else:
                show()
        else:
            self._ui(show)

    def panel(self):
        """The page as a Panel object (for ``pn.serve`` or a notebook cell).

        The document sent first holds the design knobs, the time plots and the table, with
        the first results when they were ready in time (:data:`FIRST_RESULTS_WAIT_S`); in
        a server the rest (field knobs, frequency plots, margins, actions, and the first
        results if they were not ready) follows once the browser has shown the page
        (``pn.state.onload``).
        """
        self._doc = pn.state.curdoc
        self._loop = self._loop_thread = None
        if self._doc is not None and getattr(self._doc, "session_context", None) is not None:
            from tornado.ioloop import IOLoop

            self._loop, self._loop_thread = IOLoop.current(), threading.current_thread()
        if hasattr(self, "_started"):
            ctx = getattr(self._doc, "session_context", None)
            if ctx is not None and getattr(ctx, "server_context", None) is not None:
                pn.state.onload(self._start)
            else:
                self._start()
        return self.layout

    # ---- knobs -------------------------------------------------------------------------
    def _set_knobs(self, scn, show: bool = True) -> None:
        """(Re)build the knob widgets of the shown controller from ``scn`` (placed in the
        sidebar unless ``show`` is false: :meth:`_show_knobs` places them)."""
        ks = self.design.knobs(scn)
        self.knob_specs = {k.path: k for k in ks}
        self.widgets = {}
        for k in ks:
            w = KnobWidget(path=k.path, shown=self._shown(k.path, k.value),
                           exact=repr(k.value), start=k.start, end=k.end,
                           log=k.log, readonly=k.derived is not None and k.path in
                           actions.FOLLOWS_BANDWIDTH,
                           note=(f"= {k.derived}" if k.derived else k.description)[:90],
                           sizing_mode="stretch_width")
            w.param.watch(lambda ev, path=k.path: self._on_edit(path, ev.new), "edit")
            self.widgets[k.path] = w
        if show:
            self.knob_box.objects = list(self.widgets.values())
        self._set_design_knobs(scn)

    def _show_knobs(self) -> None:
        """Once the page is shown: place the field knobs in the sidebar (as one update),
        and write the update line and the table once more."""
        def show() -> None:
            if len(self.knob_box.objects) != len(self.widgets):
                self.knob_box.objects = list(self.widgets.values())
            # the first change of an HTML pane's text after the browser rendered it makes
            # the browser lay the whole page out (once per pane, measured): made here,
            # beside the knobs' own layout, it does not fall on the user's first change
            self._page = "shown"
            if self._info:
                self.info.object = f"<div data-page='{self._page}'>{self._info}</div>"
            if self.updates:   # drawn already (not yet with a cold compile cache)
                self.table.object = self._table_html()

        if self._doc is None:
            return show()
        with pn.io.hold(self._doc):
            show()

    def _refresh_knobs(self, scn) -> None:
        """Show the values in force (derived ones follow the fields they come from)."""
        for k in self.design.knobs(scn):
            w = self.widgets.get(k.path)
            if w is not None:
                text, exact = self._shown(k.path, k.value), repr(k.value)
                if w.shown != text or w.exact != exact:   # most do not move with a change
                    w.param.update(shown=text, exact=exact)
                if w.error:
                    w.error = ""
        self._set_design_knobs(scn)

    def _set_design_knobs(self, scn) -> None:
        dk = actions.design_knobs(scn, self.design.controller)
        # no knobs: one line saying why, in their place
        self.design_why.object = "" if dk.why is None else (
            f'<div class="design-why" role="note">{html.escape(dk.why)}</div>')
        self.design_why.visible = dk.why is not None
        for w, val, rng, note in ((self.speed, dk.speed, dk.speed_range,
                                   f"closed-loop bandwidth ωc [rad/s]; sets {dk.speed_sets}"),
                                  (self.robust, dk.ratio, dk.ratio_range,
                                   "observer-to-controller bandwidth ωo/ωc; sets "
                                   f"{dk.robustness_sets}")):
            w.visible = val is not None
            if val is not None:
                w.param.update(start=rng[0], end=rng[1], readonly=False, note=note,
                               shown=self._shown(w.path, val), exact=repr(val))

    def _shown(self, path: str, value: float) -> str:
        """A knob's text: as typed when the user typed this value, else to a few
        significant digits (:func:`tdeadrc.ui.knobs.shown`)."""
        return shown(value, typed=self._typed.get(path) == value)

    def _on_edit(self, path: str, edit: str) -> None:
        try:
            self._apply_edit(path, edit)
        finally:  # counted once its request (if any) is: never idle in between
            self.pending.edit_seen(edit)

    def _apply_edit(self, path: str, edit: str) -> None:
        text = edit.split("|", 1)[1] if "|" in edit else edit
        w = self.widgets[path]
        try:
            v = parse_number(text)
        except ValueError as e:
            w.error = f"{path}: {e}; the design is unchanged"
            return
        rule = self.knob_specs[path].check(v)
        if rule is not None:
            w.error = f"{path} = {rule}; the design is unchanged"
            return
        self._typed[path] = v
        self._submit_values(self.design.with_value(path, v), w, time.perf_counter())

    def _on_design_knob(self, kind: str, edit: str) -> None:
        try:
            self._apply_design_knob(kind, edit)
        finally:
            self.pending.edit_seen(edit)

    def _apply_design_knob(self, kind: str, edit: str) -> None:
        text = edit.split("|", 1)[1] if "|" in edit else edit
        w = self.speed if kind == "speed" else self.robust
        try:
            v = parse_number(text)
            if v <= 0:
                raise ValueError(f"{v!r}: must be > 0")
        except ValueError as e:
            w.error = f"design.{kind}: {e}; the design is unchanged"
            return
        try:
            values = actions.apply_design_knob(self.design, kind, v)
        except USER_ERRORS as e:
            w.error = _message(e)
            return
        self._typed[f"design.{kind}"] = v
        self._submit_values(values, w, time.perf_counter())

    def _submit_values(self, values, widget, t0: float) -> None:
        gen = self.pending.begin()

        def job(seq: int) -> None:
            try:
                scn = self.design.try_values(values)
            except USER_ERRORS as e:
                msg = _message(e)
                self._ui(lambda: setattr(widget, "error", msg + " (the design is unchanged)"))
                self.pending.end(gen)
                return
            except BaseException:
                self.pending.end(gen)
                raise
            self._evaluate_shown(seq, scn, t0, gen)

        self._worker.submit(job, dropped=lambda: self.pending.end(gen))

    # ---- jobs (worker thread) ----------------------------------------------------------
    def _job_first(self, seq: int) -> None:
        """The first results, while the page is made (no document is touched here)."""
        try:
            d = self.design
            scn = d.scenario()
            t0 = time.perf_counter()
            current = {name: d.evaluate(scn, name) for name in d.names}
            self.current.update(current)
            self._first = (scn, t0)
            self.opened_s["first results computed"] = time.perf_counter() - self._t_made
        finally:
            self._first_done.set()

    def _job_initial(self, seq: int, gen: int) -> None:
        d = self.design
        try:
            scn = d.scenario()
            t0 = time.perf_counter()
            for name in d.names:
                self.current[name] = d.evaluate(scn, name)
        except BaseException:
            self.pending.end(gen)
            raise
        self.opened_s["first results computed"] = time.perf_counter() - self._t_made
        self._ui(lambda: self._draw(scn, t0), lambda: self._later(
            lambda: (self._show_rest(), self._analyse(seq, scn, gen=gen)),
            failed=lambda: self.pending.end(gen)), "plots",
            failed=lambda: self.pending.end(gen))

    def _evaluate_shown(self, seq: int, scn, t0: float, gen: int) -> None:
        """Simulate and draw the shown controller of ``scn``; request ``gen`` ends with
        its analysis (or here, when no analysis is started)."""
        d = self.design
        # the margins do not depend on the simulated response: the analysis thread starts
        # on them now, beside the simulation (compiled, without the interpreter lock), and
        # draws them once the plots of this change are on their way
        plotted = threading.Event()
        beside = ANALYSE_BESIDE_SIMULATION
        if beside:
            self._analyse(seq, scn, plotted, t0, gen)
        try:
            ev = d.evaluate(scn)
        except BaseException:
            plotted.failed = True  # no plots to follow: the analysis is not drawn either
            plotted.set()
            if not beside:
                self.pending.end(gen)
            raise
        if self._worker.stale(seq):
            if not beside:
                self.pending.end(gen)
            return
        old = self.current.get(d.controller)
        self.previous = old
        self.current[d.controller] = ev
        def failed() -> None:  # the margins of plots never drawn are not drawn either
            if beside:
                plotted.failed = True
                plotted.set()
            else:
                self.pending.end(gen)

        self._ui(lambda: self._draw(scn, t0),
                 plotted.set if beside else (lambda: self._analyse(seq, scn, None, t0, gen)),
                 "plots", failed=failed)

    def _analyse(self, seq: int, scn, plotted: threading.Event | None = None,
                 t0: float | None = None, gen: int | None = None) -> None:
        """Margins of the design of job ``seq``, in the analysis thread (so that a new
        change is simulated at once, not after the slower analysis).

        With ``plotted``, the analysis starts at once and its first step is drawn only
        after that event (the plots of the same change serialised): the page never shows
        the margins of a design whose response it does not show yet.  ``t0``: when the
        edit arrived (:func:`time.perf_counter`), for :attr:`margins_latency_s`.  ``gen``:
        the request (:meth:`Pending.begin`) that ends with this analysis, however it ends.
        """
        def end() -> None:
            if gen is not None:
                self.pending.end(gen)

        if self._worker.stale(seq):
            return end()
        name = self.design.controller

        def after_plots() -> bool:
            """Wait for the plots of job ``seq``; False when a newer change overtook it."""
            deadline = time.perf_counter() + 10.0  # a lost plot update must not stop this
            while plotted is not None and not plotted.wait(0.02):
                if self._worker.stale(seq):
                    return False
                if time.perf_counter() > deadline:
                    break
            return not (self._worker.stale(seq) or getattr(plotted, "failed", False))

        def painted(k: int, ev: threading.Event) -> bool:
            """Wait for the browser to paint update ``k``; False when overtaken."""
            deadline = time.perf_counter() + PAINT_WAIT_S
            while not ev.wait(0.02):
                if self._worker.stale(seq):
                    return False
                if time.perf_counter() > deadline:
                    break
            return not self._worker.stale(seq)

        def job(_: int) -> None:
            try:
                steps(Design.analyse_stages(scn, name))
            finally:
                end()

        def steps(stages) -> None:
            # the chosen model's margins first, then the complete analysis; a newer change
            # stops it between the steps
            for an in stages:
                if not after_plots():
                    return
                self.analysis = an
                self.analysis_s["margins" if an.pending else "analysis"] = an.cpu_s
                drawn = threading.Event()
                paint = None
                if an.pending and self._loop is not None:
                    # the browser says when it has painted these margins: the complete
                    # analysis (hundreds of milliseconds of processor) starts after that,
                    # not while the browser draws them on the same two cores
                    paint = self.pending.ask_paint()

                def sent(first: bool = bool(an.pending)) -> None:
                    if first and t0 is not None:
                        self.margins_latency_s = time.perf_counter() - t0
                    drawn.set()

                def draw(an=an, paint=paint) -> None:
                    self._draw_analysis(an)
                    if paint is not None:
                        self.progress.ack = paint[0]

                def failed() -> None:
                    drawn.failed = True
                    drawn.set()

                self._ui(draw, sent, "margins" if an.pending else "analysis", failed=failed)
                if an.pending:  # the next step waits until this one is on its way
                    drawn.wait(timeout=2.0)
                    if getattr(drawn, "failed", False):
                        return
                    if paint is not None and not painted(*paint):
                        return

        self._analysis_worker.submit(job, dropped=end)

    # ---- drawing (event loop) ----------------------------------------------------------
    def _draw(self, scn, t0: float) -> None:
        d = self.design
        ev = self.current[d.controller]
        self.times.show(ev, self.previous, self.baseline, self.current)
        self._refresh_knobs(scn)
        self.table.object = self._table_html()
        r = ev.result
        self.badge.object = self._badge_html(r.status, ev.status_text)
        self.repro.value = d.cli_line() + "\n" + d.python_line()
        self.updates += 1
        self.last_latency_s = time.perf_counter() - t0
        self._info = (
            f"<span id='ui-updates' data-updates='{self.updates}'>update {self.updates}</span>"
            f" · simulated in {1e3 * ev.elapsed_s:.0f} ms"
            + (" · <b>oscillating or diverging: the numbers describe a response that does "
               "not settle</b>" if not r.converged else ""))
        self.info.object = f"<div data-page='{self._page}'>{self._info}</div>"

    def _table_html(self) -> str:
        d = self.design
        runs = [self.current[n].result for n in d.names if n in self.current]
        extra = []
        if self.baseline is not None:
            extra.append(("baseline: " + self.baseline.controller, self.baseline.result))
        keys = metric_keys(runs + [r for _, r in extra])
        head = "".join(f"<th>{html.escape(k)}</th>" for k in ["controller", "status"] + keys)
        rows = []
        items = [(n, self.current[n].result) for n in d.names if n in self.current] + extra
        if self.band is not None:
            items.append((f"worst of {self.band.n} variants", None))
        for name, r in items:
            if r is None:
                b = self.band
                cells = [b.status] + [b.worst.get(k) for k in keys]
            else:
                s = r.summary()
                cells = [Evaluation(r.scenario, r.name, r, 0).status_text] + \
                    [s["metrics"].get(k) for k in keys]
            tds = [f"<td>{html.escape(name)}</td>", f"<td>{html.escape(str(cells[0]))}</td>"]
            for k, v in zip(keys, cells[1:]):
                full = "" if v is None else repr(float(v))
                tds.append(f'<td data-key="{k}" data-value="{full}">{format_metric(v)}</td>')
            cls = ' class="shown"' if name == d.controller else ""
            rows.append(f'<tr{cls} data-controller="{html.escape(name)}">{"".join(tds)}</tr>')
        return (f'<table class="metrics" aria-label="metrics" data-page="{self._page}">'
                f'<thead><tr>{head}</tr></thead>'
                f'<tbody>{"".join(rows)}</tbody></table>')

    def _draw_analysis(self, an: Analysis) -> None:
        self._show_rest()
        if an.omega is None or an.omega is not self._freq_shown:
            # the complete analysis keeps the first step's frequency response: drawn once
            self.freq.show(an)
            self._freq_shown = an.omega
        if an.pending:
            self.analyses_partial += 1
        else:
            self.analyses += 1
        # the counters: margins drawn (first step) and the complete analysis drawn
        pending = (f"<div role='status' class='pending' id='analysis-pending'>pending: "
                   f"{html.escape(', '.join(an.pending))} (computing…); the figures above "
                   "are the linear model's</div>" if an.pending else "")
        self.margins.object = (
            f"<span id='ui-analyses' data-analyses='{self.analyses}' data-partial="
            f"'{self.analyses_partial}' data-complete='{int(not an.pending)}'></span>"
            + pending + actions.margins_html(an))

    # ---- picking a controller ----------------------------------------------------------
    def _on_pick(self, event) -> None:
        d = self.design
        d.controller = event.new
        self._typed.clear()
        self.previous = None
        self.baseline = None
        self.band = None
        self.times.show_band(None, None, None)
        self.title.object = self._title_html()
        t0 = time.perf_counter()

        gen = self.pending.begin()

        def job(seq: int) -> None:
            try:
                scn = d.scenario()
                sources = actions.band_sources(d)  # the variant grid may be per controller
            except BaseException:
                self.pending.end(gen)
                raise
            self._ui(lambda: (self._set_knobs(scn),
                              setattr(self.band_from, "options", sources)))
            self._evaluate_shown(seq, scn, t0, gen)

        self._worker.submit(job, dropped=lambda: self.pending.end(gen))

    # ---- actions -----------------------------------------------------------------------
    def _say(self, text: str, ok: bool = True) -> None:
        """Show ``text`` as the actions' message (from any thread).

        The messages are numbered in the order they are said, and one that reaches the
        page after a newer one is not shown: "working…", said in a button's callback on
        the event loop, waits there for the callback's own handling to finish and can be
        overtaken by a fast job's answer, which must not be replaced by it.

        The newest message is sent once more :data:`~tdeadrc.ui.progress.RESEND_MS` later
        (the same text, marked ``data-sent="2"``), as the pending counts are: on clean-clone
        test runs under heavy load the server held an answer that the browser never showed,
        its "working…" staying on screen; a second, later update of the element shows the
        answer all the same.
        """
        colour = "#2e7d32" if ok else "#c62828"

        def element(sent: str = "") -> str:
            return (f'<div role="status"{sent} id="action-msg" style="color:{colour}">'
                    f"{html.escape(text)}</div>")

        with self._said_lock:
            self._said += 1
            n = self._said

        def show(again: bool = False) -> None:
            with self._said_lock:
                if n < self._said_shown or (again and n != self._said):
                    return  # a newer message is shown, or on its way
                self._said_shown = n
            self.action_msg.object = element(' data-sent="2"' if again else "")
            if not again:
                self._later_in_server(lambda: self._ui(lambda: show(again=True)), RESEND_MS)

        self._ui(show)

    def _submit_action(self, fn: Callable[[], str]) -> None:
        gen = self.pending.begin()

        def job(seq: int) -> None:
            try:
                self._say(fn())
            except USER_ERRORS as e:
                self._say(_message(e), ok=False)
            except Exception as e:
                # a failure of the page's own code: the message ends too (the worker
                # reports the traceback on the terminal and the error line on the page)
                self._say(f"failed: {type(e).__name__}: {_message(e)}", ok=False)
                raise
            finally:
                self.pending.end(gen)

        def dropped() -> None:
            self._say("not run: the design changed before it started; press the button "
                      "again", ok=False)
            self.pending.end(gen)

        self._say("working…")
        # a design change made before the action started replaces it: say so
        self._worker.submit(job, dropped=dropped)

    def _do_baseline(self) -> str:
        d = self.design
        ev, how = actions.baseline(d, self.rule.value)
        self.baseline = ev
        cur = self.current[d.controller]
        self._ui(lambda: (self.times.show(cur, self.previous, ev, self.current),
                          setattr(self.table, "object", self._table_html())))
        return how

    def _do_band(self) -> str:
        d = self.design
        band = actions.band(d, self.band_delay.value, self.band_gain.value, self.band_n.value,
                            self.band_from.value)
        self.band = band
        self._ui(lambda: (self.times.show_band(band.t, band.lo, band.hi),
                          setattr(self.table, "object", self._table_html())))
        return (f"band of {band.n} variants ({band.describe}) in "
                f"{1e3 * band.elapsed_s:.0f} ms; worst case: {band.status}")

    def _do_save(self) -> str:
        path = actions.save_toml(self.design, self.out_dir, self.save_name.value)
        return f"wrote {path}"

    def _do_export(self):
        try:
            data, files = actions.export_zip(self.design, self.out_dir)
        except USER_ERRORS as e:
            self._say(_message(e), ok=False)
            return None
        self._say("exported C: " + ", ".join(str(f) for f in files))
        return io.BytesIO(data)


def tuner(scenario: Any, controller: str | None = None, out_dir: str | Path = "."):
    """The tuner as a Panel object, e.g. in a Jupyter notebook cell.

    Parameters
    ----------
    scenario : str, Path, mapping or Scenario
        What :func:`tdeadrc.load_scenario` accepts.
    controller : str, optional
        Controller shown first.
    out_dir : path
        Folder for saves and exports (default: the working directory).

    Raises
    ------
    ConfigError
        The scenario does not load.
    """
    from ..scenario.load import load_scenario

    from ..sim.executor import single_blas_thread

    load_scenario(scenario)  # a bad scenario raises here, as the Python API does
    single_blas_thread()
    pn.extension()
    t = Tuner(scenario, out_dir, controller)
    return t.panel()


__all__ = ["Tuner", "tuner"]
