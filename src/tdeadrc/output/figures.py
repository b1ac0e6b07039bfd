"""Figures of the paper's experiments (matplotlib, written as PNG).

Each function takes simulation results and a path, draws one figure in the layout of the
paper's figure of the same number, and writes it atomically.  Colours are fixed per
controller so that a reader can compare figures at a glance.

A figure already drawn from the same inputs is copied instead of drawn again
(:mod:`tdeadrc.output.figcache`).  Two things keep a figure cheap to draw (a reproduction writes two dozen): margins are fixed
in inches (:func:`fixed_layout`) instead of being fitted to the text of each figure, which
costs two extra passes over every label; and long time series are thinned to what the
pixel width can show (:func:`tdeadrc.output.plotting.decimate`), keeping each pixel
column's extremes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

# the backend is part of every figure's cache key (rcParams), so it is set on import;
# pyplot itself (a quarter of a second) is imported by the first figure actually drawn
matplotlib.use("Agg")
import numpy as np  # noqa: E402

from .plotting import decimate, figure_columns, fixed_layout  # noqa: E402,F401
from .figcache import cached_figure  # noqa: E402
from .files import save_figure  # noqa: E402

COLORS = {"ADRC-DI": "#1f77b4", "TDE-ADRC": "#d62728", "PESO-ADRC": "#2ca02c",
          "TDE-PESO-ADRC": "#9467bd", "LADRC": "#8c564b", "TDE-LADRC": "#e377c2"}
STYLES = {"ADRC-DI": "--", "PESO-ADRC": "--"}
DPI = 130


def _style(ax, xlabel: str, ylabel: str) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.spines[["top", "right"]].set_visible(False)


def _thin(fig, x, y):
    """``(x, y)`` thinned to the pixel width of ``fig`` (at :data:`DPI`)."""
    return decimate(x, y, figure_columns(fig, DPI))


def _pyplot():
    import matplotlib.pyplot as plt

    return plt


def _finish(fig, path: Path) -> Path:
    out = save_figure(fig, path, dpi=DPI)
    _pyplot().close(fig)
    return out


@cached_figure
def hysteresis_loop(v: np.ndarray, w: np.ndarray, path: Path, title: str) -> Path:
    """Figure 1: hysteresis output ``w`` against input ``v``."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    ax.plot(v, w, color="#1f77b4", lw=1.6)
    ax.axhline(0, color="k", lw=0.5)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_title(title, fontsize=10)
    _style(ax, "input v", "output w(v)")
    fixed_layout(fig, left=0.75, right=0.2, bottom=0.55, top=0.5)
    return _finish(fig, path)


@cached_figure
def responses(results: Mapping[str, object], names: Sequence[str], path: Path, title: str,
              zoom: tuple[float, float] | None = None, channel: str = "y",
              ylabel: str = "output y") -> Path:
    """Step responses (or another channel) of ``names`` against time, with the reference.

    ``zoom = (t0, t1)`` adds an inset panel on that interval (as the paper's zoomed plots).
    Controllers whose run did not converge are labelled with their status (a run stopped
    at the divergence bound is drawn up to that instant).
    """
    plt = _pyplot()
    ncols = 2 if zoom else 1
    fig, axes = plt.subplots(1, ncols, figsize=(6.4 * ncols if ncols == 1 else 11.5, 4.2),
                             squeeze=False)
    for col, ax in enumerate(axes[0]):
        first = None
        for name in names:
            res = results.get(name)
            if res is None:
                continue
            first = first or res
            t = res.t
            sig = res.signals.get(channel)
            if sig is None:
                continue
            label = name if res.converged else f"{name} ({res.status_text()})"
            if col == 1:
                m = (t >= zoom[0]) & (t <= zoom[1])
                t, sig = t[m], sig[m]
            ax.plot(*_thin(fig, t, sig), STYLES.get(name, "-"), color=COLORS.get(name), lw=1.4,
                    label=label)
            sat = res.signals.get("u_sat")
            if channel == "u" and sat is not None and not np.array_equal(sat, res.signals["u"]):
                # the actuator got less than the command: show what it got
                sat = sat[m] if col == 1 else sat
                ax.plot(*_thin(fig, t, sat), ":", color=COLORS.get(name), lw=1.2,
                        label=f"{name}: u_sat (limited)")
        if channel == "y" and first is not None:
            ref_t = first.scenario.reference
            t_end = first.scenario.simulation.t_final
            lo, hi = (0, t_end) if col == 0 else zoom
            ax.plot([max(lo, ref_t.t_start), hi], [ref_t.amplitude] * 2, ":", color="k", lw=1,
                    label="reference")
        _style(ax, "time (s)", ylabel)
        if col == 1:
            ax.set_title(f"zoom {zoom[0]:g}–{zoom[1]:g} s", fontsize=9)
    axes[0][0].set_title(title, fontsize=10)
    axes[0][0].legend(fontsize=8, loc="best")
    fixed_layout(fig, left=0.75, right=0.2, bottom=0.55, top=0.35, wspace=0.8, ncols=ncols)
    return _finish(fig, path)


