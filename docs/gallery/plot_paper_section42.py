"""
The paper's Section 4.2: hysteresis at the actuator
===================================================

The four controllers of the paper on the plant ``2/(s²+3s+2) e^{-0.1 s}`` with Duhem
backlash-like hysteresis in series at the actuator.  Time-delay estimation lowers the ITAE
and the rise time of both bases.
"""

import matplotlib.pyplot as plt

import tdeadrc

scn = tdeadrc.load_scenario("paper-4.2")
runs = tdeadrc.simulate_all(scn)

for name, res in runs.items():
    m = res.metrics
    print(f"{name:14s} {res.status:10s} ITAE {m['itae']:.4f}  rise {m['rise_time']:.3f} s  "
          f"overshoot {m['overshoot']:.1f} %")

fig, (ax_y, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
for name, res in runs.items():
    ax_y.plot(res.t, res.signals["y"], label=name)
    ax_u.plot(res.t, res.signals["u_p"], label=name)
ax_y.plot(res.t, res.signals["r"], "k:", label="r")
ax_y.set_ylabel("output y")
ax_y.legend()
ax_u.set_ylabel("u_p (after the hysteresis)")
ax_u.set_xlabel("t [s]")
ax_u.set_xlim(0, 10)
fig.tight_layout()
plt.show()
