"""
Verify: the delay margin against the simulated loop
===================================================

The delay margin of the linearised loop (exact delays, no Padé) predicts how much extra
plant delay the loop tolerates.  Here it is checked the way the test suite checks it: the
nonlinear simulation is run with the plant's output delay lengthened, and the smallest
extra delay at which the run stops converging is found by bisection
(:func:`tdeadrc.analysis.stability.simulated_delay_margin`).  The DC motor of the recipe
is linear, so the two should agree to about a sample.  At the margin itself the loop is
on the edge of stability: its oscillation neither grows nor decays, which the bisection
(it asks whether the envelope grows) counts as holding and the run status, judged on the
end of a short run, calls ``oscillating``.
"""

import warnings

import matplotlib.pyplot as plt

import tdeadrc
from tdeadrc.analysis.freqresp import linearize
from tdeadrc.blocks.delay import RoundedDelayWarning
from tdeadrc.analysis.stability import simulated_delay_margin, with_extra_delay

# the trial delays are rounded to whole samples, on purpose: no need to warn about it
warnings.simplefilter("ignore", RoundedDelayWarning)

scn = tdeadrc.load_scenario("dc-motor")
name = "LADRC"
dm = linearize(scn, name).margins().delay_margin_s
sweep = simulated_delay_margin(scn, name, predicted_s=dm, t_final=6.0)
print(f"delay margin of the linear model: {1e3 * dm:.1f} ms")
print(f"simulation: holds up to {1e3 * sweep.last_converging_s:.1f} ms extra delay, "
      f"not at {1e3 * sweep.simulated_s:.1f} ms")

fig, ax = plt.subplots(figsize=(7, 3.6))
for extra in (0.0, 0.8 * dm, sweep.last_converging_s, sweep.simulated_s + 0.005):
    res = tdeadrc.simulate(with_extra_delay(scn, extra, t_final=6.0), name)
    ax.plot(res.t, res.signals["y"], label=f"+{1e3 * extra:.0f} ms: {res.status}")
ax.set_ylim(-0.5, 2.5)
ax.set_xlabel("t [s]")
ax.set_ylabel("y")
ax.legend(title="extra output delay", loc="upper right")
fig.tight_layout()
plt.show()
