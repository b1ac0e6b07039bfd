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
    import numpy as np

    from ..studies.tally import on_bound
    from ..studies.tune import BoundWarning, TuneError, parse_param, tune
    from .main import UsageError

    check_dask_address(args.dask)
    scn = _scenario(args)
    cname = _controller_name(scn, args.controller)
    if not args.param:
        raise UsageError("give at least one --param NAME=LOW:HIGH")
    params = [parse_param(p) for p in args.param]
    for name, _, _ in params:
        resolve_field(scn, scn.controller(cname), name)
    if args.pareto:
        return _cmd_pareto(args, scn, cname, params)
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
                           out=Path(args.out), require=args.require or None,
                           variants=args.variant or None,
                           variant_grid=args.variant_grid or None,
                           aggregate=args.aggregate)
            except TuneError as e:
                print(f"tdeadrc tune: error: {e}", file=sys.stderr)
                return 1
        # the scenario's own values of the tuned fields, for comparison
        own: dict[str, list[float]] = {}
        c = res.base_scenario.controller(cname)
        raw = res.base_scenario.model_dump()
        for n in res.names:
            node = raw
            for k in resolve_field(res.base_scenario, c, n).keys:
                node = node[k]
            if node is not None:
                own[n] = [float(node)]
        own_obj = None
        if len(own) == len(res.names):
            base = simulate_batch(res.base_scenario, own, controller=cname,
                                  on_invalid="mark", executor=ex)
            val = res.problem.objective(
                {k: base.metric(k) for k in base.metric_names}) if not (
                res.problem.objective.uses_margins) else np.array([np.nan])
            good = base.valid & base.converged & np.isfinite(val)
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
          + (f", {c['undefined']} with the objective undefined" if c.get("undefined") else "")
          + (f"; {c['infeasible']} converged but violating a constraint" if c.get("infeasible")
             else ""))
    if res.config.get("require"):
        print("  constraints met: " + "; ".join(f"{text} ({how})"
                                                for text, how in res.constraint_status()))
    if len(res.problem.variants) > 1:
        print(f"  {len(res.problem.variants)} plant variants (nominal + "
              f"{len(res.problem.variants) - 1}), objective aggregated: {res.config['aggregate']}")
        if res.config.get("held_nominal"):
            print("  controller held as designed on the variants: " + ", ".join(
                f"{k} = {v:g}" for k, v in res.config["held_nominal"].items()))
    m = res.metrics
    shown = [k for k in ("itae", "iae", "overshoot", "settling_time", "peak_u", "tv_u",
                         "sat_time") if k in m]
    print("  tuned metrics: " + ", ".join(f"{k} {_fmt(m[k])}" for k in shown))
    tm = res.tuned_margins
    if tm:
        chk = res.config.get("margins_check") or {}
        h = chk.get("headline", {})
        print(f"  tuned margins (exact delays, loop broken at the plant input, "
              f"{chk.get('model', 'linear')} model): Gm "
              f"{_fmt(tm.get('gain_margin_db'), 'dB')}, Pm {_fmt(tm.get('phase_margin'), 'deg')}"
              f", delay margin {_fmt(tm.get('delay_margin'), 's')}"
              + (f" (delay: {h['delay_source']}; gain: {h['gain_source']})" if h else ""))
        for w in chk.get("warnings", []):
            print(f"  warning: {w}")
    elif res.config.get("margins_error"):
        print(f"  tuned margins: not available ({res.config['margins_error']})")
    sides = on_bound(res.best, res.bounds)
    if sides:
        print("  on a bound: " + ", ".join(
            f"{n} = {res.best[n]:.6g} ({side} bound of [{res.bounds[n][0]:g}, "
            f"{res.bounds[n][1]:g}])" for n, side in sides.items()))
    else:
        print("  on a bound: none")
    out = Path(args.out)
    print(f"  wrote {out / 'tune.json'}, {out / 'tuned.toml'} and {out / 'convergence.png'}")
    print(f"  check it: tdeadrc margins {out / 'tuned.toml'} --controller {cname}")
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

    have = BASE_METRICS + tuple(scn.window_metrics())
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


def _fmt(v, unit: str = "") -> str:
    import math

    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "none"
    return f"{v:.4g}{' ' + unit if unit else ''}"


