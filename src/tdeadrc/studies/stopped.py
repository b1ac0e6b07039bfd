"""Why the runs of a sweep stopped: the first one the loop stopped early, simulated again.

A batch keeps no trajectories, so the cause of a run's stop (:mod:`tdeadrc.sim.diagnosis`)
is not known from it; :func:`first_stop` simulates that one grid point on its own, which
costs one run (and its diagnosis) however many stopped.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ..scenario.config import Scenario
from ..scenario.fields import resolve_field

if TYPE_CHECKING:
    from .sweep import SweepResult


def first_stop(scenario: Scenario, res: "SweepResult") -> dict[str, Any] | None:
    """Why the first run the loop stopped early stopped (controller by controller, grid
    order): that one point is simulated again on its own, and its
    :attr:`tdeadrc.sim.timeresp.Result.cause` given as ``{"controller", "point", "t",
    "cause"}`` (``cause`` ``None`` for a finite output beyond the divergence bound); ``None``
    when no run stopped early.  One run more, however many stopped: the batch keeps no
    trajectories to look into.
    """
    from ..scenario.load import with_values
    from ..sim.timeresp import simulate
    from .evaluate import dotted_path

    for c in res.controllers:
        b = res.batches[c]
        if b.n_steps is None:
            continue
        stopped = np.flatnonzero((b.steps >= 0) & (b.steps < b.n_steps))
        if not stopped.size:
            continue
        i = int(stopped[0])
        ctrl = scenario.controller(c)
        point = {a.name: float(b.values[i, j]) for j, a in enumerate(res.axes)}
        paths = {dotted_path(scenario, resolve_field(scenario, ctrl, a.name).keys): v
                 for a, v in zip(res.axes, point.values())}
        r = simulate(with_values(scenario, paths), c, record=False)
        return {"controller": c, "point": point, "t": r.diverged_at,
                "cause": None if r.cause is None else r.cause.to_dict()}
    return None


__all__ = ["first_stop"]
