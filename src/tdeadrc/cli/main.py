"""Command-line interface: ``tdeadrc <command> ...``.

Core commands live here (``list``, ``show``, ``run``, ``reproduce``); analysis commands
register themselves through the ``register(subparsers)`` function of the modules named in
:data:`EXTENSIONS`, each of which adds one sub-parser whose ``func`` attribute handles it.
Warnings are printed once each, on one line (``warning: <category>: <message>``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import warnings
from pathlib import Path

from ..blocks.delay import DelayError
from ..scenario.config import ConfigError
from ..sim.build import CompileError

#: modules that add sub-commands (each defines ``register(subparsers)``)
EXTENSIONS: tuple[str, ...] = ("tdeadrc.cli.margins", "tdeadrc.cli.batch", "tdeadrc.cli.fopdt",
                               "tdeadrc.cli.compare", "tdeadrc.cli.export")


class UsageError(Exception):
    """Bad command-line input: printed as one message, exit status 2."""


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file or shipped name (see `tdeadrc list`)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a field, e.g. --set controllers.TDE-ADRC.tde.eta=0.01")


def _cmd_list(args) -> int:
    from ..scenario.load import describe_shipped

    rows = describe_shipped()
    width = max(len(n) for n, _ in rows)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}")
    return 0


def _cmd_show(args) -> int:
    from ..scenario.load import load_scenario
    from ..scenario.toml import scenario_toml

    print(scenario_toml(load_scenario(args.scenario, args.overrides)), end="")
    return 0


def _cmd_run(args) -> int:
    from ..studies.runner import run_scenario

    out = Path(args.out) if args.out else None
    summary = run_scenario(args.scenario, args.overrides, out_dir=out,
                           quiet=args.json)
    if args.json:
        print(json.dumps(summary, indent=2, allow_nan=False))
    return 0


def _cmd_reproduce(args) -> int:
    from ..paper.reproduce import reproduce

    reproduce(Path(args.out), quiet=args.quiet, jobs=args.jobs)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tdeadrc", description="ADRC with time-delay estimation for time-delay "
                                    "nonlinear systems (Nahri et al., Machines 2024)")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="list the shipped scenarios")
    p.set_defaults(func=_cmd_list)

    p = sub.add_parser("show", help="print a scenario as it will run, as TOML: every default "
                                    "filled in, derived values marked")
    _add_scenario_args(p)
    p.set_defaults(func=_cmd_show)

    p = sub.add_parser("run", help="simulate one scenario")
    _add_scenario_args(p)
    p.add_argument("--json", action="store_true",
                   help="print each controller's metrics and stability as JSON")
    p.add_argument("--out", help="write time series (CSV), metrics (JSON) and a figure here")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("reproduce", help="re-run every experiment of the paper: tables, "
                                         "figures and report")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--jobs", type=int, default=None,
                   help="processes to use (default: CPUs, at most 3; 1: all in one process)")
    p.set_defaults(func=_cmd_reproduce)

    for mod in EXTENSIONS:
        importlib.import_module(mod).register(sub)
    return parser


class _OneLineWarnings:
    """Print each distinct warning once, as ``warning: <category>: <message>``."""

    def __init__(self) -> None:
        self.seen: set[str] = set()

    def __call__(self, message, category, filename, lineno, file=None, line=None) -> None:
        text = f"warning: {category.__name__}: {message}"
        if text not in self.seen:
            self.seen.add(text)
            print(text, file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``tdeadrc`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("always", UserWarning)   # de-duplicated by the printer
        warnings.showwarning = _OneLineWarnings()
        try:
            return int(args.func(args) or 0)
        except (ConfigError, CompileError, DelayError, UsageError, KeyError) as e:
            msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
            print(f"tdeadrc {args.command}: error: {msg}", file=sys.stderr)
            return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
