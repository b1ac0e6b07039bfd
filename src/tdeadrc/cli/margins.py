"""``tdeadrc margins``: stability margins of a scenario's loops, with exact delays.

``tdeadrc margins FILE.toml [--controller NAME] [--json] [--set KEY=VALUE] ...``
prints, per controller, the allmargin-style summary of the loop broken at the plant input
(:func:`tdeadrc.analysis.stability.analyse`); ``--json`` prints it as JSON (non-finite numbers as
``null``).  A loop whose gain never crosses 0 dB has no phase or delay margin: that is
reported as an error (exit status 2), like every bad input.  A closed loop the Nyquist count
finds unstable has no delay margin either: it is printed as ``none (closed loop unstable)``
and is ``null`` in the JSON.  Phase margins follow python-control's convention
(:mod:`tdeadrc.analysis.margins`).  ``--out DIR`` writes each controller's Bode and Nyquist
figure there; ``--paper-style`` also prints the closed-loop numbers of the paper's reading
(always in the JSON).

The default ``--mode auto`` analyses the model that matches the simulated controller
(:mod:`tdeadrc.analysis.modelchoice`) and says which and why.  Where the loop holds a
nonlinearity (nonlinear plant, saturation, hysteresis, fhan/fal), the delay and gain
margins of the simulated loop are measured too (:mod:`tdeadrc.analysis.confirm`) and
the *headline* figure is the one the simulation confirms; ``--no-confirm`` skips that
(quicker, the figures are then marked unconfirmed); ``--simulate`` also confirms a
linear loop and runs the trend-based delay sweep of Section 4.7.
"""

from __future__ import annotations

import json
import math
import sys

from ..output.margintext import describe, sweep_line
from ..output.margintext import value_text as _s
from .main import UsageError, _add_scenario_args


def register(subparsers) -> None:
    """Add the ``margins`` sub-command to ``subparsers``."""
    p = subparsers.add_parser(
        "margins", help="gain, phase and delay margins and the Nyquist verdict of each "
                        "controller's linearised loop (exact delays)")
    _add_scenario_args(p)
    p.add_argument("--controller", action="append", default=[], metavar="NAME",
                   help="analyse only this controller (repeatable; default: all)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--mode", choices=("auto", "continuous", "discrete"), default="auto",
                   help="time base of the linear model (default auto: the sampled-data "
                        "model for a controller with a sampled element the continuous "
                        "model does not show - TDE, sample_time > dt, the ZOH ESO, an "
                        "unfiltered derivative - or where the two models disagree; "
                        "otherwise the continuous design model)")
    p.add_argument("--no-confirm", dest="confirm", action="store_false",
                   help="do not measure the margins of the simulated loop (by default done "
                        "where the loop holds a nonlinearity)")
    p.add_argument("--break-at", dest="break_at", choices=("input", "output"),
                   default="input", help="where the loop is broken (default: plant input)")
    p.add_argument("--actuator-gain", dest="actuator_gain", default="1",
                   metavar="G|hysteresis",
                   help="actuator gain of the linear model: a number, or 'hysteresis' for "
                        "the hysteresis' small-signal slope (default 1)")
    p.add_argument("--simulate", action="store_true",
                   help="also confirm a linear loop's margins by simulation, and run the "
                        "trend-based delay sweep (bisection over 40 s runs)")
    p.add_argument("--paper-style", dest="paper_style", action="store_true",
                   help="also print the paper-style numbers (read from the closed loop r->y; "
                        "not stability margins)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write each controller's Bode/Nyquist figure here "
                        "(stability_<controller>.png)")
    p.set_defaults(func=run)


def _gain(text: str, scn) -> float:
    from ..analysis.freqresp import hysteresis_small_signal_gain

    if text == "hysteresis":
        return hysteresis_small_signal_gain(scn)
    try:
        g = float(text)
    except ValueError:
        raise UsageError(f"--actuator-gain = {text!r}: expected a number or 'hysteresis'"
                         ) from None
    if not math.isfinite(g) or g == 0.0:
        raise UsageError(f"--actuator-gain = {text!r}: must be a finite, non-zero number")
    return g


