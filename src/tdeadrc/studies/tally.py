"""What the candidates of a search amounted to (for :func:`tdeadrc.studies.tune.tune`).

A search scores a candidate that is invalid, does not converge or has no defined
objective with a penalty, so that it can go on; this module keeps the account of them so
that the penalty is never mistaken for a result: :class:`Tally` counts candidates by
outcome and groups the errors of invalid ones, :meth:`Tally.failure` says in one line why
none counts (raised as :class:`TuneError`), and :func:`on_bound` finds the tuned
parameters whose best value sits on a bound of its range (warned as
:class:`BoundWarning`).
"""

from __future__ import annotations

import re
from typing import Mapping

import numpy as np

from ..sim.batch import BatchResult

#: distance to a bound, relative to the range's width, that counts as "on the bound"
BOUND_TOL = 1e-6

_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


class TuneError(RuntimeError):
    """No candidate of the search converged; the message says why (one line)."""


class BoundWarning(UserWarning):
    """The best point found sits on a bound of its range: the optimum may lie outside."""


class Tally:
    """Candidates evaluated so far, by outcome.

    Attributes
    ----------
    counts : dict
        ``converged`` (with a defined objective), ``oscillating``, ``diverged``,
        ``invalid``, and ``undefined`` (converged, objective undefined).
    errors : dict
        Message of an invalid candidate with its numbers masked → ``[count, first
        message]``, so that ``tde.L = 0.0015 …`` and ``tde.L = 0.0017 …`` count as one.
    """

    def __init__(self) -> None:
        self.counts = dict.fromkeys(("converged", "oscillating", "diverged", "invalid",
                                     "undefined"), 0)
        self.errors: dict[str, list] = {}

    @property
    def n(self) -> int:
        return sum(self.counts.values())

    def add(self, res: BatchResult, good: np.ndarray) -> None:
        """Count a batch; ``good`` marks the candidates whose objective counts."""
        c, names = self.counts, res.status_names()
        c["converged"] += int(good.sum())
        c["undefined"] += int((res.converged & ~good).sum())
        for k in ("oscillating", "diverged", "invalid"):
            c[k] += names.count(k)
        for text in res.errors.values():
            msg = text.split("): ", 1)[-1]        # drop "parameter set i (values): "
            self.errors.setdefault(_NUMBER.sub("#", msg), [0, msg])[0] += 1

    def failure(self, objective_text: str) -> str:
        """Why no candidate counts, in one line."""
        c, n = self.counts, self.n
        common = max(self.errors.values(), key=lambda e: e[0], default=None)
        if n and c["invalid"] == n:
            return f"all {n} candidates invalid: {common[1]}" + (
                f" ({common[0]} of them; {len(self.errors)} kinds of error)"
                if common[0] < n else "")
        parts = [f"{c[k]} {w}" for k, w in (
            ("diverged", "diverged"), ("oscillating", "oscillating"),
            ("undefined", f"converged with {objective_text} undefined"),
            ("invalid", "invalid")) if c[k]]
        return (f"no candidate converged in {n} runs ({', '.join(parts)})"
                + (f"; most common error ({common[0]}x): {common[1]}" if common else ""))


def on_bound(best: Mapping[str, float], bounds: Mapping[str, tuple[float, float]],
             tol: float = BOUND_TOL) -> dict[str, str]:
    """Parameters whose best value is within ``tol × (high − low)`` of a bound, with the
    bound (``"lower"`` or ``"upper"``)."""
    out = {}
    for name, (lo, hi) in bounds.items():
        if name in best and min(best[name] - lo, hi - best[name]) <= tol * (hi - lo):
            out[name] = "lower" if best[name] - lo <= hi - best[name] else "upper"
    return out


def bound_message(best: Mapping[str, float], bounds: Mapping[str, tuple[float, float]],
                  near: Mapping[str, str]) -> str:
    """The text of the :class:`BoundWarning` for the parameters ``near`` a bound."""
    where = "; ".join(f"{n} = {best[n]!r} on its {side} bound of "
                      f"[{bounds[n][0]!r}, {bounds[n][1]!r}]" for n, side in near.items())
    return f"best point on a bound: {where}; the optimum may lie outside the range"


__all__ = ["BOUND_TOL", "BoundWarning", "Tally", "TuneError", "bound_message", "on_bound"]