def _cmd_pareto(args, scn, cname, params) -> int:
    from ..studies.pareto import pareto
    from ..studies.tune import TuneError

    ex = _executor(args)
    try:
        try:
            res = pareto(scn, {n: (a, b) for n, a, b in params}, args.pareto,
                         controller=cname, require=args.require or None,
                         variants=args.variant or None,
                         variant_grid=args.variant_grid or None, aggregate=args.aggregate,
                         horizon=args.horizon, pop_size=args.popsize or 40,
                         generations=args.maxiter or 25, seed=args.seed, executor=ex,
                         out=Path(args.out),
                         progress=None if args.quiet else
                         (lambda msg: print(msg, file=sys.stderr, flush=True)))
        except TuneError as e:
            print(f"tdeadrc tune: error: {e}", file=sys.stderr)
            return 1
    finally:
        if ex is not None:
            ex.close()
    print(f"NSGA-II on {scn.name} / {cname}: {len(res)} non-dominated designs from "
          f"{res.nfev} runs, {res.elapsed_s:.1f} s ({res.config['margins']['evaluations']} "
          f"margin evaluations)")
    heads = res.names + [o for o in res.objectives]
    print("  " + "  ".join(f"{h:>14}" for h in heads))
    for x, f in zip(res.X, res.F):
        print("  " + "  ".join(f"{v:>14.6g}" for v in list(x) + list(f)))
    out = Path(args.out)
    print(f"  wrote {out / 'pareto.csv'}, {out / 'pareto.json'} and {out / 'pareto.png'}")
    return 0


def _cmd_sweep(args) -> int:
    from ..studies.stopped import first_stop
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
    stop = None if res.interrupted else first_stop(scn, res)
    files = write_outputs(res, Path(args.out), metrics, args.x, args.y, stop)
    n = sum(len(b) for b in res.batches.values())
    counts = {k: sum(b.counts()[k] for b in res.batches.values())
              for k in ("converged", "oscillating", "diverged")}
    print(f"sweep {scn.name}: {n} runs ({', '.join(f'{v} {k}' for k, v in counts.items())}) "
          f"over {' x '.join(f'{a.name}[{len(a.values)}]' for a in res.axes)}"
          + (" (interrupted: the runs finished are written, marked interrupted)"
             if res.interrupted else ""))
    if res.follows:
        from ..studies.nominal import follows_text

        print(follows_text(res.follows))
    if stop is not None and stop["cause"] is not None:
        at = ", ".join(f"{k} = {v:g}" for k, v in stop["point"].items())
        print(f"  first run stopped early ({stop['controller']}, {at}): "
              f"{stop['cause']['message']}")
    for f in files:
        print(f"  wrote {f}")
    return 130 if res.interrupted else 0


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
                   help="expression over indices, e.g. itae or 'itae + 0.01*tv_u' (time "
                        "indices, overshoot windows, peak_u tv_u int_u2 sat_time, "
                        "gain_margin_db phase_margin delay_margin)")
    p.add_argument("--require", action="append", default=[], metavar="CONSTRAINT",
                   help="constraint the result meets on every variant, e.g. "
                        "'delay_margin >= 0.05', 'phase_margin >= 45', 'peak_u <= 2'; repeat")
    p.add_argument("--variant", action="append", default=[], metavar="PATH=VALUE[,...]",
                   help="a plant variant evaluated with the nominal one, e.g. "
                        "plant.output_delay=0.12; repeat.  The controller stays the "
                        "nominal design: what it derives from a varied plant field (the "
                        "default eso.design_delay) keeps its nominal value")
    p.add_argument("--variant-grid", action="append", default=[], metavar="PATH=SPEC",
                   help="grid of variants, e.g. plant.input_delay=0.015:0.025:3 or "
                        "plant.input_delay=0.015,0.025 (product over repeats)")
    p.add_argument("--aggregate", choices=("worst", "mean"), default="worst",
                   help="objective over the variants: worst (default) or mean")
    p.add_argument("--pareto", metavar="OBJ1,OBJ2[,...]",
                   help="Pareto front of these objectives by NSGA-II (needs pymoo), e.g. "
                        "'itae,-delay_margin' ('-' maximises); --popsize and --maxiter set "
                        "population (40) and generations (25)")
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
                   help="folder for tune.json, tuned.toml and convergence.png (or "
                        "pareto.csv/json/png) (default: tune-results)")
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
