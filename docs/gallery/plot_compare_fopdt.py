"""
Compare controllers on a dead-time process
==========================================

The shipped ``fopdt-benchmark``: ``1/(10 s + 1) e^{-2 s}`` under a SIMC PI, a Smith
predictor PI, first-order LADRC and TDE-LADRC.  ``tdeadrc compare fopdt-benchmark`` prints
the same numbers as one table, with who wins on what.
"""

import matplotlib.pyplot as plt

import tdeadrc
from tdeadrc.analysis.freqresp import linearize

scn = tdeadrc.load_scenario("fopdt-benchmark")
runs = tdeadrc.simulate_all(scn)


def fmt(value, spec=".1f"):
    """A metric, or "not settled" when the run has none (see the run status)."""
    return "not settled" if value is None else format(value, spec)


fig, (ax_y, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
for name, res in runs.items():
    m = linearize(scn, name).margins()
    print(f"{name:9s} {res.status}: ITAE {res.metrics['itae']:.1f}, "
          f"settling {fmt(res.metrics['settling_time'])} s, peak |u| {res.metrics['peak_u']:.2f}, "
          f"Pm {m.phase_margin_deg:.0f} deg")
    ax_y.plot(res.t, res.signals["y"], label=name)
    ax_u.plot(res.t, res.signals["u_sat"], label=name)
ax_y.plot(res.t, res.signals["r"], "k:", label="r")
ax_y.legend()
ax_y.set_ylabel("y")
ax_u.set_ylabel("u (applied)")
ax_u.set_xlabel("t [s]")
plt.show()
