"""Thinning of plotted series (tdeadrc.output.plotting.decimate), against a brute-force
transcription: slice the x range into equal columns one sample at a time, and collect each
column's first, last, smallest and largest sample with plain Python loops.  Minor ticks
drawn as one line (flat_minor_ticks), against matplotlib drawing its own ticks."""

import math

import numpy as np
import pytest

from tdeadrc.output.plotting import decimate, fixed_layout, flat_minor_ticks


def brute_columns(x, y, columns):
    """column -> list of (x, y) of its samples, in order (samples by plain arithmetic)."""
    x0, x1 = float(x[0]), float(x[-1])
    out = {}
    for xi, yi in zip(x.tolist(), y.tolist()):
        c = min(int((xi - x0) * (columns / (x1 - x0))), columns - 1)
        out.setdefault(c, []).append((xi, yi))
    return out


def as_pairs(x, y):
    return list(zip(np.asarray(x).tolist(), np.asarray(y).tolist()))


def series(kind, n, rng):
    t = np.linspace(0.0, 40.0, n)
    if kind == "smooth":
        return t, 1.0 - np.exp(-t) * np.cos(3.0 * t)
    if kind == "noise":
        return t, rng.standard_normal(n)
    if kind == "spikes":          # isolated one-sample peaks: an overshoot must survive
        y = np.zeros(n)
        y[rng.choice(n, 25, replace=False)] = rng.uniform(-50, 50, 25)
        return t, y
    if kind == "steps":           # plateaus: ties for the extremes
        return t, np.round(np.sin(t) * 3.0)
    if kind == "uneven":          # irregular sampling
        return np.sort(rng.uniform(0.0, 5.0, n)), rng.standard_normal(n).cumsum()
    raise ValueError(kind)


@pytest.mark.parametrize("kind", ["smooth", "noise", "spikes", "steps", "uneven"])
@pytest.mark.parametrize("columns", [1, 7, 300, 832])
def test_keeps_every_column_extreme_and_the_ends(kind, columns):
    rng = np.random.default_rng(5)
    x, y = series(kind, 40001, rng)
    xd, yd = decimate(x, y, columns)
    kept = as_pairs(xd, yd)
    full = as_pairs(x, y)
    # a subsequence of the samples, in their order
    it = iter(full)
    assert all(any(p == q for q in it) for p in kept)
    assert kept[0] == full[0] and kept[-1] == full[-1]
    kept_set = set(kept)
    for c, pts in brute_columns(x, y, columns).items():
        ys = [p[1] for p in pts]
        lo, hi = min(ys), max(ys)
        assert pts[0] in kept_set and pts[-1] in kept_set, (c, "first/last")
        assert any(p in kept_set for p in pts if p[1] == lo), (c, "min")
        assert any(p in kept_set for p in pts if p[1] == hi), (c, "max")
        # and nothing else: at most four samples per column
        assert sum(p in kept_set for p in pts) <= 4
    assert len(kept) <= 4 * columns


def test_line_covers_the_same_range_per_column():
    # what a reader sees: the vertical span of each column is the series' own
    rng = np.random.default_rng(1)
    x, y = series("noise", 20000, rng)
    xd, yd = decimate(x, y, 500)
    full = brute_columns(x, y, 500)
    thin = brute_columns(xd, yd, 500)
    assert sorted(full) == sorted(thin)
    for c in full:
        assert min(p[1] for p in thin[c]) == min(p[1] for p in full[c])
        assert max(p[1] for p in thin[c]) == max(p[1] for p in full[c])


@pytest.mark.parametrize("n,columns", [(0, 10), (1, 10), (40, 10), (4000, 1000)])
def test_short_input_returned_unchanged(n, columns):
    x = np.linspace(0.0, 1.0, n)
    y = np.sin(7 * x)
    xd, yd = decimate(x, y, columns)
    assert xd is x and yd is y


def test_unusable_abscissae_returned_unchanged():
    y = np.arange(1000.0)
    for x in (np.r_[np.arange(500.0), np.arange(500.0)],       # goes back
              np.full(1000, 2.0),                              # no range
              np.r_[np.arange(999.0), math.nan]):              # not finite
        xd, yd = decimate(x, y, 10)
        assert xd is x and yd is y