def run(args) -> int:
    """Handle ``tdeadrc margins``."""
    from ..analysis.freqresp import LinearizationError
    from ..analysis.margins import MarginError
    from ..analysis.stability import analyse
    from ..scenario.config import Scenario
    from ..scenario.load import load_scenario

    scn = load_scenario(args.scenario, args.overrides)
    if not isinstance(scn, Scenario):
        raise UsageError(f"{args.scenario}: an open-loop experiment ({scn.kind}) has no "
                         "controller, so no loop to analyse")
    names = [c.name for c in scn.controllers]
    for n in args.controller:
        if n not in names:
            raise UsageError(f"--controller {n!r}: no such controller in scenario "
                             f"{scn.name!r} (have: {', '.join(names)})")
    chosen = args.controller or names
    gain = _gain(args.actuator_gain, scn)
    confirm = True if args.simulate else ("auto" if args.confirm else False)
    modes = {}
    out = []
    written = []
    for name in chosen:
        try:
            a = analyse(scn, name, mode=args.mode, actuator_gain=gain, at=args.break_at,
                        discrete_check=args.mode == "auto", small_signal=False,
                        simulate_sweep=args.simulate, confirm=confirm)
        except (LinearizationError, MarginError) as e:
            raise UsageError(f"controller {name!r}: {e}") from None
        modes[name] = a.mode
        m = a.margins
        if m.gain_crossovers.size == 0:
            lo, hi = m.omega_range
            raise UsageError(f"controller {name!r}: the loop gain never crosses 0 dB between "
                             f"{lo:.3g} and {hi:.4g} rad/s, so it has no phase or delay margin")
        d = a.to_dict()
        d["mode"] = modes[name]
        d["break_at"] = args.break_at
        out.append(d)
        if args.out is not None:
            written.append(_figure(scn, name, args, gain, m, modes[name]))
    if args.json:
        print(json.dumps({"scenario": scn.name, "controllers": out}, indent=2,
                         allow_nan=False))
        _list_written(written)
        return 0
    shown = sorted(set(modes.values()))
    mode_text = shown[0] if len(shown) == 1 else "/".join(shown) + " (per controller)"
    print(f"{scn.name}: loop broken at the plant {args.break_at}, {mode_text} time, exact "
          f"delays, actuator gain {gain:g}")
    for d in out:
        st = {True: "stable", False: "UNSTABLE", None: "undetermined"}[d["closed_loop_stable"]]
        dm = ("none (closed loop unstable)" if d["closed_loop_stable"] is False
              else _s(d["delay_margin_s"], "s"))
        print(f"  {d['controller']}: Gm {_s(d['gain_margin_db'], 'dB')} @ "
              f"{_s(d['phase_crossover_rad_s'], 'rad/s')}, Pm {_s(d['phase_margin_deg'], 'deg')}"
              f" @ {_s(d['gain_crossover_rad_s'], 'rad/s')}, delay margin {dm}; "
              f"Nyquist N = {d['nyquist_encirclements']}, "
              f"P = {d['open_loop_unstable_poles']} -> closed loop {st}")
        for line in describe(d):
            print(f"    {line}")
        if args.paper_style:
            ps = d["paper_style"]
            print(f"    paper-style (closed loop r->y, not a stability margin): Gm "
                  f"{_s(ps['gain_margin_db'], 'dB')}, Pm {_s(ps['phase_margin_deg'], 'deg')}, "
                  f"DM {_s(ps['delay_margin_s'], 's')}")
        if "simulated" in d:
            print(f"    {sweep_line(d['simulated'])}")
        for note in d["notes"]:
            print(f"    note: {note}")
    _list_written(written)
    return 0


def _figure(scn, name: str, args, gain: float, m, mode: str):
    """Write the Bode/Nyquist figure of controller ``name`` into ``args.out``; its path."""
    from ..analysis.freqresp import LinearLoop
    from ..analysis.plots import stability_figure
    from ..output.files import out_path

    ll = LinearLoop(scn, scn.controller(name), mode, gain)
    # the figure draws the loop broken at the plant input: its margins are marked on it
    if args.break_at != "input":
        m = ll.margins("input")
    path = out_path(args.out, f"stability_{name}", ".png", "controller name")
    return stability_figure(ll, m, path, f"{scn.name}, {name}: loop broken at the plant "
                                         f"input, {mode} time, exact delays")


def _list_written(paths) -> None:
    # on stderr, so that --json's output stays one JSON document
    for p in paths:
        print(f"wrote {p}", file=sys.stderr)
