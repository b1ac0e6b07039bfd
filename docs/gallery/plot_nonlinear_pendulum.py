"""
A nonlinear plant written in the scenario file
==============================================

The shipped ``plant-pendulum`` is a damped pendulum driven by a torque, written as text
expressions (``kind = "nonlinear"``) and integrated by RK4 inside the compiled loop.  The
margins come from the plant linearised (exact Jacobians) at the operating point.
"""

import matplotlib.pyplot as plt

import tdeadrc

scn = tdeadrc.load_scenario("plant-pendulum")
print(scn.plant.f, "->", scn.plant.y)
runs = tdeadrc.simulate_all(scn)

fig, ax = plt.subplots(figsize=(7, 3.6))
for name, res in runs.items():
    print(f"{name:10s} {res.status}: ITAE {res.metrics['itae']:.4f}")
    ax.plot(res.t, res.signals["y"], label=name)
ax.plot(res.t, res.signals["r"], "k:", label="r")
ax.set_xlabel("t [s]")
ax.set_ylabel("theta [rad]")
ax.legend()
fig.tight_layout()
plt.show()