def test_gaps_stay_where_they_are():
    x = np.linspace(0.0, 10.0, 10001)
    y = np.sin(x)
    y[3000:3500] = np.nan        # e.g. a run drawn only up to some instant, then resumed
    y[7000] = np.inf
    xd, yd = decimate(x, y, 50)
    bad = ~np.isfinite(y)
    # every non-finite sample and both neighbours of each are kept
    want = set(np.flatnonzero(bad)) | set(np.flatnonzero(bad) - 1) | set(np.flatnonzero(bad) + 1)
    kept_x = set(xd.tolist())
    assert all(x[i] in kept_x for i in want)
    # finite extremes per column are still found next to the gap
    for c, pts in brute_columns(x, y, 50).items():
        fin = [p for p in pts if math.isfinite(p[1])]
        if fin:
            assert max(p[1] for p in fin) in set(yd[np.isin(xd, [p[0] for p in fin])])


def test_fixed_layout_margins_in_inches():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(10.0, 5.0))
    fixed_layout(fig, left=1.0, right=0.5, bottom=0.6, top=0.4, wspace=0.8, hspace=0.5,
                 ncols=3, nrows=2)
    boxes = np.array([[a.get_position().bounds for a in row] for row in axes])
    plt.close(fig)
    # (x0, y0, w, h) as fractions of the figure; back to inches
    x0 = boxes[..., 0] * 10.0
    y0 = boxes[..., 1] * 5.0
    w = boxes[..., 2] * 10.0
    h = boxes[..., 3] * 5.0
    assert x0[0, 0] == pytest.approx(1.0)
    assert x0[0, 2] + w[0, 2] == pytest.approx(10.0 - 0.5)
    assert y0[1, 0] == pytest.approx(0.6)
    assert y0[0, 0] + h[0, 0] == pytest.approx(5.0 - 0.4)
    assert x0[0, 1] - (x0[0, 0] + w[0, 0]) == pytest.approx(0.8)
    assert y0[0, 0] - (y0[1, 0] + h[1, 0]) == pytest.approx(0.5)


def _render(build, flatten, which="both"):
    """RGBA pixels of the figure ``build()`` makes, with or without flat minor ticks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = build(plt)
    if flatten is True:
        flat_minor_ticks(ax, which)
    elif flatten == "drop":
        from matplotlib.ticker import NullLocator

        ax.xaxis.set_minor_locator(NullLocator())
        ax.yaxis.set_minor_locator(NullLocator())
    fig.canvas.draw()
    px = np.asarray(fig.canvas.buffer_rgba()).copy()
    locators = (type(ax.xaxis.get_minor_locator()).__name__,
                type(ax.yaxis.get_minor_locator()).__name__)
    lims = (ax.get_xlim(), ax.get_ylim())
    plt.close(fig)
    return px, locators, lims


def _bode_like(plt):
    fig, ax = plt.subplots(figsize=(5.0, 3.0), dpi=100)
    w = np.geomspace(1e-2, 3e3, 500)
    ax.semilogx(w, -20 * np.log10(np.abs(1j * w + 1.0)), color="C0")
    ax.grid(True, which="both", alpha=0.3)
    return fig, ax


def _loglog_inout(plt):
    fig, ax = plt.subplots(figsize=(4.0, 3.0), dpi=100)
    x = np.geomspace(1e-3, 1e2, 50)
    ax.loglog(x, 1.0 / (1.0 + x * x), "o-", ms=3)
    ax.tick_params(which="minor", direction="inout", top=True, right=True, length=5)
    ax.grid(True, which="minor", color="r", ls=":", lw=0.8)
    return fig, ax


def _linear_minor(plt):
    fig, ax = plt.subplots(figsize=(4.0, 3.0), dpi=100)
    ax.plot([0.0, 1.0, 3.0], [2.0, -1.0, 4.0])
    ax.minorticks_on()
    ax.grid(True, which="both")
    return fig, ax


@pytest.mark.parametrize("build", [_bode_like, _loglog_inout, _linear_minor])
def test_flat_minor_ticks_draw_what_matplotlib_draws(build):
    own, loc_own, lims_own = _render(build, False)
    flat, loc_flat, lims_flat = _render(build, True)
    dropped, _, _ = _render(build, "drop")
    # the figure shows minor ticks at all (else the comparison proves nothing) ...
    assert (own != dropped).any()
    # ... and they are the same pixels; the view did not move; matplotlib's are off
    assert np.array_equal(own, flat)
    assert lims_flat == lims_own
    assert loc_own != ("NullLocator", "NullLocator")
    assert "NullLocator" in loc_flat


def test_flat_minor_ticks_leave_labelled_minor_ticks_alone():
    def narrow(plt):
        # less than a decade: matplotlib labels the minor ticks of a log axis
        fig, ax = plt.subplots(figsize=(4.0, 3.0), dpi=100)
        ax.semilogy([0.0, 1.0], [2.0, 7.0])
        return fig, ax

    own, _, _ = _render(narrow, False)
    flat, locators, _ = _render(narrow, True, "y")
    assert locators[1] == "LogLocator"
    assert np.array_equal(own, flat)
