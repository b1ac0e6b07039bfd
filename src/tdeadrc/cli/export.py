"""``tdeadrc export``: a scenario's controller as C99 source (:func:`tdeadrc.deploy.export_c.export_c`).

``tdeadrc export SCENARIO --controller NAME --out DIR [--prefix ctrl] [--float] [--set ...]
[--on-bad-input hold|safe|raise] [--u-safe U] [--input-limit X]``
writes ``DIR/<prefix>.h``, ``DIR/<prefix>.c`` and ``DIR/<prefix>_replay.c`` and prints their
paths and how to build the replay harness.  A bad prefix, an unknown controller, or a
structure or option the exporter does not implement is one line on stderr and exit status 2.
"""

from __future__ import annotations

from .main import UsageError, _add_scenario_args


def register(subparsers) -> None:
    """Add the ``export`` sub-command to ``subparsers``."""
    p = subparsers.add_parser(
        "export", help="write a controller as C99 (<prefix>.h, <prefix>.c) with a replay "
                       "harness that checks a build against the simulation")
    _add_scenario_args(p)
    p.add_argument("--controller", metavar="NAME",
                   help="controller to export (may be omitted when the scenario has one)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write into")
    p.add_argument("--prefix", default="ctrl",
                   help="C identifier prefixing every name and file (default: ctrl)")
    p.add_argument("--float", dest="single", action="store_true",
                   help="single precision (float) for microcontrollers (default: double)")
    p.add_argument("--on-bad-input", choices=("hold", "safe", "raise"), default="hold",
                   help="what a sample with a non-finite or out-of-range input returns: "
                        "the last output (hold, default) or --u-safe (safe; raise too, "
                        "since C has no exceptions: read <prefix>_status)")
    p.add_argument("--u-safe", type=float, default=None, metavar="U",
                   help="fallback output [u] (default 0, moved into the actuator limits)")
    p.add_argument("--input-limit", type=float, default=1e9, metavar="X",
                   help="largest magnitude of r, y and u_applied accepted (default 1e9)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Handle ``tdeadrc export``."""
    from ..scenario.config import Scenario
    from ..scenario.load import load_scenario
    from ..deploy.export_c import export_c

    scn = load_scenario(args.scenario, args.overrides)
    if not isinstance(scn, Scenario):
        raise UsageError(f"scenario {scn.name!r} is an open-loop hysteresis experiment; it "
                         "has no controller to export")
    names = [c.name for c in scn.controllers]
    name = args.controller
    if name is None:
        if len(names) != 1:
            raise UsageError(f"--controller: scenario {scn.name!r} has {len(names)} "
                             f"controllers; name one of {', '.join(names)}")
        name = names[0]
    elif name not in names:
        raise UsageError(f"--controller {name!r}: no such controller in scenario "
                         f"{scn.name!r} (have: {', '.join(names)})")
    files = export_c(scn, name, args.out, prefix=args.prefix, single=args.single,
                     on_bad_input=args.on_bad_input, u_safe=args.u_safe,
                     input_limit=args.input_limit)
    for path in files:
        print(path)
    p = args.prefix
    print(f"build the check:  cc -std=c99 -O2 -ffp-contract=off {p}.c {p}_replay.c "
          f"-o {p}_replay -lm   (in {args.out})")
    return 0
