"""
TDE-ADRC on your plant: a DC motor
==================================

The shipped ``dc-motor`` scenario sets LADRC, ADRC-DI and TDE-ADRC on
``10/(s(0.05 s + 1))`` with a 20 ms input delay by the recipe of the user guide:
``ωc = 0.25/τd``, ``b0`` from the high-frequency gain raised until the gain margin is at
least 6 dB, and twice that for the TDE structure.  Each controller's margins come from the
linearised loop with the exact delay.
"""

import matplotlib.pyplot as plt

import tdeadrc
from tdeadrc.analysis.freqresp import linearize

scn = tdeadrc.load_scenario("dc-motor")
runs = tdeadrc.simulate_all(scn)

fig, ax = plt.subplots(figsize=(7, 3.6))
for name, res in runs.items():
    m = linearize(scn, name).margins()
    print(f"{name:9s} {res.status}: settling {res.metrics['settling_time']:.2f} s, "
          f"overshoot {res.metrics['overshoot']:.1f} %, Gm {m.gain_margin_db:.1f} dB, "
          f"delay margin {1e3 * m.delay_margin_s:.1f} ms")
    ax.plot(res.t, res.signals["y"], label=name)
ax.plot(res.t, res.signals["r"], "k:", label="r")
ax.set_xlabel("t [s]")
ax.set_ylabel("shaft angle y")
ax.legend()
fig.tight_layout()
plt.show()
