"""Figures of the stability analysis: Bode plot with the margins marked, and Nyquist plot."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..output.figcache import cached_figure
from .freqresp import LinearLoop
from .margins import Margins

_COLORS = {"ADRC-DI": "#1f77b4", "TDE-ADRC": "#d62728", "PESO-ADRC": "#2ca02c",
           "TDE-PESO-ADRC": "#9467bd"}


def _label_side(x: float, w: np.ndarray) -> tuple[int, str]:
    """Offset [points] and alignment of a margin label at frequency ``x`` on the log axis
    spanning ``w``: to the right of its mark in the left part of the axis, to the left in
    the right part, so that a label near the right end stays inside its plot."""
    frac = math.log(x / w[0]) / math.log(w[-1] / w[0])
    return (6, "left") if frac < 0.6 else (-6, "right")


@cached_figure
def stability_figure(loop: LinearLoop, margins: Margins, path: Path, title: str,
                     paper: dict[str, float] | None = None) -> Path:
    """Bode plot of ``L`` with every margin marked, and its Nyquist plot with −1.

    The closed-loop ``T_ry`` (what the paper-style numbers are read from) is drawn dashed
    in the Bode plot for comparison.  Written atomically as PNG.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..output.plotting import fixed_layout, flat_minor_ticks
    from ..output.files import save_figure

    marks = list(margins.gain_crossovers) + list(margins.phase_crossovers[:1])
    w_top = min(math.pi / loop.dt, max(100.0, 3.0 * max(marks, default=30.0)))
    w = np.geomspace(1e-2, w_top, 3000)
    # the Nyquist curve's frequencies: a decade below the Bode plot's, then the same; the
    # loop is evaluated once for both (its value at a frequency does not depend on the
    # other frequencies of the call)
    wn = np.concatenate([np.geomspace(1e-3, 1e-2, 50, endpoint=False), w])
    Ln = loop.loop(wn)
    L = Ln[50:]
    T = loop.closed_loop(w)
    col = _COLORS.get(loop.controller.structure, "k")
    fig = plt.figure(figsize=(11, 5.2))
    gs = fig.add_gridspec(2, 2, width_ratios=[1.25, 1.0])
    am, ap, an = fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[:, 1])
    am.semilogx(w, 20 * np.log10(np.abs(L)), color=col, label="loop L (plant input)")
    am.semilogx(w, 20 * np.log10(np.abs(T)), color="0.5", ls="--",
                label="closed loop r→y (paper-style)")
    am.axhline(0.0, color="k", lw=0.7)
    ph = np.degrees(np.unwrap(np.angle(L)))
    # shift the unwrapped phase so that it starts within (-360, 0] like a Bode plot would
    ph -= 360.0 * math.ceil(ph[0] / 360.0)
    ap.semilogx(w, ph, color=col)
    for k in range(int(math.floor(ph.min() / 360.0 - 0.5)), 1):
        ap.axhline(-180.0 + 360.0 * k, color="k", lw=0.5, alpha=0.5)
    unstable = margins.closed_loop_stable is False
    for i, (wc, pm, dm) in enumerate(zip(margins.gain_crossovers, margins.phase_margins_deg,
                                         margins.delay_margins_s)):
        if w[0] <= wc <= w[-1]:
            am.axvline(wc, color=col, lw=0.8, ls=":")
            ap.axvline(wc, color=col, lw=0.8, ls=":")
            pc = np.interp(np.log(wc), np.log(w), ph)
            ap.plot([wc, wc], [pc - pm, pc], color="k", lw=2.0)
            dm_txt = "no DM (closed loop unstable)" if unstable else f"DM {dm:.3g} s"
            dx, ha = _label_side(wc, w)
            # below its mark when the mark is near the top of the axis, so it stays inside
            y0, y1 = ap.get_ylim()
            dy, va = ((-8 - 26 * i, "top") if (pc - y0) > 0.7 * (y1 - y0)
                      else (6 - 26 * i, "baseline"))
            ap.annotate(f"Pm {pm:.1f}° @ {wc:.3g} rad/s\n{dm_txt}", (wc, pc),
                        textcoords="offset points", xytext=(dx, dy), ha=ha, va=va,
                        fontsize=8)
    for i, (wp, gm) in enumerate(zip(margins.phase_crossovers[:2],
                                     margins.gain_margins_db[:2])):
        if w[0] <= wp <= w[-1] and math.isfinite(gm):
            am.plot([wp, wp], [0.0, -gm], color="k", lw=2.0)
            dx, ha = _label_side(wp, w)
            am.annotate(f"Gm {gm:.2f} dB @ {wp:.3g} rad/s", (wp, -gm),
                        textcoords="offset points", xytext=(dx, -12 - 12 * i), ha=ha,
                        fontsize=8)
    am.set_ylabel("|L| [dB]")
    am.legend(fontsize=8, loc="lower left")
    ap.set_ylabel("∠L [deg]")
    ap.set_xlabel("ω [rad/s]")
    for ax in (am, ap):
        ax.grid(True, which="both", alpha=0.3)
    # Nyquist: positive and mirrored negative frequencies, zoomed on the critical region
    an.plot(Ln.real, Ln.imag, color=col, label="ω > 0")
    an.plot(Ln.real, -Ln.imag, color=col, ls="--", alpha=0.6, label="ω < 0")
    an.plot([-1.0], [0.0], "r+", ms=14, mew=2, label="−1")
    th = np.linspace(0, 2 * np.pi, 200)
    an.plot(np.cos(th), np.sin(th), color="0.6", lw=0.6)
    lim = 3.0
    an.set_xlim(-lim, lim)
    an.set_ylim(-lim, lim)
    an.set_aspect("equal")
    an.axhline(0, color="k", lw=0.5)
    an.axvline(0, color="k", lw=0.5)
    verdict = ("stable" if margins.closed_loop_stable else
               "UNSTABLE" if margins.closed_loop_stable is False else "undetermined")
    an.set_title(f"Nyquist: N = {margins.nyquist_encirclements}, "
                 f"P = {margins.open_loop_unstable_poles} → closed loop {verdict}", fontsize=9)
    an.set_xlabel("Re L")
    an.set_ylabel("Im L")
    an.legend(fontsize=8, loc="lower right")
    an.grid(True, alpha=0.3)
    sub = title
    if paper:
        sub += (f"\n(paper: Gm {paper['gain_margin_db']} dB @ {paper['phase_crossover_rad_s']}"
                f" rad/s, Pm {paper['phase_margin_deg']:g}° @ "
                f"{paper['gain_crossover_rad_s']} rad/s, DM {paper['delay_margin_s']} s)")
    fig.suptitle(sub, fontsize=10)
    # fixed margins [in] (fitting them to the text costs more than drawing the figure):
    # the title's lines on top, the Bode plots' x labels between them
    fixed_layout(fig, left=0.85, right=0.2, bottom=0.55, top=0.4 + 0.18 * (sub.count("\n") + 1),
                 wspace=0.75, hspace=0.45, ncols=2, nrows=2)
    # the Bode plots' minor ticks (some forty each) as one line each: cheaper to draw
    for ax in (am, ap):
        flat_minor_ticks(ax, "x")
    out = save_figure(fig, path, dpi=120)
    plt.close(fig)
    return out


# ---- report part for `tdeadrc reproduce` --------------------------------------------------
