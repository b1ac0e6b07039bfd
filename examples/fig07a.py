"""Figure 7a: ADRC with delayed input, with and without TDE, nominal plant (Section 4.1).

    python examples/fig07a.py [out.png]
"""

import sys

import tdeadrc
from tdeadrc.output import figures

scn = tdeadrc.load_scenario("paper-4.1")
results = {name: tdeadrc.simulate(scn, name) for name in ("ADRC-DI", "TDE-ADRC")}
out = sys.argv[1] if len(sys.argv) > 1 else "fig07a.png"
figures.responses(results, list(results), out, "Fig. 7a: ADRC-DI vs TDE-ADRC (Section 4.1)")
print(f"wrote {out}")
