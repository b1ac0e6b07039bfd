"""Warnings about a valid scenario that will probably not do what its author meant.

Each warning is a :class:`TdeadrcWarning` (a ``UserWarning``) of a named category, issued
with :func:`warnings.warn` when a scenario is loaded (:func:`issue_warnings`, called by
:func:`tdeadrc.scenario.config.validate_scenario`); the command line prints each one once,
on one line.  Filter them as usual, e.g.
``warnings.simplefilter("ignore", DiscretizationWarning)``.

* :class:`ControlLawWarning`: the paper's law ``u_A = u0 − g0·b0DC·z3`` with
  ``g0·b0DC`` more than 1 % away from ``1/b0``.  The ESO is fed ``b0·u_A``, so only
  ``g0·b0DC·b0 = 1`` cancels the estimated disturbance exactly; otherwise a steady offset
  or a changed loop gain remains (SPEC §7).
* :class:`DiscretizationWarning`: an explicit-Euler block outside its stability region at
  the step ``dt``.  The loop integrates the ESO and the TD by explicit Euler; inside their
  linear zones they are the linear systems ``ż = A z + …``, and Euler's update matrix
  ``I + dt·A`` must have every eigenvalue inside the unit circle.  ESO:
  ``A_o = [[−l1, 1, 0], [−l2, 0, 1], [−l3, 0, 0]]`` with ``l = (β01, β02 δ^(a2−1),
  β03 δ^(a3−1))`` (bandwidth gains: stable iff ``ωo·dt < 2``); TD:
  ``[[0, 1], [−1/h0², −2/h0]]`` (stable iff ``dt/h0 < 2``).
"""

from __future__ import annotations

import warnings

import numpy as np


class TdeadrcWarning(UserWarning):
    """Base class of the warnings about a scenario."""


class ControlLawWarning(TdeadrcWarning):
    """The control law's gains do not cancel the estimated disturbance."""


class DiscretizationWarning(TdeadrcWarning):
    """An explicitly integrated block is unstable at the chosen step."""


#: relative tolerance on ``g0·b0DC·b0 = 1`` before :class:`ControlLawWarning`
LAW_TOLERANCE = 0.01


def eso_euler_matrix(gains, dt: float) -> np.ndarray:
    """``I + dt·A_o``: one explicit-Euler step of the linear(-zone) ESO's error dynamics.

    ``gains`` are the ``n + 1`` linear-zone gains ``l_i`` (ADRC of order ``n``):
    ``A_o`` has ``−l`` in its first column and ones on its superdiagonal.
    """
    m = len(gains)
    A_o = np.diag(np.ones(m - 1), 1)
    A_o[:, 0] = -np.asarray(gains, float)
    return np.eye(m) + dt * A_o


def td_euler_matrix(h0: float, dt: float) -> np.ndarray:
    """``I + dt·A`` of the TD's linear zone: ``v̇1 = v2``, ``v̇2 = −(v1 − r)/h0² − 2 v2/h0``
    (``r`` the reference)."""
    return np.eye(2) + dt * np.array([[0.0, 1.0], [-1.0 / h0**2, -2.0 / h0]])


def spectral_radius(M: np.ndarray) -> float:
    """Largest eigenvalue modulus of ``M``."""
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def scenario_warnings(scn) -> list[tuple[type[TdeadrcWarning], str]]:
    """``(category, message)`` of every warning about the validated scenario ``scn``."""
    out: list[tuple[type[TdeadrcWarning], str]] = []
    if not hasattr(scn, "controllers"):
        return out
    dt = scn.simulation.dt
    for i, c in enumerate(scn.controllers):
        if c.is_pid:
            continue          # no ESO, TD or ADRC law to check
        where = f"controllers[{i}] ({c.name})"
        law, eso = c.law, c.eso
        if law.kind == "paper":
            prod = law.g0 * law.b0dc * eso.b0
            if not abs(prod - 1.0) <= LAW_TOLERANCE:
                out.append((ControlLawWarning,
                            f"{where}: law.kind = 'paper' with g0·b0dc = {law.g0 * law.b0dc:.6g}"
                            f", but 1/b0 = {1.0 / eso.b0:.6g} (g0·b0dc·b0 = {prod:.6g}, more "
                            f"than {LAW_TOLERANCE:.0%} from 1): the estimated disturbance is "
                            "not cancelled; set g0 = 1/(b0·b0dc) or use law.kind = 'textbook'"))
        gains = eso.linear_zone_gains()
        rho = spectral_radius(eso_euler_matrix(gains, dt))
        if not rho < 1.0:
            bw = (f"omega_o·dt = {eso.omega_o * dt:.3g}"
                  + (" (stable below 2)" if eso.order == 2 else "")
                  if eso.omega_o is not None else f"beta01·dt = {gains[0] * dt:.3g}")
            out.append((DiscretizationWarning,
                        f"{where}: the ESO integrated by explicit Euler at dt = {dt:g} s is "
                        f"unstable (linear-zone gains {', '.join(f'{g:.4g}' for g in gains)}"
                        f": spectral radius {rho:.4g} >= 1; {bw}); lower the observer gains "
                        "or the step"))
        if c.td.kind == "han":
            rho = spectral_radius(td_euler_matrix(c.td.h0, dt))
            if not rho < 1.0:
                out.append((DiscretizationWarning,
                            f"{where}: the tracking differentiator integrated by explicit "
                            f"Euler at dt = {dt:g} s is unstable (dt/h0 = {dt / c.td.h0:.3g}, "
                            "stable below 2); raise td.h0 or lower the step"))
    return out


def issue_warnings(scn, stacklevel: int = 2) -> None:
    """:func:`warnings.warn` each of :func:`scenario_warnings` ``(scn)``."""
    for category, message in scenario_warnings(scn):
        warnings.warn(message, category, stacklevel=stacklevel + 1)
