"""``tdeadrc fit-fopdt``: identify K, T, θ from an open-loop step and print tuning rules.

``tdeadrc fit-fopdt SCENARIO [--set KEY=VALUE] [--t-final S]`` steps the scenario's plant
(initial realisation, base delays) open loop; ``tdeadrc fit-fopdt --csv FILE`` fits a
measured step instead (a header row naming the columns ``t`` and ``y``, and optionally
``u``: the step size is then ``u`` at the end minus ``u`` at the start, and the step time
is where ``u`` first changes).  Prints the fitted model, its RMS error and the gains of
every rule of :mod:`tdeadrc.studies.tuning_rules` (``--json``: as JSON).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

from .main import UsageError

if TYPE_CHECKING:
    import numpy as np


def register(subparsers) -> None:
    """Add the ``fit-fopdt`` sub-command to ``subparsers``."""
    p = subparsers.add_parser(
        "fit-fopdt", help="fit K e^{-θs}/(Ts+1) to an open-loop step (a scenario's plant or "
                          "a CSV) and print SIMC, AMIGO and Ziegler-Nichols gains")
    p.add_argument("scenario", nargs="?", help="scenario TOML file or shipped name")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field")
    p.add_argument("--csv", help="measured step: CSV with columns t, y[, u]")
    p.add_argument("--step", type=float, default=None,
                   help="input step size (default: from the u column, else 1)")
    p.add_argument("--t-step", dest="t_step", type=float, default=None,
                   help="time of the step [s] (default: where u changes, else 0)")
    p.add_argument("--t-final", dest="t_final", type=float, default=None,
                   help="length of the simulated step [s] (default: simulation.t_final)")
    p.add_argument("--tau-c", dest="tau_c", type=float, default=None,
                   help="SIMC closed-loop time constant [s] (default: θ)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.set_defaults(func=run)


def read_step_csv(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``(t, y, u or None)`` from a CSV with a header row; one-line errors name the file."""
    import numpy as np

    p = Path(path)
    try:
        with p.open(newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except OSError as e:
        raise UsageError(f"--csv {path}: cannot read ({e.strerror})") from None
    if len(rows) < 2:
        raise UsageError(f"--csv {path}: needs a header row and data rows")
    head = [h.strip().lower() for h in rows[0]]
    for need in ("t", "y"):
        if need not in head:
            raise UsageError(f"--csv {path}: no column {need!r} in the header {rows[0]}")
    cols = {name: head.index(name) for name in ("t", "y", "u") if name in head}
    data = {k: [] for k in cols}
    for n, row in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in row):
            continue
        for k, j in cols.items():
            try:
                data[k].append(float(row[j]))
            except (IndexError, ValueError):
                raise UsageError(f"--csv {path}: line {n}, column {k!r}: not a number "
                                 f"({row[j] if j < len(row) else ''!r})") from None
    t, y = np.array(data["t"]), np.array(data["y"])
    return t, y, (np.array(data["u"]) if "u" in data else None)


def run(args) -> int:
    """Handle ``tdeadrc fit-fopdt``."""
    import numpy as np

    from ..studies.tuning_rules import fit_fopdt, rules, step_of_plant

    if (args.scenario is None) == (args.csv is None):
        raise UsageError("give a scenario or --csv FILE (one of them)")
    for name in ("step", "t_step", "t_final", "tau_c"):
        v = getattr(args, name)
        if v is not None and not math.isfinite(v):
            raise UsageError(f"--{name.replace('_', '-')} = {v!r}: must be finite")
    if args.t_final is not None and args.t_final <= 0:
        raise UsageError(f"--t-final = {args.t_final!r}: must be > 0")
    if args.tau_c is not None and args.tau_c <= 0:
        raise UsageError(f"--tau-c = {args.tau_c!r}: must be > 0")
    step, t_step = args.step, args.t_step
    if args.csv is not None:
        t, y, u = read_step_csv(args.csv)
        source = args.csv
        if u is not None:
            if step is None:
                step = float(u[-1] - u[0])
            if t_step is None:
                moved = np.flatnonzero(u != u[0])
                t_step = float(t[moved[0]]) if moved.size else 0.0
    else:
        from ..scenario.load import load_scenario

        scn = load_scenario(args.scenario, list(args.overrides))
        if not hasattr(scn, "plant"):
            raise UsageError(f"{args.scenario}: has no plant (a hysteresis-loop experiment)")
        t, y = step_of_plant(scn, args.t_final, 1.0 if step is None else step)
        source = scn.name
    step = 1.0 if step is None else step
    t_step = 0.0 if t_step is None else t_step
    try:
        model = fit_fopdt(t, y, step, t_step)
        rs = rules(model, args.tau_c)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if args.json:
        out = {"source": source, "K": model.K, "T": model.T, "theta": model.theta,
               "rms_error": model.rms_error, "relative_error": model.relative_error,
               "rules": [{"rule": r.name, "Kc": r.Kc, "Ti": None if math.isinf(r.Ti) else r.Ti,
                          "Td": r.Td, **r.pid_config()} for r in rs]}
        print(json.dumps(out, indent=2, allow_nan=False))
        return 0
    from ..output.tables import fmt, markdown_table

    print(f"{source}: K = {model.K:.6g}, T = {model.T:.6g} s, theta = {model.theta:.6g} s "
          f"(fit RMS error {model.rms_error:.3g}, {100 * model.relative_error:.3g} % of "
          f"the final change)")
    rows = [[r.name, fmt(r.Kc), "inf" if math.isinf(r.Ti) else fmt(r.Ti), fmt(r.Td),
             fmt(r.kp), fmt(r.ki), fmt(r.kd), fmt(r.pid_config()["tf"])] for r in rs]
    print(markdown_table(["rule", "Kc", "Ti [s]", "Td [s]", "pid.kp", "pid.ki", "pid.kd",
                          "pid.tf"], rows))
    return 0
