"""``tdeadrc tune`` and ``tdeadrc sweep``: tuning and parameter sweeps from the command line.

Registered through :data:`tdeadrc.cli.main.EXTENSIONS`.  Bad input (an unknown field, empty or
inverted bounds, a grid with no points) is refused with one message before any run.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path


def _scenario(args):
    from ..scenario.config import Scenario
    from ..scenario.load import load_scenario
    from .main import UsageError

    scn = load_scenario(args.scenario, args.overrides)
    if not isinstance(scn, Scenario):
        raise UsageError(f"{args.scenario}: not a closed-loop scenario (nothing to "
                         f"{args.command})")
    return scn


def _controller_name(scn, name: str | None) -> str:
    from .main import UsageError

    if name is not None:
        return scn.controller(name).name
    if len(scn.controllers) != 1:
        raise UsageError(f"scenario {scn.name!r} has {len(scn.controllers)} controllers "
                         f"({', '.join(c.name for c in scn.controllers)}); choose one with "
                         "--controller NAME")
    return scn.controllers[0].name


#: a scheduler address: [scheme://]host:port, host a name, an IPv4 or a bracketed IPv6
_ADDRESS = re.compile(r"(?:(?:tcp|tls|ucx|ws|wss)://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)"
                      r":(\d{1,5})")


def check_dask_address(address: str | None) -> None:
    """Refuse a ``--dask`` value that is not ``[scheme://]host:port`` (before any work)."""
    from .main import UsageError

    if address is None:
        return
    m = _ADDRESS.fullmatch(address)
    if not m or not 1 <= int(m.group(1)) <= 65535:
        raise UsageError(f"--dask = {address!r}: expected a scheduler address "
                         "tcp://host:port (port 1-65535), e.g. tcp://127.0.0.1:8786")


def _executor(args):
    if not args.dask:
        return None
    from .main import UsageError

    check_dask_address(args.dask)
    try:
        from ..sim.executor import DaskExecutor

        return DaskExecutor(args.dask, args.chunk_size)
    except ImportError as e:
        raise UsageError(str(e)) from None
    except (OSError, TimeoutError, ValueError) as e:
        raise UsageError(f"--dask = {args.dask!r}: cannot reach the scheduler "
                         f"({' '.join(str(e).split())})") from None


def _cmd_tune(args) -> int:
    import warnings

    from ..scenario.fields import resolve_field
    from ..sim.batch import simulate_batch
    from ..studies.tune import BoundWarning, TuneError, parse_param, raw_objective, tune
    from .main import UsageError

    check_dask_address(args.dask)
    scn = _scenario(args)
    cname = _controller_name(scn, args.controller)
    if not args.param:
        raise UsageError("give at least one --param NAME=LOW:HIGH")
    params = [parse_param(p) for p in args.param]
    for name, _, _ in params:
        resolve_field(scn, scn.controller(cname), name)
    ex = _executor(args)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", BoundWarning)
            try:
                res = tune(scn, {n: (a, b) for n, a, b in params}, controller=cname,
                           objective=args.objective, horizon=args.horizon,
                           method=args.method, seed=args.seed, penalty=args.penalty,
                           executor=ex, popsize=args.popsize, maxiter=args.maxiter,
                           polish=args.polish, progress=not args.quiet,
                           out=Path(args.out))
            except TuneError as e:
                print(f"tdeadrc tune: error: {e}", file=sys.stderr)
                return 1
        # the scenario's own values of the tuned fields, for comparison
        own: dict[str, list[float]] = {}
        c = res.scenario.controller(cname)
        raw = res.scenario.model_dump()
        for n in res.names:
            node = raw
            for k in resolve_field(res.scenario, c, n).keys:
                node = node[k]
            if node is not None:
                own[n] = [float(node)]
        own_obj = None
        if len(own) == len(res.names):
            base = simulate_batch(res.scenario, own, controller=cname, on_invalid="mark",
                                  executor=ex)
            val, good = raw_objective(base, res.config["objective"])
            # the scenario's own values may not converge: say so rather than show a number
            own_obj = repr(float(val[0])) if good[0] else (
                base.status_names()[0] if not base.converged[0] else "undefined")
    finally:
        if ex is not None:
            ex.close()
    print(f"{res.method.upper()} on {scn.name} / {cname}: {res.stop} after {res.generations} "
          f"generations, {res.nfev} runs, {res.elapsed_s:.1f} s")
    width = max(len(n) for n in res.names)
    for n in res.names:
        print(f"  {n:<{width}} = {res.best.get(n, float('nan'))!r}   "
              f"(scenario: {own[n][0] if n in own else '-'!r})")
    print(f"  {res.config['objective_text']}: {res.objective!r} (scenario's own values: "
          f"{own_obj or '-'})")
    c = res.candidates
    print(f"  candidates: {c.get('converged', 0)} converged, {c.get('oscillating', 0)} "
          f"oscillating, {c.get('diverged', 0)} diverged, {c.get('invalid', 0)} invalid"
          + (f", {c['undefined']} with the objective undefined" if c.get("undefined") else ""))
    print(f"  wrote {Path(args.out) / 'tune.json'} and {Path(args.out) / 'convergence.png'}")
    for w in caught:
        if issubclass(w.category, BoundWarning):
            print(f"tdeadrc tune: warning: {w.message}", file=sys.stderr)
    return 130 if res.interrupted else 0


def _check_plot_args(scn, axes, metrics, args) -> None:
    """``--metric``, ``--x`` and ``--y`` name things the sweep will have (before it runs)."""
    from ..output.files import UnsafeNameError, safe_name
    from ..scenario.config import ConfigError
    from ..scenario.fields import resolve_field
    from ..sim.metrics import BASE_METRICS
    from ..studies.sweep import axes_from_scenario
    from .main import UsageError

    have = BASE_METRICS + tuple(scn.overshoot_windows())
    for m in metrics:
        if m not in have:
            raise UsageError(f"--metric = {m!r}: unknown index (have {', '.join(have)})")
        try:
            safe_name(m, "--metric")  # it names a figure file
        except UnsafeNameError as e:
            raise UsageError(str(e)) from None
    given = [(opt, v) for opt, v in (("--x", args.x), ("--y", args.y)) if v is not None]
    if not given:
        return
    ctrl = scn.controller(args.controller[0]) if args.controller else scn.controllers[0]
    swept = axes if axes is not None else axes_from_scenario(scn)
    if not swept:
        return  # sweep() explains that a grid is needed
    paths = {resolve_field(scn, ctrl, a.name).path for a in swept}
    for opt, v in given:
        try:
            path = resolve_field(scn, ctrl, v).path
        except (ConfigError, KeyError):
            path = None
        if path not in paths:
            raise UsageError(f"{opt} = {v!r}: not a swept field (swept: "
                             f"{', '.join(a.name for a in swept)})")


def _cmd_sweep(args) -> int:
    from ..studies.sweep import parse_grid, sweep, write_outputs

    check_dask_address(args.dask)
    scn = _scenario(args)
    grid = [parse_grid(g) for g in args.grid]
    from ..studies.sweep import Axis

    axes = [Axis(n, v, log) for n, v, log in grid] or None
    metrics = args.metric or ["itae"]
    _check_plot_args(scn, axes, metrics, args)
    ex = _executor(args)
    try:
        res = sweep(scn, axes, controllers=args.controller or None, executor=ex,
                    progress=None if args.quiet else
                    (lambda m: print(m, file=sys.stderr, flush=True)))
    finally:
        if ex is not None:
            ex.close()
    files = write_outputs(res, Path(args.out), metrics, args.x, args.y)
    n = sum(len(b) for b in res.batches.values())
    counts = {k: sum(b.counts()[k] for b in res.batches.values())
              for k in ("converged", "oscillating", "diverged")}
    print(f"sweep {scn.name}: {n} runs ({', '.join(f'{v} {k}' for k, v in counts.items())}) "
          f"over {' x '.join(f'{a.name}[{len(a.values)}]' for a in res.axes)}")
    for f in files:
        print(f"  wrote {f}")
    return 0


def register(sub) -> None:
    """Add the ``tune`` and ``sweep`` sub-commands."""
    from .main import _add_scenario_args, count

    def common(p):
        p.add_argument("--dask", metavar="ADDRESS",
                       help="run on the Dask cluster at this scheduler address "
                            "(tcp://host:port); default: this machine's cores")
        p.add_argument("--chunk-size", type=count, default=None,
                       help="parameter sets per Dask task (default: ~4 tasks per worker)")
        p.add_argument("--quiet", action="store_true", help="no progress display")

    p = sub.add_parser("tune", help="tune controller fields to minimise a performance index "
                                    "(differential evolution or the paper's GA)")
    _add_scenario_args(p)
    p.add_argument("--param", action="append", default=[], metavar="NAME=LOW:HIGH",
                   help="a field to tune and its bounds, e.g. c=0.1:5 or tde.eta=1e-4:0.5 "
                        "(aliases: c h1 r g0 b0 b0dc eta L omega_e …); repeat")
    p.add_argument("--objective", default="itae",
                   help="index or weighted sum, e.g. itae or 'itae+0.01*overshoot'")
    p.add_argument("--horizon", type=float, default=None,
                   help="simulate and integrate over [0, H] s (default: the scenario's)")
    p.add_argument("--method", choices=("de", "ga"), default="de",
                   help="de: differential evolution (default); ga: MATLAB-like GA")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--controller", help="controller to tune (needed if there are several)")
    p.add_argument("--popsize", type=count, default=None,
                   help="DE: population per variable (15); GA: population (50/200)")
    p.add_argument("--maxiter", type=count, default=None,
                   help="generation limit (DE 1000; GA 100 x variables)")
    p.add_argument("--polish", action="store_true",
                   help="DE: finish with a bounded L-BFGS-B polish of the best point")
    p.add_argument("--penalty", type=float, default=1e6,
                   help="objective of a non-converged or invalid candidate inside the "
                        "search (default 1e6; never reported as a result)")
    p.add_argument("--out", default="tune-results",
                   help="folder for tune.json and convergence.png (default: tune-results)")
    common(p)
    p.set_defaults(func=_cmd_tune)

    p = sub.add_parser("sweep", help="full factorial parameter sweep: tidy CSV and plots")
    _add_scenario_args(p)
    p.add_argument("--grid", action="append", default=[], metavar="NAME=SPEC",
                   help="a swept field: a:b:n (linear), a:b:n:log or v1,v2,...; repeat "
                        "(default: the scenario's [sweep] table)")
    p.add_argument("--controller", action="append", default=[],
                   help="controller to sweep (repeat; default: all)")
    p.add_argument("--metric", action="append", default=[],
                   help="index to plot (repeat; default itae)")
    p.add_argument("--x", default=None, help="field on the plot's x axis (default: first)")
    p.add_argument("--y", default=None, help="field on the heatmap's y axis (default: second)")
    p.add_argument("--out", default="sweep-results",
                   help="folder for sweep.csv, sweep.json and figures (default: sweep-results)")
    common(p)
    p.set_defaults(func=_cmd_sweep)
