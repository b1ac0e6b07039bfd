"""
Verify: the Duhem hysteresis against its closed form
====================================================

On a monotone stretch of the input ``v`` (direction ``s = ±1``), the Duhem model
``dw/dt = γ|dv/dt|(αv − w) + β dv/dt`` is the linear ODE ``dw/dv = sγ(αv − w) + β`` in
``v``, whose solution is written out here:
``w(v) = αv + s(β − α)/γ + (w0 − αv0 − s(β − α)/γ) e^{−sγ(v − v0)}``.
The package's exact update, stepped along ``v = 3 sin(2.5 t)`` (the paper's Figure 1
input), follows it on every branch.
"""

import matplotlib.pyplot as plt
import numpy as np

from tdeadrc.blocks.hysteresis import duhem_response

gamma, alpha, beta = 1.0, 1.16, 0.35
t = np.arange(0.0, 6.0, 0.001)
v = 3.0 * np.sin(2.5 * t)
w = duhem_response(v, gamma, alpha, beta)

# closed form, restarted at every reversal of v
ref = np.empty_like(v)
ref[0] = 0.0
k0 = 0
for k in range(1, len(v)):
    dv = v[k] - v[k - 1]
    if k > 1 and np.sign(dv) != np.sign(v[k - 1] - v[k - 2]):
        k0 = k - 1
    s = np.sign(dv) if dv != 0 else 1.0
    c = s * (beta - alpha) / gamma
    ref[k] = alpha * v[k] + c + (ref[k0] - alpha * v[k0] - c) * np.exp(-s * gamma * (v[k] - v[k0]))
print(f"largest difference: {np.max(np.abs(w - ref)):.2e}")

fig, ax = plt.subplots(figsize=(5.5, 4.5))
ax.plot(v, ref, lw=3, alpha=0.4, label="closed form")
ax.plot(v, w, "--", label="tdeadrc exact update")
ax.set_xlabel("v")
ax.set_ylabel("w")
ax.legend()
fig.tight_layout()
plt.show()
