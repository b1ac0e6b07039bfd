"""Cheap figures: fixed margins, and long time series thinned to what a reader can see.

Nothing here imports matplotlib (callers keep their backend).  :func:`fixed_layout` places
the subplot grid with margins given in inches, in place of fitting them to every label of
the figure (``tight_layout``, constrained layout), which costs more than drawing it.

A 40 s run at 1 ms has 40 001 samples; a figure panel is some hundreds of pixels wide, so
most samples fall on a pixel column shared with many others and only that column's
extremes show.  :func:`decimate` keeps, for each of ``columns`` equal slices of the x
range, the first and last sample and the ones holding the smallest and the largest value,
in their original order: the line drawn through them covers in each column the same
vertical span as the full series (peaks and overshoots stay), enters and leaves it at the
same points, and starts and ends where the series does.

Only plotting uses this; every number written to a table comes from the full series.

A log axis has some eight minor ticks per decade, and matplotlib builds each as an artist
of its own (two marks, a grid line, two labels) at every drawing; over a few decades that
is most of the cost of a figure.  :func:`flat_minor_ticks` draws the same unlabelled minor
marks and grid lines as one line each.
"""

from __future__ import annotations

import numpy as np


def figure_columns(fig, dpi: float) -> int:
    """Number of x slices for a series drawn in ``fig`` saved at ``dpi``: the figure's
    width in pixels, so a slice is narrower than a pixel of any axes in it."""
    return int(np.ceil(fig.get_figwidth() * dpi))


