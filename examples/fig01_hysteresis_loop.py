"""Figure 1: the Duhem backlash-like hysteresis loop driven by v = 3 sin(2.5 t).

    python examples/fig01_hysteresis_loop.py [out.png]
"""

import sys

import numpy as np

from tdeadrc.blocks.hysteresis import duhem_response
from tdeadrc.output import figures

t = np.arange(0.0, 10.0, 0.001)
v = 3.0 * np.sin(2.5 * t)
w = duhem_response(v, gamma=1.0, alpha=1.16, beta=0.35)
out = sys.argv[1] if len(sys.argv) > 1 else "fig01_hysteresis_loop.png"
figures.hysteresis_loop(v, w, out, "Fig. 1: γ = 1, α = 1.16, β = 0.35")
print(f"w spans [{w.min():.3f}, {w.max():.3f}]; wrote {out}")
