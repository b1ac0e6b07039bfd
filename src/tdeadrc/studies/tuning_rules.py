"""PID tuning rules from a first-order-plus-dead-time model, and identifying that model.

A FOPDT model ``G(s) = K e^{−θ s} / (T s + 1)`` (static gain ``K``, time constant ``T``
[s], dead time ``θ`` [s]) is what most tuning rules start from.  :func:`fit_fopdt`
identifies it from an open-loop step (of a scenario's plant, :func:`step_of_plant`, or of
measured data); :func:`rules` gives the gains of each rule below, in the parallel form of
the ``PID`` structure (``kp = Kc``, ``ki = Kc/Ti``, ``kd = Kc Td``).

Rules (``Kc`` proportional gain, ``Ti`` integral time, ``Td`` derivative time):

* **SIMC PI** (Skogestad 2003), closed-loop time constant ``τc`` (default ``τc = θ``,
  "tight but robust"): ``Kc = T / (K (τc + θ))``, ``Ti = min(T, 4 (τc + θ))``;
* **AMIGO PI** (Åström & Hägglund 2004):
  ``Kc = 0.15/K + (0.35 − θT/(θ + T)²) T/(K θ)``,
  ``Ti = 0.35 θ + 13 θ T² / (T² + 12 θ T + 7 θ²)``;
* **AMIGO PID**: ``Kc = (0.2 + 0.45 T/θ)/K``, ``Ti = θ (0.4 θ + 0.8 T)/(θ + 0.1 T)``,
  ``Td = 0.5 θ T/(0.3 θ + T)``;
* **Ziegler–Nichols step response** (reaction curve, ``a = K θ / T``): P ``Kc = 1/a``;
  PI ``Kc = 0.9/a, Ti = 3 θ``; PID ``Kc = 1.2/a, Ti = 2 θ, Td = θ/2``.

For rules with a derivative, the suggested filter time is ``tf = Td/10`` (the common
``N = 10``); ``b = c = 1`` (the rules' own setpoint weighting is not applied).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize


@dataclass(frozen=True)
class FOPDT:
    """``K e^{−θ s}/(T s + 1)`` and, when identified, the fit's quality."""

    K: float
    T: float
    theta: float
    rms_error: float = 0.0           # RMS of y − model over the fitted samples
    relative_error: float = 0.0      # rms_error / |K · step|

    def step(self, t: np.ndarray, amplitude: float = 1.0) -> np.ndarray:
        """Step response ``K A (1 − e^{−(t−θ)/T})`` for ``t > θ``, else 0."""
        t = np.asarray(t, float)
        tau = np.clip(t - self.theta, 0.0, None)
        return self.K * amplitude * (1.0 - np.exp(-tau / self.T))


@dataclass(frozen=True)
class Rule:
    """Gains of one tuning rule, in both the ideal and the parallel form."""

    name: str
    Kc: float
    Ti: float                        # [s]; inf: no integral action
    Td: float                        # [s]

    @property
    def kp(self) -> float:
        return self.Kc

    @property
    def ki(self) -> float:
        return 0.0 if math.isinf(self.Ti) else self.Kc / self.Ti

    @property
    def kd(self) -> float:
        return self.Kc * self.Td

    def pid_config(self) -> dict[str, float]:
        """The ``pid = {...}`` table of a ``PID`` controller with these gains."""
        return {"kp": self.kp, "ki": self.ki, "kd": self.kd, "tf": self.Td / 10.0}


def _check(K: float, T: float, theta: float) -> None:
    if not (math.isfinite(K) and K != 0.0):
        raise ValueError(f"K = {K!r}: the static gain must be finite and non-zero")
    if not (math.isfinite(T) and T > 0.0):
        raise ValueError(f"T = {T!r}: the time constant must be > 0 s")
    if not (math.isfinite(theta) and theta > 0.0):
        raise ValueError(f"theta = {theta!r}: these rules need a dead time > 0 s")


def simc_pi(K: float, T: float, theta: float, tau_c: float | None = None) -> Rule:
    """SIMC PI; ``tau_c`` defaults to ``θ``."""
    _check(K, T, theta)
    tc = theta if tau_c is None else tau_c
    if not (math.isfinite(tc) and tc > 0.0):
        raise ValueError(f"tau_c = {tau_c!r}: must be > 0 s")
    return Rule("SIMC PI", T / (K * (tc + theta)), min(T, 4.0 * (tc + theta)), 0.0)


def amigo_pi(K: float, T: float, theta: float) -> Rule:
    _check(K, T, theta)
    Kc = 0.15 / K + (0.35 - theta * T / (theta + T) ** 2) * T / (K * theta)
    Ti = 0.35 * theta + 13.0 * theta * T**2 / (T**2 + 12.0 * theta * T + 7.0 * theta**2)
    return Rule("AMIGO PI", Kc, Ti, 0.0)


