"""Linear ADRC and TDE-ADRC on a user plant given as a python-control transfer function.

    python examples/custom_plant_ladrc.py
"""

import control

import tdeadrc

G = control.tf([6.0], [1.0, 6.0, 11.0, 6.0])  # 6/((s+1)(s+2)(s+3))
plant = tdeadrc.LTIPlant.from_control(G, output_delay=0.05)

scn = tdeadrc.load_scenario({
    "name": "third-order",
    "simulation": {"t_final": 10.0},
    "plant": {"A": plant.A.tolist(), "B": plant.B.tolist(), "C": plant.C.tolist(),
              "output_delay": plant.output_delay},
    "controllers": [
        {"structure": "LADRC", "nlsef": {"omega_c": 1.5}, "eso": {"omega_o": 15.0, "b0": 6.0}},
        {"structure": "TDE-LADRC", "nlsef": {"omega_c": 1.5},
         "eso": {"omega_o": 15.0, "b0": 6.0}, "tde": {"eta": 0.001, "L": 0.001}},
    ],
})
for name, res in tdeadrc.simulate_all(scn).items():
    m = res.metrics
    print(f"{name:10s} status={res.status} ITAE={m['itae']:.4f} rise={m['rise_time']:.3f} s "
          f"overshoot={m['overshoot']:.2f} %")
