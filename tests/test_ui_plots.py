"""Display thinning of the tuner's time plots: every bucket's extremes are kept, in time
order, and a curve already shown is not sent again."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("bokeh")

from tdeadrc.ui.plots import TimePlots, minmax  # noqa: E402


@pytest.mark.parametrize("n", [7, 2000, 12345, 40001])
def test_minmax_keeps_each_buckets_extremes_in_time_order(n):
    rng = np.random.default_rng(n)
    t = np.linspace(0.0, 40.0, n)
    v = rng.standard_normal(n).cumsum()
    v[n // 3] = 50.0   # a one-sample spike must survive
    buckets = 1000
    d = minmax(t, v, buckets)
    assert d["t"].dtype == np.float32 and d["v"].dtype == np.float32
    assert np.all(np.diff(d["t"]) >= 0)
    assert d["t"][0] == np.float32(t[0]) and d["t"][-1] == np.float32(t[-1])
    assert len(d["t"]) <= 2 * buckets + 2 + int(np.ceil(n / buckets))
    shown = set(zip(d["t"].tolist(), d["v"].tolist()))
    # reference: a plain loop over the same buckets
    size = int(np.ceil(n / buckets)) if n > 2 * buckets else 1
    for i0 in range(0, n, size):
        seg = v[i0:i0 + size]
        for j in (i0 + int(np.argmin(seg)), i0 + int(np.argmax(seg))):
            assert (float(np.float32(t[j])), float(np.float32(v[j]))) in shown
    assert d["v"].max() == np.float32(v.max()) and d["v"].min() == np.float32(v.min())


class _Result:
    def __init__(self, y):
        self.t = np.linspace(0.0, 1.0, y.size)
        self.signals = {"y": y, "r": np.ones_like(y), "u": 2 * y, "u_sat": 2 * y}
        self.status, self.diverged_at, self.name = "converged", None, "A"


class _Ev:
    def __init__(self, y, name="A"):
        self.result, self.controller = _Result(y), name

    def disturbance_estimate(self):
        return np.zeros_like(self.result.signals["y"])


def test_a_curve_already_shown_is_not_sent_again():
    tp = TimePlots(["A", "B"])
    a = _Ev(np.sin(np.linspace(0, 9, 5000)))
    b = _Ev(np.cos(np.linspace(0, 9, 5000)), "B")
    tp.show(a, others={"A": a, "B": b})
    held = {k: s.data for k, s in tp.src.items()}
    other = tp.others["B"].data
    a2 = _Ev(1.5 * a.result.signals["y"])        # a new design: y and u change, r does not
    tp.show(a2, prev=a, others={"A": a2, "B": b})
    assert tp.src["r"].data is held["r"]          # same reference: not sent again
    assert tp.others["B"].data is other           # the other controller: unchanged
    assert tp.src["y"].data is not held["y"]
    np.testing.assert_array_equal(tp.src["prev_y"].data["v"], held["y"]["v"])
    assert len(tp.others["A"].data["t"]) == 0     # the shown controller is not a ghost
