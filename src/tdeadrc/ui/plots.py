"""The Bokeh figures of the tuner: time responses, Bode and Nyquist.

Display only: the numbers drawn come from :class:`tdeadrc.ui.session.Evaluation` and
:class:`tdeadrc.ui.session.Analysis`; the only computation here is thinning long series
for the screen (:func:`minmax`), which keeps every local extreme a pixel can show.
"""

from __future__ import annotations

import numpy as np
from bokeh.models import ColumnDataSource, Legend, Range1d, Span
from bokeh.plotting import figure
from panel.custom import JSComponent

#: buckets per drawn line, about one per pixel column of a plot (each keeps its minimum
#: and its maximum, so no peak a pixel can show is lost)
BUCKETS = 1000
#: colours of the scenario's other controllers (Okabe-Ito, distinguishable in colour-blind
#: vision too)
OTHERS = ("#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442")
MAIN = "#0072B2"

#: the page's own styles (badge, tables, folded lists, load error); the metrics table keeps
#: its controller column in sight while its pane scrolls sideways (one line per row)
PAGE_CSS = """
.badge { display: inline-block; padding: 3px 10px; border-radius: 10px; color: white;
         font: bold 13px sans-serif; }
.badge-converged { background: #2e7d32; } .badge-oscillating { background: #ef6c00; }
.badge-diverged { background: #c62828; } .badge-pending { background: #777; }
.pending { color: #666; font: italic 12px sans-serif; }
table.metrics { border-collapse: collapse; font: 12px sans-serif; }
table.metrics th, table.metrics td { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
table.metrics th { background: #f3f3f3; } table.metrics td:first-child { text-align: left; }
tr.shown td { font-weight: bold; background: #eef5fb; }
table[aria-label=metrics] { border-collapse: separate; border-spacing: 0; }
table[aria-label=metrics] th, table[aria-label=metrics] td { white-space: nowrap;
  padding: 2px 4px; border-width: 0 1px 1px 0; }
table[aria-label=metrics] thead th { border-top-width: 1px; }
table[aria-label=metrics] tr > :first-child { position: sticky; left: 0; z-index: 1;
  border-left-width: 1px; background: #fff; box-shadow: 2px 0 2px -1px rgba(0,0,0,.25); }
table[aria-label=metrics] thead th:first-child { background: #f3f3f3; text-align: left; }
table[aria-label=metrics] tr.shown td:first-child { background: #eef5fb; }
li.crossings summary { cursor: pointer; color: #0b5394; }
li.crossings ol { columns: 2; column-gap: 3em; margin: 2px 0; padding-left: 3em; }
.load-error { color: #c62828; font: 14px monospace; white-space: pre-wrap; }
"""


class CanvasStyle(JSComponent):
    """Invisible element that stops Bokeh looking up CSS variables while it paints.

    BokehJS lets a page restyle a plot's lines, fills and texts with CSS custom properties
    (``--bk-line-color`` ...): every time it paints one, it asks the browser for the
    element's computed style and reads some fifteen properties from it.  After a
    document change each of those reads makes the browser recompute styles first, which
    in a Chrome profile of this page was a sixth of the main thread's work per change
    (getPropertyValue alone, about 25 ms per change of paper-4.4).  This page never sets
    such a property, so the lookup always comes back empty and BokehJS uses the model's
    own value; with this element on the page the lookup answers empty at once
    (``VisualProperties._get_css_value``, BokehJS 3), which takes the same path.  A
    browser test puts the original back and checks that it finds nothing for any plot
    of the page.  The original stays on the prototype as ``tdeadrcCssValue``; a BokehJS
    without that method is left as it is (``data-css-reads="kept"``).
    """

    _esm = """
    export function render({ el }) {
      const s = document.createElement('span');
      s.id = 'ui-canvas-style';
      s.style.display = 'none';
      let V = null;
      try { V = window.Bokeh.require('core/visuals/visual').VisualProperties; } catch (e) { }
      if (V && typeof V.prototype._get_css_value === 'function') {
        if (!V.prototype.tdeadrcCssValue) {
          V.prototype.tdeadrcCssValue = V.prototype._get_css_value;
          V.prototype._get_css_value = function () { return ''; };
        }
        s.dataset.cssReads = 'skipped';
      } else {
        s.dataset.cssReads = 'kept';
      }
      el.append(s);
    }
    """