def decimate(x: np.ndarray, y: np.ndarray, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """Keep, per x slice, the first, last, smallest and largest sample (see module doc).

    Parameters
    ----------
    x : ndarray, shape (N,)
        Abscissae, non-decreasing (time [s]).
    y : ndarray, shape (N,)
        Values; non-finite samples are all kept, with their neighbours, so a gap in the
        line stays where it is.
    columns : int
        Number of equal slices of ``[x[0], x[-1]]`` (at least 1).

    Returns
    -------
    x, y : ndarray
        The kept samples in their original order; the inputs themselves when there are at
        most ``4 * columns`` samples (nothing to gain) or ``x`` is not usable as slices
        (not finite, or decreasing somewhere).
    """
    x = np.asarray(x)
    y = np.asarray(y)
    n = x.shape[0]
    if n <= 4 * columns or n != y.shape[0] or columns < 1:
        return x, y
    x0, x1 = float(x[0]), float(x[-1])
    # (a NaN in x fails the comparisons too)
    if not (x1 > x0 and np.isfinite(x1 - x0) and (np.diff(x) >= 0).all()):
        return x, y
    col = np.minimum(((x - x0) * (columns / (x1 - x0))).astype(np.int64), columns - 1)
    # x is sorted, so each column is one run of consecutive samples
    starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
    ends = np.r_[starts[1:], n] - 1
    finite = np.isfinite(y)
    lo = np.minimum.reduceat(np.where(finite, y, np.inf), starts)
    hi = np.maximum.reduceat(np.where(finite, y, -np.inf), starts)
    keep = np.zeros(n, dtype=bool)
    keep[starts] = True
    keep[ends] = True
    # the first sample of each column equal to its minimum / maximum
    run_of = np.repeat(np.arange(starts.shape[0]), np.diff(np.r_[starts, n]))
    for ext in (lo, hi):
        hit = finite & (y == ext[run_of])
        first = np.flatnonzero(hit)
        if first.size:
            # one index per column: the first hit of each run
            firsts = first[np.r_[True, run_of[first[1:]] != run_of[first[:-1]]]]
            keep[firsts] = True
    if not finite.all():
        bad = ~finite
        keep |= bad
        keep[1:] |= bad[:-1]
        keep[:-1] |= bad[1:]
    idx = np.flatnonzero(keep)
    return x[idx], y[idx]


def fixed_layout(fig, left: float = 0.8, right: float = 0.2, bottom: float = 0.6,
                 top: float = 0.4, wspace: float = 0.0, hspace: float = 0.0,
                 ncols: int = 1, nrows: int = 1) -> None:
    """Place the subplot grid with fixed margins and gaps, all in inches.

    The defaults leave room for tick labels of up to five characters and an axis label on
    the left and bottom, and a one-line title on top.  ``wspace``/``hspace`` are the gaps
    between the ``ncols`` columns / ``nrows`` rows of the grid.
    """
    w, h = fig.get_size_inches()
    width = w - left - right
    height = h - bottom - top
    aw = (width - (ncols - 1) * wspace) / ncols
    ah = (height - (nrows - 1) * hspace) / nrows
    fig.subplots_adjust(left=left / w, right=1.0 - right / w, bottom=bottom / h,
                        top=1.0 - top / h, wspace=wspace / aw if ncols > 1 else None,
                        hspace=hspace / ah if nrows > 1 else None)


def flat_minor_ticks(ax, which: str = "both") -> None:
    """Draw the unlabelled minor ticks of ``ax`` (or of every axes of a figure) as one
    marker line and one grid line.

    Call it when the axes are complete (scales, data, grid): the view limits are frozen
    at their autoscaled values, the minor locations that matplotlib would draw are taken
    from the axis (those under a major tick dropped, those outside the view too), and
    the marks and the grid lines are drawn with the properties of the axis' own minor
    tick, which is then switched off.  An axis whose minor ticks carry a label (a log
    axis spanning about a decade or less) is left as it is, as is one without minor
    ticks.

    Parameters
    ----------
    ax : matplotlib.axes.Axes or matplotlib.figure.Figure
        The axes, or a figure whose axes (colour bars included) are all treated.
    which : {"x", "y", "both"}
        The axes' axis (or both) to treat.
    """
    from matplotlib.figure import FigureBase
    from matplotlib.lines import Line2D
    from matplotlib.ticker import NullLocator

    if isinstance(ax, FigureBase):
        for a in ax.axes:
            flat_minor_ticks(a, which)
        return
    for name in ("x", "y") if which == "both" else (which,):
        axis = ax.xaxis if name == "x" else ax.yaxis
        lo, hi = sorted(axis.get_view_interval())
        locs = np.asarray(axis.get_minorticklocs(), dtype=float)
        locs = locs[(locs >= lo) & (locs <= hi)]
        if locs.size == 0:
            continue
        fmt = axis.get_minor_formatter()
        fmt.set_locs(locs)
        if any(fmt(v, i) for i, v in enumerate(locs)):
            continue                    # labelled minor ticks: matplotlib draws them
        # freeze the view first: the new lines must not move it
        (ax.set_xlim if name == "x" else ax.set_ylim)(axis.get_view_interval())
        proto = axis.get_minor_ticks(1)[0]
        zorder = axis.get_zorder()
        # in the order a tick draws its parts
        for line, seg in ((proto.gridline, True), (proto.tick1line, False),
                          (proto.tick2line, False)):
            if not line.get_visible():
                continue
            if seg:
                # one polyline: a segment across the axes per location, NaN between them
                a = np.repeat(locs, 3)
                a[2::3] = np.nan
                b = np.tile([0.0, 1.0, np.nan], locs.size)
            else:
                a = locs
                b = np.full(locs.size, line.get_ydata()[0] if name == "x"
                            else line.get_xdata()[0], dtype=float)
            xy = (a, b) if name == "x" else (b, a)
            flat = Line2D(*xy)
            flat.update_from(line)      # colour, width, style, alpha, marker and its size
            flat.set_data(*xy)
            flat.set_transform(line.get_transform())
            flat.set_zorder(zorder)
            ax.add_artist(flat)
            # as matplotlib's own: grid lines clipped to the axes, marks outside them
            if seg:
                flat.set_clip_path(ax.patch)
            else:
                flat.set_clip_on(False)
        axis.set_minor_locator(NullLocator())
