"""Linear ADRC and TDE-ADRC on a user plant given as a python-control transfer function.

The plant 6/((s+1)(s+2)(s+3)) with a 50 ms output delay is set up by the README recipe
("TDE-ADRC on your plant"): reduced to a second-order model plus delay by the half rule,
b0 from that model, the controller bandwidth from the delay, everything else derived.

    python examples/custom_plant_ladrc.py
"""

import control

import tdeadrc

G = control.tf([6.0], [1.0, 6.0, 11.0, 6.0])  # 6/((s+1)(s+2)(s+3)) = 1/((s+1)(0.5s+1)(s/3+1))
plant = tdeadrc.LTIPlant.from_control(G, output_delay=0.05)

# Half rule: the smallest time constant (1/3 s) goes half to the second one, half to the
# delay: e^(-0.217 s)/((s+1)(0.667 s+1)), so b0 = K/(T1 T2) = 1/(1 * 0.667) = 1.5 and the
# ESO's design delay is 0.217 s.  Controller bandwidth omega_c = 0.25/0.217 s ≈ 1.15 rad/s.
b0, tau_d, omega_c = 1.5, 0.217, 1.15

scn = tdeadrc.load_scenario({
    "name": "third-order",
    "simulation": {"t_final": 20.0},
    "plant": {"A": plant.A.tolist(), "B": plant.B.tolist(), "C": plant.C.tolist(),
              "output_delay": plant.output_delay},
    "controllers": [
        {"structure": "LADRC", "nlsef": {"omega_c": omega_c},
         "eso": {"b0": b0, "design_delay": tau_d}},
        # the paper's TDE law doubles the control the plant receives: b0 = 2 x 1.5
        {"structure": "TDE-ADRC", "nlsef": {"omega_c": omega_c},
         "eso": {"b0": 2 * b0, "design_delay": tau_d}},
    ],
})
for name, res in tdeadrc.simulate_all(scn).items():
    m = res.metrics
    c = res.controller
    print(f"{name:10s} status={res.status} ITAE={m['itae']:.4f} rise={m['rise_time']:.3f} s "
          f"settling={m['settling_time']:.3f} s overshoot={m['overshoot']:.2f} % "
          f"(derived: omega_o={c.eso.omega_o:g} rad/s, beta01={c.eso.beta01:g})")