def minmax(t: np.ndarray, v: np.ndarray, buckets: int = BUCKETS) -> dict[str, np.ndarray]:
    """``{"t", "v"}`` thinned to about ``2·buckets`` points: per bucket of samples, the
    samples holding its minimum and its maximum, in time order, and the first and last
    sample.

    For the screen only, in single precision (half the bytes to send; 40 s are resolved to
    a few microseconds): metrics, saved files and exports always use the full-resolution
    :class:`~tdeadrc.sim.timeresp.Result`.
    """
    n = len(t)
    if n <= 2 * buckets:
        return {"t": np.asarray(t, np.float32), "v": np.asarray(v, np.float32)}
    size = int(np.ceil(n / buckets))
    m = (n // size) * size
    blk = v[:m].reshape(-1, size)
    base = np.arange(blk.shape[0]) * size
    lo, hi = blk.argmin(axis=1), blk.argmax(axis=1)
    # each bucket's two samples in time order, buckets in order: sorted without a sort
    pair = np.stack([np.minimum(lo, hi), np.maximum(lo, hi)], axis=1) + base[:, None]
    idx = np.concatenate([[0], pair.ravel(), np.arange(m, n), [n - 1]])
    idx = idx[np.concatenate([[True], np.diff(idx) > 0])]   # a flat bucket: one sample
    return {"t": t[idx].astype(np.float32), "v": v[idx].astype(np.float32)}


def hide_empty_legend_items(figures) -> None:
    """Show a legend entry only while one of its lines has data (a ghost curve, the band
    or a crossover marker that has nothing to draw yet stays out of the legend)."""
    for f in figures:
        for legend in f.legend:
            for item in legend.items:
                has = any(len(next(iter(r.data_source.data.values()), ())) > 0
                          for r in item.renderers)
                if item.visible != has:
                    item.visible = has


def _figure(title: str, ylabel: str, xlabel: str = "t [s]", **kw):
    f = figure(title=title, height=230, sizing_mode="stretch_width", x_axis_label=xlabel,
               y_axis_label=ylabel, tools="pan,wheel_zoom,box_zoom,reset,save",
               toolbar_location="above", **kw)
    f.title.text_font_size = "12px"
    # tick labels along the vertical axis, as R draws them: the axis' width is then the
    # labels' height, whatever the numbers; horizontal labels change the axis' width when
    # the range changes, and the browser then lays out the whole page again (every plot),
    # which cost more than drawing the new curves
    f.yaxis.major_label_orientation = "vertical"
    # set end to end along an axis of some 130 px, six to eight labels such as "-120" ran
    # into each other: four are asked for (Bokeh rounds to a step of 1, 2 or 5)
    f.yaxis.ticker.desired_num_ticks = 4
    # the browser fits the automatic ranges to the data and would send each fitted range
    # back to the server, one message per plot after every update (the server has no use
    # for them, and handling them delayed the next update)
    for r in (f.x_range, f.y_range):
        r.syncable = False
    f.add_layout(Legend(click_policy="hide", label_text_font_size="11px", spacing=0,
                        padding=4, margin=4), "right")
    return f


class TimePlots:
    """Output and reference; command and applied input; disturbance estimate."""

    def __init__(self, other_names: list[str]) -> None:
        self.y = _figure("output y and reference r", "y")
        self.u = _figure("controller command u and applied u_sat", "u", x_range=self.y.x_range)
        self.d = _figure("observer's total-disturbance estimate", "f̂", x_range=self.y.x_range)
        e = {"t": [], "v": []}
        self.src = {k: ColumnDataSource(dict(e)) for k in
                    ("y", "r", "u", "u_sat", "d", "prev_y", "prev_u", "base_y", "base_u")}
        self.band = ColumnDataSource({"t": [], "lo": [], "hi": []})
        self.others = {n: ColumnDataSource(dict(e)) for n in other_names}
        #: the full-resolution curve each source shows: id(source) -> (t, v), None: empty
        self._held: dict[int, tuple | None] = {}
        y, u, d = self.y, self.u, self.d
        y.varea("t", "lo", "hi", source=self.band, fill_color=MAIN, fill_alpha=0.15,
                legend_label="band over variants")
        for i, (n, s) in enumerate(self.others.items()):
            y.line("t", "v", source=s, color=OTHERS[i % len(OTHERS)], line_width=1.2,
                   legend_label=n)
        y.line("t", "v", source=self.src["prev_y"], color="#888888", line_dash="dashed",
               line_width=1.5, legend_label="previous design")
        y.line("t", "v", source=self.src["base_y"], color="#D55E00", line_dash="dotdash",
               line_width=1.5, legend_label="baseline")
        y.line("t", "v", source=self.src["r"], color="black", line_dash="dotted",
               line_width=1.2, legend_label="r")
        self.main_y = y.line("t", "v", source=self.src["y"], color=MAIN, line_width=2.2,
                             legend_label="y (this design)")
        u.line("t", "v", source=self.src["prev_u"], color="#888888", line_dash="dashed",
               line_width=1.2, legend_label="previous u_sat")
        u.line("t", "v", source=self.src["base_u"], color="#D55E00", line_dash="dotdash",
               line_width=1.2, legend_label="baseline u_sat")
        u.line("t", "v", source=self.src["u"], color="#E69F00", line_width=1.2,
               legend_label="u (command)")
        u.line("t", "v", source=self.src["u_sat"], color=MAIN, line_width=2.0,
               legend_label="u_sat (applied)")
        d.line("t", "v", source=self.src["d"], color="#009E73", line_width=1.8,
               legend_label="disturbance estimate")
        self.diverged = Span(location=0, dimension="height", line_color="#c62828",
                             line_width=2, visible=False)
        y.add_layout(self.diverged)
        hide_empty_legend_items(self.figures)

    @property
    def figures(self):
        return [self.y, self.u, self.d]

    def _set(self, src: ColumnDataSource, ev, channel: str) -> None:
        """Put one channel of an evaluation (``None``: nothing) into ``src``, unless it holds
        that curve already, sample for sample: an unchanged curve is not sent to the
        browser again (the reference, the other controllers and the baseline while a gain
        of the shown controller moves)."""
        if ev is None:
            t = v = None
        else:
            t = ev.result.t
            v = ev.disturbance_estimate() if channel == "d" else ev.result.signals[channel]
        held = self._held.get(id(src), False)
        if held is not False:
            if t is None and held is None:
                return
            if (t is not None and held is not None and np.array_equal(t, held[0])
                    and np.array_equal(v, held[1])):
                return
        src.data = {"t": [], "v": []} if t is None else minmax(t, v)
        self._held[id(src)] = None if t is None else (t, v)

    def show(self, ev, prev=None, base=None, others=None) -> None:
        """Draw an evaluation (and the ghosts: previous design, baseline, the others)."""
        r = ev.result
        for ch in ("y", "r", "u", "u_sat", "d"):
            self._set(self.src[ch], ev, ch)
        for key, e in (("prev", prev), ("base", base)):
            self._set(self.src[f"{key}_y"], e, "y")
            self._set(self.src[f"{key}_u"], e, "u_sat")
        for n, src in self.others.items():
            o = (others or {}).get(n)
            self._set(src, o if n != ev.controller else None, "y")
        if r.status == "diverged" and r.diverged_at is not None:
            self.diverged.location = r.diverged_at
            self.diverged.visible = True
        else:
            self.diverged.visible = False
        hide_empty_legend_items(self.figures)

    def show_band(self, t: np.ndarray | None, lo: np.ndarray | None, hi: np.ndarray | None
                  ) -> None:
        if t is None:
            self.band.data = {"t": [], "lo": [], "hi": []}
            hide_empty_legend_items([self.y])
            return
        a, b = minmax(t, lo), minmax(t, hi)
        # one time base for the area: the union of both thinned grids
        tt = np.union1d(a["t"], b["t"])
        self.band.data = {"t": tt, "lo": np.interp(tt, t, lo), "hi": np.interp(tt, t, hi)}
        hide_empty_legend_items([self.y])


class FrequencyPlots:
    """Bode magnitude and phase, and Nyquist, with the margins marked."""

    def __init__(self) -> None:
        self.mag = _figure("Bode: loop gain |L(jω)|", "dB", "ω [rad/s]", x_axis_type="log")
        self.phase = _figure("Bode: loop phase", "deg", "ω [rad/s]", x_axis_type="log",
                             x_range=self.mag.x_range)
        self.nyq = _figure("Nyquist: L(jω), −1 and unit circle", "Im", "Re",
                           x_range=Range1d(-2.5, 1.5), y_range=Range1d(-2.0, 2.0))
        self.nyq.height = 300
        self.src = ColumnDataSource({"w": [], "db": [], "deg": [], "re": [], "im": []})
        self.mag.line("w", "db", source=self.src, color=MAIN, line_width=2, legend_label="|L|")
        self.mag.add_layout(Span(location=0, dimension="width", line_color="#444",
                                 line_dash="dotted"))
        self.phase.line("w", "deg", source=self.src, color=MAIN, line_width=2,
                        legend_label="∠L")
        self.phase.add_layout(Span(location=-180, dimension="width", line_color="#444",
                                   line_dash="dotted"))
        self.nyq.line("re", "im", source=self.src, color=MAIN, line_width=2,
                      legend_label="L(jω), ω > 0")
        th = np.linspace(0, 2 * np.pi, 200)
        self.nyq.line(np.cos(th), np.sin(th), color="#999", line_dash="dotted",
                      legend_label="unit circle")
        self.nyq.scatter([-1.0], [0.0], marker="x", size=12, color="#c62828",
                         line_width=3, legend_label="−1")
        self.wc = [Span(location=1.0, dimension="height", line_color="#009E73", line_width=2,
                        visible=False) for _ in range(2)]
        self.w180 = [Span(location=1.0, dimension="height", line_color="#D55E00",
                          line_width=2, line_dash="dashed", visible=False) for _ in range(2)]
        for f, a, b in ((self.mag, self.wc[0], self.w180[0]),
                        (self.phase, self.wc[1], self.w180[1])):
            f.add_layout(a)
            f.add_layout(b)
        self.pm_pt = ColumnDataSource({"re": [], "im": []})
        self.nyq.scatter("re", "im", source=self.pm_pt, size=9, color="#009E73",
                         legend_label="gain crossover (Pm)")
        self.gm_pt = ColumnDataSource({"re": [], "im": []})
        self.nyq.scatter("re", "im", source=self.gm_pt, size=9, color="#D55E00",
                         marker="square", legend_label="phase crossover (Gm)")
        hide_empty_legend_items(self.figures)

    @property
    def figures(self):
        return [self.mag, self.phase, self.nyq]

    def show(self, an) -> None:
        if an is None or an.omega is None:
            self.src.data = {"w": [], "db": [], "deg": [], "re": [], "im": []}
            for s in self.wc + self.w180:
                s.visible = False
            self.pm_pt.data = self.gm_pt.data = {"re": [], "im": []}
            hide_empty_legend_items(self.figures)
            return
        w, L = an.omega, an.loop
        with np.errstate(divide="ignore"):
            db = 20 * np.log10(np.abs(L))
        deg = np.degrees(np.unwrap(np.angle(L)))
        self.src.data = {"w": w, "db": db, "deg": deg, "re": L.real, "im": L.imag}
        rep = an.report or {}
        for spans, key, pts in ((self.wc, "gain_crossover_rad_s", self.pm_pt),
                                (self.w180, "phase_crossover_rad_s", self.gm_pt)):
            wx = rep.get(key)
            for s in spans:
                s.visible = wx is not None
                if wx is not None:
                    s.location = wx
            if wx is not None:
                v = np.interp(np.log(wx), np.log(w), L.real), np.interp(np.log(wx), np.log(w),
                                                                         L.imag)
                pts.data = {"re": [v[0]], "im": [v[1]]}
            else:
                pts.data = {"re": [], "im": []}
        hide_empty_legend_items(self.figures)


__all__ = ["FrequencyPlots", "TimePlots", "hide_empty_legend_items", "minmax"]
