"""Figures 16 and 17: margins of TDE-ADRC and TDE-PESO-ADRC (Section 4.1), done with exact delays.

Prints the margins of the loop broken at the plant input next to the paper's and the
paper-style (closed-loop) numbers, checks the delay margin against the simulation, and
writes the Bode/Nyquist figures into the folder given as first argument (default: ``.``).
"""

import sys
from pathlib import Path

import tdeadrc
from tdeadrc.analysis.freqresp import LinearLoop
from tdeadrc.analysis.plots import stability_figure
from tdeadrc.analysis.stability import analyse
from tdeadrc.paper.tables import PAPER_MARGINS

out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(".")
scn = tdeadrc.load_scenario("paper-4.1")
for name, fig in (("TDE-ADRC", "fig16"), ("TDE-PESO-ADRC", "fig17")):
    # the paper's reading: the continuous design model (`tdeadrc margins` picks the
    # sampled-data model for TDE and confirms it by simulation)
    a = analyse(scn, name, mode="continuous", simulate_sweep=True, confirm=False,
                paper=PAPER_MARGINS[name])
    m, ps = a.margins, a.paper_style
    print(f"{name}: Gm {m.gain_margin_db:.2f} dB @ {m.phase_crossover_rad_s:.3g} rad/s, "
          f"Pm {m.phase_margin_deg:.1f} deg @ {m.gain_crossover_rad_s:.3g} rad/s, "
          f"delay margin {m.delay_margin_s:.4f} s, closed loop "
          f"{'stable' if m.closed_loop_stable else 'unstable'}")
    print(f"  simulation stops converging at {a.sweep.simulated_s:.3f} s of extra delay")
    print(f"  paper-style: Gm {ps.gain_margin_db:.2f} dB, Pm {ps.phase_margin_deg:.1f} deg, "
          f"DM {ps.delay_margin_s:.3f} s; paper: {a.paper}")
    stability_figure(LinearLoop(scn, name), m, out / f"{fig}_{name.lower()}.png",
                     f"{name}: loop broken at the plant input, exact delays", a.paper)
