"""``tdeadrc compare``: every controller of a scenario side by side.

``tdeadrc compare SCENARIO [--set KEY=VALUE] [--out DIR] [--json]`` prints one table with
each controller's run status, time-domain indices, control effort (peak ``|u|``, total
variation of ``u``, time in saturation) and Gm/Pm/DM with the Nyquist verdict, then which
controller wins on what (lowest ITAE, fastest settling, least effort, largest margins …),
each with its value and the runner-up's, computed from this run; ``--out`` also writes ``compare.json`` and one figure ``compare.png`` (output
and command of every controller).  See :mod:`tdeadrc.studies.compare`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from .main import UsageError, _add_scenario_args


def register(subparsers) -> None:
    """Add the ``compare`` sub-command to ``subparsers``."""
    p = subparsers.add_parser("compare", help="one table of every controller of a scenario: "
                                              "metrics, control effort, margins")
    _add_scenario_args(p)
    p.add_argument("--out", help="write compare.json and compare.png here")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.set_defaults(func=run)


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_clean(x) for x in v]
    return v


def run(args) -> int:
    """Handle ``tdeadrc compare``."""
    from ..scenario.config import HysteresisLoop
    from ..scenario.load import load_scenario
    from ..sim.build import compile_run
    from ..studies.compare import compare, report, table, winners

    scn = load_scenario(args.scenario, list(args.overrides))
    if isinstance(scn, HysteresisLoop):
        raise UsageError(f"{args.scenario}: a hysteresis-loop experiment has no controllers")
    for c in scn.controllers:   # refuse what cannot be simulated before any run
        compile_run(scn, c)
    rows, results = compare(scn)
    best = winners(rows)
    summary = {"scenario": scn.name, "controllers": [_clean(r.to_dict()) for r in rows],
               "best": best, "report": report(rows)}
    if args.out:
        from ..output.figures import output_and_control
        from ..output.files import write_json

        out = Path(args.out)
        write_json(out / "compare.json", summary)
        output_and_control(results, out / "compare.png", scn.description or scn.name)
    if args.json:
        print(json.dumps(summary, indent=2, allow_nan=False))
        return 0
    print(f"{scn.name}: {scn.description}" if scn.description else scn.name)
    print(table(rows))
    for line in report(rows):
        print(line)
    for r in rows:
        for n in r.notes:
            print(f"note ({r.controller}): {n}")
    return 0