@cached_figure
def delay_sweep(results: Mapping[float, object], path: Path, title: str) -> Path:
    """Figures 14-15: responses of one controller for several plant delays ``tau_s``.

    Left: the responses on the scale of the reference; right: the full range, so that a
    run that oscillates or diverges is visible without flattening the others.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12.0, 4.2))
    cmap = plt.get_cmap("viridis")
    taus = sorted(results)
    first = results[taus[0]]
    amp = first.scenario.reference.amplitude
    for ax in axes:
        for i, tau in enumerate(taus):
            res = results[tau]
            label = f"τs = {tau:.2f} s" + ("" if res.converged else f" ({res.status})")
            ax.plot(*_thin(fig, res.t, res.y), color=cmap(i / max(1, len(taus) - 1)), lw=1.1,
                    label=label)
        ax.plot([0, first.scenario.simulation.t_final], [amp] * 2, ":", color="k", lw=1,
                label="reference")
        _style(ax, "time (s)", "output y")
    lo, hi = sorted((-0.1 * amp, 1.8 * amp))
    axes[0].set_ylim(lo, hi)
    axes[0].set_title(title, fontsize=10)
    axes[1].set_title("full range", fontsize=9)
    axes[0].legend(fontsize=8, ncol=2, loc="lower right")
    fixed_layout(fig, left=0.75, right=0.2, bottom=0.55, top=0.35, wspace=0.8, ncols=2)
    return _finish(fig, path)


@cached_figure
def comparison_bars(rows: Sequence[tuple[str, float | None, float | None]], path: Path,
                    title: str) -> Path:
    """Ours against the paper, one bar pair per table entry (relative difference on top)."""
    plt = _pyplot()
    labels = [r[0] for r in rows]
    ours = np.array([np.nan if r[1] is None else r[1] for r in rows], dtype=float)
    paper = np.array([np.nan if r[2] is None else r[2] for r in rows], dtype=float)
    rel = (ours - paper) / np.abs(paper) * 100.0
    fig, ax = plt.subplots(figsize=(max(6.0, 0.5 * len(rows) + 2), 4.0))
    colors = ["#2ca02c" if abs(x) <= 5 else "#ff7f0e" if abs(x) <= 20 else "#d62728"
              for x in np.nan_to_num(rel, nan=1e9)]
    ax.bar(np.arange(len(rows)), np.nan_to_num(rel, nan=0.0), color=colors)
    ax.axhspan(-5, 5, color="#2ca02c", alpha=0.08)
    ax.axhline(0, color="k", lw=0.6)
    angle = 60.0
    ax.set_xticks(np.arange(len(rows)), labels, rotation=angle, ha="right", fontsize=7)
    ax.set_title(title, fontsize=10)
    _style(ax, "", "ours vs paper (%)")
    # room for the slanted labels: their extent from their widths (measured, not laid out)
    from matplotlib.font_manager import FontProperties

    renderer = fig.canvas.get_renderer()
    prop = FontProperties(size=7)
    sizes = [renderer.get_text_width_height_descent(lab, prop, ismath=False)[:2]
             for lab in labels]
    c, s = np.cos(np.radians(angle)), np.sin(np.radians(angle))
    tick_gap = 0.12   # tick length and pad [in]
    bottom = max([(w * s + h * c) / fig.dpi for w, h in sizes], default=0.0) + tick_gap + 0.1
    # the first labels reach left of the axes: keep them inside the figure
    fw = fig.get_figwidth()
    x0, x1 = ax.get_xlim()
    left = 0.8
    for _ in range(2):
        scale = (fw - left - 0.2) / (x1 - x0)   # inches per bar
        over = max([(w * c + h * s) / fig.dpi - (k - x0) * scale
                    for k, (w, h) in enumerate(sizes)], default=0.0)
        left = max(0.8, over + 0.1)
    fixed_layout(fig, left=left, right=0.2, bottom=bottom, top=0.35)
    return _finish(fig, path)


@cached_figure
def output_and_control(results: Mapping[str, object], path: Path, title: str) -> Path:
    """One figure, two panels: the output ``y`` (with the reference) and the command ``u``
    of every run in ``results`` (a side-by-side comparison of controllers)."""
    plt = _pyplot()
    fig, (ay, au) = plt.subplots(2, 1, figsize=(7.0, 6.4), sharex=True)
    first = None
    for i, (name, res) in enumerate(results.items()):
        first = first or res
        color = plt.get_cmap("tab10")(i % 10)
        label = name if res.status != "diverged" else f"{name} (diverged at {res.diverged_at:.2f} s)"
        ay.plot(*_thin(fig, res.t, res.signals["y"]), color=color, lw=1.3, label=label)
        au.plot(*_thin(fig, res.t, res.signals["u"]), color=color, lw=1.1, label=name)
    if first is not None:
        ref = first.scenario.reference
        ay.plot([ref.t_start, first.scenario.simulation.t_final], [ref.amplitude] * 2, ":",
                color="k", lw=1, label="reference")
    _style(ay, "", "output y")
    _style(au, "time (s)", "controller output u")
    ay.set_title(title, fontsize=10)
    ay.legend(fontsize=8, loc="best")
    fixed_layout(fig, left=0.75, right=0.2, bottom=0.55, top=0.35, hspace=0.3, nrows=2)
    return _finish(fig, path)
