"""
Verify: a nonlinear plant against scipy's ``solve_ivp``
=======================================================

The shipped pendulum, written as text expressions, integrated by the package's fixed-step
RK4 with the input held over each step, against ``scipy.integrate.solve_ivp`` (DOP853,
tight tolerances) run from sample to sample with the same held input.
"""

import matplotlib.pyplot as plt
import numpy as np
from scipy.integrate import solve_ivp

import tdeadrc

scn = tdeadrc.load_scenario("plant-pendulum")
p = scn.plant
plant = tdeadrc.NonlinearPlant.from_expressions(p.states, p.f, p.y, x0=p.x0, params=p.params,
                                                input_delay=p.input_delay)
g, l, m, b = (p.params[k] for k in ("g", "l", "m", "b"))
dt = 0.001
t = np.arange(0.0, 3.0, dt)
u = 0.4 * np.sin(2.0 * t) + 0.2
ours = tdeadrc.simulate_open_loop(plant, u, dt=dt)


def rhs(_t, x, uk):
    return [x[1], -g / l * np.sin(x[0]) - b / (m * l * l) * x[1] + uk / (m * l * l)]


n_in = int(round(p.input_delay / dt))
u_del = np.concatenate([np.zeros(n_in), u[:-n_in]]) if n_in else u
x = np.array(p.x0, dtype=float)
ref = np.empty_like(t)
for k in range(len(t)):
    ref[k] = x[0]
    sol = solve_ivp(rhs, (0.0, dt), x, args=(u_del[k],), method="DOP853", rtol=1e-12, atol=1e-12)
    x = sol.y[:, -1]
print(f"largest difference: {np.max(np.abs(ours - ref)):.2e} rad")

fig, (ax, ax_e) = plt.subplots(2, 1, sharex=True, figsize=(7, 4.5))
ax.plot(t, ref, lw=3, alpha=0.4, label="solve_ivp (DOP853)")
ax.plot(t, ours, "--", label="tdeadrc RK4")
ax.set_ylabel("theta [rad]")
ax.legend()
ax_e.semilogy(t, np.abs(ours - ref) + 1e-18)
ax_e.set_ylabel("|difference| [rad]")
ax_e.set_xlabel("t [s]")
fig.tight_layout()
plt.show()