def amigo_pid(K: float, T: float, theta: float) -> Rule:
    _check(K, T, theta)
    Kc = (0.2 + 0.45 * T / theta) / K
    Ti = theta * (0.4 * theta + 0.8 * T) / (theta + 0.1 * T)
    Td = 0.5 * theta * T / (0.3 * theta + T)
    return Rule("AMIGO PID", Kc, Ti, Td)


def ziegler_nichols(K: float, T: float, theta: float, kind: str = "PID") -> Rule:
    """Ziegler–Nichols step-response rule, ``kind`` in ``{"P", "PI", "PID"}``."""
    _check(K, T, theta)
    a = K * theta / T
    if kind == "P":
        return Rule("Z-N P", 1.0 / a, math.inf, 0.0)
    if kind == "PI":
        return Rule("Z-N PI", 0.9 / a, 3.0 * theta, 0.0)
    if kind == "PID":
        return Rule("Z-N PID", 1.2 / a, 2.0 * theta, 0.5 * theta)
    raise ValueError(f"kind = {kind!r}: must be 'P', 'PI' or 'PID'")


def rules(model: FOPDT, tau_c: float | None = None) -> list[Rule]:
    """Every rule of this module for ``model``."""
    K, T, th = model.K, model.T, model.theta
    return [simc_pi(K, T, th, tau_c), amigo_pi(K, T, th), amigo_pid(K, T, th),
            ziegler_nichols(K, T, th, "P"), ziegler_nichols(K, T, th, "PI"),
            ziegler_nichols(K, T, th, "PID")]


def fit_fopdt(t: np.ndarray, y: np.ndarray, step: float = 1.0, t_step: float = 0.0,
              y0: float | None = None) -> FOPDT:
    """Least-squares FOPDT fit of a step response.

    Parameters
    ----------
    t, y : array_like
        Sample instants [s] and the measured output.
    step : float
        Size of the input step (``u`` after minus ``u`` before).
    t_step : float
        Time of the step [s]; the dead time is counted from it.
    y0 : float, optional
        Output before the step (default: mean of the samples before ``t_step``, or
        ``y[0]``).

    Returns
    -------
    FOPDT
        ``K, T, θ`` minimising ``Σ (y − y0 − model)²``, with the RMS error.  The initial
        guess is the two-point method (28 % and 63 % of the final change).
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if t.ndim != 1 or t.shape != y.shape or t.size < 5:
        raise ValueError(f"t, y: need two 1-D arrays of the same length >= 5 "
                         f"(got {t.shape}, {y.shape})")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise ValueError("t, y: contain non-finite values")
    if not np.all(np.diff(t) > 0):
        raise ValueError("t: must be strictly increasing")
    if not (math.isfinite(step) and step != 0.0):
        raise ValueError(f"step = {step!r}: must be finite and non-zero")
    before = t < t_step
    if y0 is None:
        y0 = float(y[before].mean()) if before.any() else float(y[0])
    ts = t - t_step
    dy = y - y0
    n_tail = max(1, t.size // 20)
    final = float(dy[-n_tail:].mean())
    if final == 0.0:
        raise ValueError("y: the output did not change after the step")
    K0 = final / step
    # two-point initial guess (Smith's method): t28 = θ + T/3, t63 = θ + T
    frac = dy / final
    after = ts >= 0

    def cross(level):
        idx = np.flatnonzero(after & (frac >= level))
        return float(ts[idx[0]]) if idx.size else float(ts[-1])

    t28, t63 = cross(0.283), cross(0.632)
    T0 = max(1.5 * (t63 - t28), 1e-3 * (ts[-1] if ts[-1] > 0 else 1.0))
    th0 = max(t63 - T0, 0.0)
    mask = ts >= 0

    def resid(p):
        K, T, th = p
        return dy[mask] - FOPDT(K, T, th).step(ts[mask], step)

    span = float(ts[mask][-1])
    sol = optimize.least_squares(resid, [K0, T0, th0],
                                 bounds=([-np.inf, 1e-9, 0.0], [np.inf, np.inf, span]),
                                 x_scale=[abs(K0), T0, max(th0, T0)], xtol=1e-15,
                                 ftol=1e-15, gtol=1e-15, method="trf")
    K, T, th = (float(v) for v in sol.x)
    r = resid(sol.x)
    rms = float(np.sqrt(np.mean(r**2)))
    return FOPDT(K, T, th, rms, rms / abs(K * step))


def step_of_plant(scenario, t_final: float | None = None, amplitude: float = 1.0
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Open-loop step of a scenario's plant (initial realisation, base delays).

    Returns ``(t, y)`` on the scenario's grid, the step applied at ``t = 0``.
    """
    from ..plants.lti import simulate_open_loop
    from ..sim.build import base_plant

    dt = scenario.simulation.dt
    tf = scenario.simulation.t_final if t_final is None else t_final
    n = int(round(tf / dt)) + 1
    t = np.arange(n) * dt
    y = simulate_open_loop(base_plant(scenario), np.full(n, float(amplitude)), dt)
    return t, y


__all__ = ["FOPDT", "Rule", "simc_pi", "amigo_pi", "amigo_pid", "ziegler_nichols", "rules",
           "fit_fopdt", "step_of_plant"]
