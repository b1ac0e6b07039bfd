"""
Compare controllers on a dead-time process
==========================================

The shipped ``fopdt-benchmark``: ``1/(10 s + 1) e^{-2 s}`` under a SIMC PI, a Smith
predictor PI, first-order LADRC and TDE-LADRC.  ``tdeadrc compare fopdt-benchmark`` prints
the same numbers as one table, with who wins on what.  Each line is labelled with its run
status: a run that leaves the divergence bound stops there and has no indices.
"""

import matplotlib.pyplot as plt

import tdeadrc
from tdeadrc.analysis.freqresp import linearize

scn = tdeadrc.load_scenario("fopdt-benchmark")
runs = tdeadrc.simulate_all(scn)


def fmt(value, spec=".1f"):
    """A metric, or "none" when the run has none (see the run status)."""
    return "none" if value is None else format(value, spec)


fig, (ax_y, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
for name, res in runs.items():
    m = linearize(scn, name).margins()
    print(f"{name:9s} {res.status}: ITAE {fmt(res.metrics.get('itae'))}, "
          f"settling {fmt(res.metrics.get('settling_time'))} s, "
          f"peak |u| {fmt(res.metrics.get('peak_u'), '.2f')}, "
          f"Pm {fmt(m.phase_margin_deg, '.0f')} deg, closed loop stable: {m.closed_loop_stable}")
    ax_y.plot(res.t, res.signals["y"], label=f"{name} ({res.status})")
    ax_u.plot(res.t, res.signals["u_sat"], label=name)
ax_y.plot(res.t, res.signals["r"], "k:", label="r")
ax_y.legend()
ax_y.set_ylim(-0.2, 1.8)
ax_y.set_ylabel("y")
ax_u.set_ylim(-2, 6)
ax_u.set_ylabel("u (applied)")
ax_u.set_xlabel("t [s]")
fig.tight_layout()
plt.show()
