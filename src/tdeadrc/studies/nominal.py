"""The controller as designed, while the plant around it varies.

A controller may fill in a value from the plant: the default ``eso.design_delay`` is the
plant's total delay ``plant.input_delay + plant.output_delay``
(:meth:`tdeadrc.scenario.config.Controller.derived`).  Two questions differ here:

* *robustness* (the tuner's band, the worst case of ``tdeadrc tune`` / ``pareto`` over
  ``--variant`` / ``--variant-grid``, the simulated margin confirmation): how does the
  controller designed for the nominal plant cope with plants it was not designed for?
  A value it derives from a varied plant field keeps its *nominal* value
  (:func:`held_values`); letting it follow each variant would hand the controller the
  true delay of every variant, which it does not know;
* a *sweep* of a plant field: every point is the scenario with that field set, so what
  the controller derives from it is derived again at every point, as a single run of that
  scenario would (:func:`following_values` names those values, and the sweep says so).
"""

from __future__ import annotations

from typing import Iterable

from ..scenario.config import Controller


def _touches(varied: str, source: str) -> bool:
    """A varied path changes ``source`` (equal, or one holds the other: ``plant.num.0``
    and ``plant.num``)."""
    return (varied == source or varied.startswith(source + ".")
            or source.startswith(varied + "."))


def following_values(ctrl: Controller, varied: Iterable[str]) -> dict[str, str]:
    """Values ``ctrl`` derives from a varied field: controller-relative path → formula.

    Parameters
    ----------
    ctrl : Controller
        The controller as validated in the nominal scenario.
    varied : iterable of str
        Dotted paths of the varied fields, scenario-level (``plant.input_delay``) or
        relative to the controller (``nlsef.omega_c``), as :meth:`Controller.derived`
        names its sources.
    """
    varied = list(varied)
    return {path: formula for path, (formula, sources) in ctrl.derived().items()
            if any(_touches(v, s) for v in varied for s in sources)}


def swept_follows(ctrl: Controller, swept: Iterable[str]) -> dict[str, str]:
    """What a sweep derives again at every point: :func:`following_values` of the swept
    paths, less the values the sweep sets itself."""
    swept = list(swept)
    return {k: f for k, f in following_values(ctrl, swept).items() if k not in swept}


def follows_text(follows: dict[str, dict[str, str]]) -> str:
    """One line per controller of :func:`swept_follows` results ("" if none)."""
    return "\n".join(f"  {c}: " + ", ".join(f"{k} = {f}" for k, f in fl.items())
                     + " is derived again at every grid point (set it to hold it)"
                     for c, fl in follows.items() if fl)


def held_values(ctrl: Controller, varied: Iterable[str]) -> dict[str, float]:
    """The nominal values of what ``ctrl`` derives from the varied plant fields.

    Set on a plant variant, they keep the controller as designed for the nominal plant.

    Parameters
    ----------
    ctrl : Controller
        The controller as validated in the nominal scenario (its derived values are the
        nominal design).
    varied : iterable of str
        Dotted paths the variant sets; only scenario-level ones (not the controller's own
        fields, ``controllers.NAME...``) count as the plant varying.

    Returns
    -------
    dict
        Controller-relative path (``eso.design_delay``) → its nominal value.
    """
    plant = [v for v in varied if not v.startswith("controllers.")]
    out = {}
    for path in following_values(ctrl, plant):
        block, _, name = path.rpartition(".")
        out[path] = float(getattr(getattr(ctrl, block) if block else ctrl, name))
    return out


__all__ = ["following_values", "follows_text", "held_values", "swept_follows"]
