"""The tuner's optimiser: :func:`tdeadrc.tune` from the page's design, with constraints.

* the fields searched: ``ωc, ωo`` of a bandwidth design, else the fields the user has set
  on the controller, each within a factor 3 of its current value (:func:`tune_params`);
* the constraints: the ``tdeadrc tune --require`` expressions, parsed by the same parser
  with the same message (:func:`parse_require`);
* the search: :func:`tdeadrc.tune` (ITAE, differential evolution, a seed), the outcome
  reported as ``tdeadrc tune`` reports it
  (:meth:`~tdeadrc.studies.tuneresult.TuneResult.constraint_status`), or rejected with
  the CLI's reason (:func:`optimise`), and the ``tdeadrc tune`` line of the same search
  (:func:`tune_cli_line`).

No web code here: :mod:`tdeadrc.ui.optimiser` holds the page's controls.
"""

from __future__ import annotations

import html
from dataclasses import dataclass
from typing import Any, Callable

from .actions import ActionError, design_knobs
from .session import COMPUTE_LOCK, Design


def tune_params(design: Design) -> dict[str, tuple[float, float]]:
    """Fields the optimiser varies: ``ωc, ωo`` of a bandwidth design, else the fields the
    user has set on this controller; each within a factor 3 of its current value."""
    scn = design.scenario()
    name = design.controller
    dk = design_knobs(scn, name)
    c = scn.controller(name)
    if dk.speed is not None:
        cur = {"nlsef.omega_c": c.nlsef.omega_c, "eso.omega_o": c.eso.omega_o}
    else:
        cur = dict(design.values.get(name, {}))
    cur = {k: v for k, v in cur.items() if v > 0}
    if not cur:
        raise ActionError("optimiser: set (change) the fields to tune first, or use a "
                          "bandwidth design (nlsef.omega_c, eso.omega_o)")
    return {k: (v / 3.0, v * 3.0) for k, v in cur.items()}


#: search settings of the page's optimiser (a short search: the user runs it again)
TUNE_DEFAULTS = {"generations": 10, "popsize": 5, "seed": 0}


def constraint_names(design: Design) -> tuple[str, ...]:
    """The index names a constraint may use, as :func:`tdeadrc.tune` allows them."""
    from ..studies.evaluate import Problem

    return Problem(design.scenario(), design.controller, [], [], "worst", None).metric_names()


def parse_require(design: Design, text: str) -> list[str]:
    """The constraints typed on the page, one per line (blank lines ignored), each checked
    as ``tdeadrc tune --require`` checks it.

    Raises
    ------
    ConfigError
        The first constraint that does not parse, with the CLI's message
        (``--require 'x >= 1': unknown index 'x' ...``).
    """
    from ..studies.objective import parse_constraints

    lines = [ln.strip() for ln in (text or "").splitlines() if ln.strip()]
    parse_constraints(lines, constraint_names(design))
    return lines


