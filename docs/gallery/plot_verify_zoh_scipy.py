"""
Verify: the LTI plant against scipy
===================================

The simulator's plant step is the exact zero-order-hold discretisation with the delay as a
ring buffer.  Driven by a held input, a continuous system has an exact sampled response,
which ``scipy.signal.lsim`` with ``interp=False`` computes independently; the output delay
is a shift by whole samples.  The two agree to rounding (``tests/test_plant.py`` asserts
1e-10).
"""

import matplotlib.pyplot as plt
import numpy as np
from scipy import signal

import tdeadrc

dt, tau = 0.001, 0.1
num, den = [6.0], [1.0, 6.0, 11.0, 6.0]
plant = tdeadrc.LTIPlant.from_tf(num, den, output_delay=tau)
t = np.arange(0.0, 8.0, dt)
u = np.where(t < 4.0, 1.0, -0.5) + 0.3 * np.sin(3.0 * t)

ours = tdeadrc.simulate_open_loop(plant, u, dt)
_, ref, _ = signal.lsim((num, den), u, t, interp=False)
n = int(round(tau / dt))
ref = np.concatenate([np.zeros(n), ref[:-n]])
print(f"largest difference: {np.max(np.abs(ours - ref)):.2e}")

fig, (ax, ax_e) = plt.subplots(2, 1, sharex=True, figsize=(7, 4.5))
ax.plot(t, ref, lw=3, alpha=0.4, label="scipy.signal.lsim (ZOH), delayed")
ax.plot(t, ours, "--", label="tdeadrc plant step")
ax.legend()
ax.set_ylabel("y")
ax_e.semilogy(t, np.abs(ours - ref) + 1e-18)
ax_e.set_ylabel("|difference|")
ax_e.set_xlabel("t [s]")
fig.tight_layout()
plt.show()