def _setting(name: str, v: Any, low: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or v != int(v) or v < low:
        raise ActionError(f"optimiser {name} = {v!r}: must be a whole number >= {low}")
    return int(v)


def tune_cli_line(design: Design, require: list[str], generations: int, popsize: int,
                  seed: int) -> str:
    """The ``tdeadrc tune`` command that runs the same search as the page."""
    import shlex

    params = tune_params(design)
    parts = ["tdeadrc", "tune", shlex.quote(design.label), "--controller",
             shlex.quote(design.controller)]
    for ov in design.overrides():
        parts += ["--set", shlex.quote(ov)]
    for k, (lo, hi) in params.items():
        parts += ["--param", shlex.quote(f"{k}={lo!r}:{hi!r}")]
    parts += ["--popsize", str(popsize), "--maxiter", str(generations), "--seed", str(seed)]
    for r in require:
        parts += ["--require", shlex.quote(r)]
    return " ".join(parts)


@dataclass
class TuneOutcome:
    """What the page's optimiser found.

    Attributes
    ----------
    values : dict or None
        The design's values with the best point set; ``None`` when the search returned no
        design (rejected: see :attr:`rejected`).
    constraints : list of (str, str)
        Each constraint and how it is met (:meth:`TuneResult.constraint_status`, the words
        ``tdeadrc tune`` prints), or ``(text, "rejected")`` for a rejected search.
    summary : str
        One line: stop reason, runs, the objective and the best point.
    rejected : str or None
        Why no design is returned (the :class:`~tdeadrc.studies.tally.TuneError` message,
        which ``tdeadrc tune`` prints as its error).
    cli : str
        The ``tdeadrc tune`` line of the same search.
    warnings : list of str
        Warnings of the search (a best point on a bound).
    """

    values: dict | None
    constraints: list[tuple[str, str]]
    summary: str
    rejected: str | None
    cli: str
    warnings: list[str]

    @property
    def met_line(self) -> str:
        """``constraints met: ...`` as ``tdeadrc tune`` prints it ('' without constraints
        or when the design was rejected)."""
        if self.rejected is not None or not self.constraints:
            return ""
        return "constraints met: " + "; ".join(f"{t} ({how})" for t, how in self.constraints)


def optimise(design: Design, generations: int, progress: Callable,
             require: list[str] | None = None, popsize: int = TUNE_DEFAULTS["popsize"],
             seed: int = TUNE_DEFAULTS["seed"]) -> TuneOutcome:
    """:func:`tdeadrc.tune` (ITAE, differential evolution) from the current design, with
    the constraints ``require`` (``tdeadrc tune --require``): a margin constraint is held
    on the linear model during the search and confirmed by simulation on the design it
    returns; a design the simulation contradicts, or a search where no candidate meets the
    constraints, returns no design (:attr:`TuneOutcome.rejected`)."""
    import warnings

    from ..studies.tally import BoundWarning, TuneError
    from ..studies.tune import tune

    generations = _setting("generations", generations, 1)
    popsize = _setting("population", popsize, 1)
    seed = _setting("seed", seed, 0)
    require = list(require or [])
    params = tune_params(design)
    cli = tune_cli_line(design, require, generations, popsize, seed)
    scn = design.scenario()
    with COMPUTE_LOCK, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BoundWarning)
        try:
            res = tune(scn, params, controller=design.controller, maxiter=generations,
                       popsize=popsize, seed=seed, callback=progress, margins=False,
                       require=require or None)
        except TuneError as e:
            why = " ".join(str(e).split())
            return TuneOutcome(None, [(r, "rejected") for r in require],
                               f"optimiser: rejected design: {why}", why, cli, [])
    notes = [" ".join(str(w.message).split()) for w in caught
             if issubclass(w.category, BoundWarning)]
    values = {k: dict(v) for k, v in design.values.items()}
    values.setdefault(design.controller, {}).update(
        {res.paths[k]: float(v) for k, v in res.best.items()})
    summary = (f"optimiser ({res.stop}, {res.nfev} runs): ITAE {res.objective:.6g} at "
               + ", ".join(f"{res.paths[k]} = {v:.6g}" for k, v in res.best.items()))
    return TuneOutcome(values, res.constraint_status(), summary, None, cli, notes)


def outcome_html(o: TuneOutcome | None) -> str:
    """The optimiser's outcome: the constraints' status table, the reproducing line."""
    if o is None:
        return ""
    rows = "".join(f"<tr><td><code>{html.escape(t)}</code></td><td data-constraint="
                   f"'{html.escape(t, quote=True)}'>{html.escape(how)}</td></tr>"
                   for t, how in o.constraints)
    table = (f"<table class='metrics' aria-label='constraint status'><thead><tr>"
             f"<th>constraint</th><th>status</th></tr></thead><tbody>{rows}</tbody></table>"
             if rows else "")
    if o.rejected is not None:
        head = (f"<div id='tune-rejected' role='alert' style='color:#c62828'><b>rejected "
                f"design</b>: {html.escape(o.rejected)} (the design on the page is "
                "unchanged)</div>")
    else:
        head = (f"<div id='tune-met' style='color:#2e7d32'>"
                f"{html.escape(o.met_line or 'no constraints')}</div>")
    warn = "".join(f"<div style='color:#ef6c00'>warning: {html.escape(w)}</div>"
                   for w in o.warnings)
    return (f"<div style='font:12px sans-serif' aria-label='optimiser result'>{head}{table}"
            f"{warn}<div>same search: <code id='tune-cli'>{html.escape(o.cli)}</code></div>"
            "</div>")


__all__ = ["TUNE_DEFAULTS", "TuneOutcome", "constraint_names", "optimise", "outcome_html",
           "parse_require", "tune_cli_line", "tune_params"]
