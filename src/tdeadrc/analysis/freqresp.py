"""Linearised frequency response of a configured ADRC loop, with exact transport delays.

:class:`LinearLoop` turns the very configuration objects the simulator runs
(:class:`tdeadrc.scenario.config.Scenario`, :class:`tdeadrc.scenario.config.Controller`, the plant of
:func:`tdeadrc.sim.build.base_plant`, the predictor gains of
:func:`tdeadrc.blocks.espo.model_based_gains`) into block frequency responses and assembles the
loop from them.  Every delay is the exact factor ``e^{−jωτ}``; nothing is Padé-approximated.

Linear model (SPEC §14), each block in the linear zone of its nonlinearity:

* NLSEF ``u0 = kp e1 + kd e2`` with ``(kp, kd) = Controller.nlsef.pd_gains()`` (fhan's
  linear zone gives ``kp = 1/h1²``, ``kd = 2c/h1``);
* ESO with fal in its linear zone, ``fal(e, a, δ) = e/δ^{1−a}``, so its gains are
  ``l1 = β01``, ``l2 = β02 δ^{a2−1}``, ``l3 = β03 δ^{a3−1}``:
  ``ż = A_o z + l y_m + e2 b0 u_E(t − τd)`` with ``A_o = [[−l1, 1, 0], [−l2, 0, 1], [−l3, 0, 0]]``,
  ``y_m = y`` (ADRC) or ``ŷ`` (PESO), ``u_E = u_A`` (paper) or the applied ``u``;
* control law ``u_A = u0 − g0 b0DC z3`` (paper) or ``(u0 − z3)/b0`` (textbook);
* tracking differentiator ``v1 = r/(h0 s + 1)²``, ``v2 = s v1``, on the reference path only;
* ESPO (PESO): ``ξ̇ = A_a ξ + B_a u_X + l_p (y − c·ξ(t − τd))``, ``δ̂ = g·ξ``, the model-based
  augmented observer of :mod:`tdeadrc.blocks.espo` (or its model-free form), fed ``u_X = u_P``
  (``= u_A − δ̂``) or the applied control;
* TDE (paper law) ``u = u_P + e^{−Ls} u_A − η e^{−Ls} ÿ``, ``ÿ = s² y`` (measured) or the ESO's
  ``z3 + b0 u_A(t − τd)``;
* plant ``C (sI − A)^{-1} B e^{−(τ_in + τ_out) s}`` (its initial realisation), actuator
  gain 1 (``actuator_gain`` scales it; hysteresis, saturation and the Eq. 26 disturbance
  are not part of the linear model and are listed in :attr:`LinearLoop.notes`).

Two time bases are offered (``mode``):

``"continuous"`` (default, SPEC §14)
    the blocks as the differential equations above, ``s = jω``: the analysis of the design.
    The simulator integrates the ESO and the TD by explicit Euler and the plant by ZOH at
    ``dt``; the difference is a phase lag of roughly ``ω dt`` (about 0.1° at 2 rad/s for
    ``dt = 1 ms``), negligible below ~100 rad/s.
``"discrete"``
    the exact difference equations of :mod:`tdeadrc.sim.loop` at ``z = e^{jω dt}``: Euler ESO
    and TD (``s → (z − 1)/dt``), the ZOH plant and predictor matrices that
    :func:`tdeadrc.sim.build.plant_schedule` and :func:`tdeadrc.sim.build.predictor` produce, the
    backward second difference ``(1 − z^{-1})²/dt²`` for ``ÿ``, and every delay as a whole
    number of samples ``z^{-n}`` (rounded as ``simulation.delay_rounding`` says).  Valid up
    to the Nyquist frequency ``π/dt``; it is the linearisation of what the simulator
    actually computes.

The controller is solved, at each frequency, as one small linear system in its internal
signals ``w = (z1, z2, z3, ξ…, u_A, u)`` driven by ``y`` and ``r``:
``M(ω) w = b_y y + b_r r``.  That gives ``u = C_r r − C_y y``; with the plant ``P``:
``L = g C_y P`` (identical whether the loop is broken at the plant input or output, the loop
being SISO), ``T_ry = g P C_r / (1 + L)``, input disturbance to output ``P/(1 + L)``.
The open-loop unstable poles that the Nyquist criterion needs are the right-half-plane
zeros of ``det M`` (the controller's own internal loop through ``e^{−τd s}`` is a
quasi-polynomial) plus the plant's unstable eigenvalues; the former are counted by the
argument principle on ``det M(jω)/(jω + 1)^{n}``, which tends to 1 along the contour.
"""

from __future__ import annotations

import math

import numpy as np

from ..scenario.config import Controller, Scenario
from .linmodel import (
    _SINGULAR,
    BREAKS,
    MODES,
    LinearizationError,
    LinearModel,
    hysteresis_small_signal_gain,
)
from .margins import (MarginError, Margins, allmargin, boundary_classes, refine_grid,
                      winding_turns)


class LinearLoop(LinearModel):
    """The closed loop of one (scenario, controller) pair in its linear zones, and its analysis.

    Same parameters as :class:`~tdeadrc.analysis.linmodel.LinearModel`: ``scenario``,
    ``controller``, ``mode`` (``"continuous"`` or ``"discrete"``), ``actuator_gain``.
    """

    def loop(self, omega: np.ndarray, at: str = "input") -> np.ndarray:
        """Loop transfer ``L(jω)`` broken at the plant input or output (negative feedback).

        ``at = "input"``: signal injected at the plant input, returned with the sign flipped
        at the controller output, ``L = g C_y P``; ``"output"``: injected at the measured
        output, returned at the plant output, ``L = P g C_y``.  Equal for this SISO loop.
        """
        if at not in BREAKS:
            raise LinearizationError(f"break point at = {at!r}: must be one of {BREAKS}")
        w = np.atleast_1d(np.asarray(omega, float))
        Cy = self._feedback_response(w)
        P = self.plant_response(w)
        if at == "input":
            return self.actuator_gain * Cy * P
        return P * (self.actuator_gain * Cy)

    def _closed_system(self, omega: np.ndarray, system: tuple | None = None) -> np.ndarray:
        """The whole loop as one linear system in ``(w, x, y)`` (controller, plant, output).

        Rows: ``M w − b_y y = b_r r``; ``(sI − A) x − g B u = B d``; ``y − e^{−jωτ} C x = n``
        (discrete: ``zI − A_d``, ``B_d``, ``z^{-n}``).  Solving it directly keeps the
        closed-loop responses finite where the controller alone has a pole (``s = 0``).
        ``system`` is :meth:`_system` at ``omega`` when the caller has it already.
        """
        w = np.atleast_1d(np.asarray(omega, float))
        M, by, _ = self._system(w) if system is None else system
        if self.mode == "continuous":
            A, B, C, p = self._plant.A, self._plant.B, self._plant.C, 1j * w
        else:
            A, B, C, p = self._Ad, self._Bd, self._Cd, np.exp(1j * w * self.dt)
        nw, n = M.shape[1], A.shape[0]
        # frequency-last, as the controller's system (linmodel._frequency_last)
        Mc = np.zeros((nw + n + 1, nw + n + 1, w.size), complex).transpose(2, 0, 1)
        Mc[:, :nw, :nw] = M
        Mc[:, :nw, -1] = -by
        Mc[:, nw:nw + n, nw:nw + n] = p[:, None, None] * np.eye(n) - A
        Mc[:, nw:nw + n, nw - 1] = -self.actuator_gain * B
        Mc[:, -1, -1] = 1.0
        Mc[:, -1, nw:nw + n] = -self._delay(w, self._tau_plant)[:, None] * C
        return Mc

    def _closed_solve(self, omega: np.ndarray, source: str) -> np.ndarray:
        w = np.atleast_1d(np.asarray(omega, float))
        system = self._system(w)       # built once: the matrix and the reference column
        Mc = self._closed_system(w, system)
        rhs = np.zeros(Mc.shape[:2], complex)
        nw = Mc.shape[1] - self.plant_order - 1
        if source == "r":
            rhs[:, :nw] = system[2]
        elif source == "d":
            B = self._plant.B if self.mode == "continuous" else self._Bd
            rhs[:, nw:-1] = B
        else:  # output disturbance
            rhs[:, -1] = 1.0
        return np.linalg.solve(Mc, rhs[..., None])[:, -1, 0]

    def closed_loop(self, omega: np.ndarray) -> np.ndarray:
        """Reference to output ``T_ry = g P C_r / (1 + L)`` (TD included)."""
        return self._closed_solve(omega, "r")

    def disturbance_response(self, omega: np.ndarray) -> np.ndarray:
        """Plant-input disturbance to output ``P / (1 + L)``."""
        return self._closed_solve(omega, "d")

    def sensitivity(self, omega: np.ndarray) -> np.ndarray:
        """Output disturbance to output ``S = 1 / (1 + L)``."""
        return self._closed_solve(omega, "n")

    def closed_loop_unstable_poles(self) -> int:
        """Closed-loop characteristic roots in the right half plane (outside the unit circle).

        Counted by the argument principle on the determinant of the whole loop
        (:meth:`_closed_system`), normalised by ``(jω + 1)^{n}`` (``z^{n}``): an
        independent check of the Nyquist verdict ``Z = P + N``.
        """
        n_dyn = self.n_controller_states + self.plant_order
        nq, m = self._state_orders()

        def f(w):
            d = np.linalg.det(self._closed_system(w))
            if self.mode == "continuous":
                return d / (1j * w + 1.0) ** n_dyn
            z = np.exp(1j * w * self.dt)
            return d / ((z / self.dt) ** nq * z ** (m + self.plant_order))

        hi = self._omega_max() * (1.0 if self.mode == "discrete" else 1e3)
        grid = np.concatenate([[0.0], np.geomspace(1e-7, hi, int(60 * math.log10(hi / 1e-7)))])
        if self.mode == "discrete":
            grid[-1] = math.pi / self.dt
        _, fv = refine_grid(f, grid, 0.15)
        n = -2.0 * winding_turns(fv)
        if abs(n - round(n)) > 0.2:
            raise LinearizationError(f"controller {self.controller.name!r}: the closed-loop "
                                     f"winding is {n:.3f} turns, not an integer")
        return int(round(n))

    # ---- pole counts --------------------------------------------------------------------
    def _boundary_point(self) -> float:
        return 0.0

    def open_loop_poles(self, dense: bool = False) -> tuple[int, int]:
        """``(P, k)``: unstable poles of ``L`` and poles at ``s = 0`` (``z = 1``).

        Plant: its eigenvalues (``A`` or ``A_d``), classified against the stability boundary
        by :func:`tdeadrc.analysis.margins.boundary_classes` (the tolerance the margins use).
        Controller: zeros of ``det M`` in the right half plane (outside the unit circle), by
        the argument principle along the same contour the Nyquist count uses; a zero of
        ``det M`` at ``s = 0`` (integral action, e.g. the textbook law) is detected from the
        singular values of ``M(0)``.  ``dense``: count the controller's zeros on the grid
        the margins use (60 points a decade, steps of 0.15 rad), as a check of the coarser
        default (:meth:`_controller_unstable`).
        """
        sampled = self.mode != "continuous"
        ev = np.linalg.eigvals(self._Ad if sampled else self._plant.A)
        unstable, at0, on = boundary_classes(ev, sampled)
        if on.any():
            where = "on the unit circle other than z = 1" if sampled else \
                "on the imaginary axis other than s = 0"
            raise LinearizationError(f"plant: poles {where} ({ev[on].tolist()}) are not "
                                     "supported by the Nyquist count")
        Pp = int(np.sum(unstable))
        kp_ = int(np.sum(at0))
        M0, _, _ = self._system(np.array([0.0]))
        sv = np.linalg.svd(M0[0], compute_uv=False)
        kc = int(np.sum(sv <= _SINGULAR * sv.max()))
        Pc = self._controller_unstable(kc, *((60, 0.15, 0.1) if dense else ()))
        return Pp + Pc, kp_ + kc

    def _controller_unstable(self, k0: int, points_per_decade: int = 20,
                             max_phase_step: float = 0.5, max_log_step: float = 0.3) -> int:
        """Zeros of ``det M`` in the unstable region, by the argument principle.

        Only the winding of ``det M`` is used, an integer: its principal phase steps add up
        to it while each true step stays below π, so the grid is refined to steps of
        ``max_phase_step`` (a sixth of that bound) and ``max_log_step`` in ``ln|det M|``,
        probes included (:func:`~tdeadrc.analysis.nyquist.refine_grid`), rather than to the
        finer steps the margins need.
        """
        hi = self._omega_max() if self.mode == "discrete" else 1e3 * self._omega_max()
        lo = 1e-7
        grid = np.geomspace(lo, hi, int(points_per_decade * math.log10(hi / lo)) + 1)
        if self.mode == "discrete":
            grid[-1] = math.pi / self.dt
        if k0 == 0:
            grid = np.concatenate([[0.0], grid])
        w, f = refine_grid(lambda x: self.controller_determinant(x), grid, max_phase_step,
                           max_log_step)
        turns = 2.0 * winding_turns(f) + 0.5 * k0
        n = -turns
        if abs(n - round(n)) > 0.05:
            raise LinearizationError(f"controller {self.controller.name!r}: the winding of "
                                     f"det M is {n:.3f} turns; cannot count its unstable poles")
        return int(round(n))

    def _omega_max(self) -> float:
        return math.pi / self.dt

    # ---- margins ------------------------------------------------------------------------
    def margins(self, at: str = "input", omega_min: float = 1e-6,
                omega_max: float | None = None, fast: bool = True) -> Margins:
        """All margins and the Nyquist verdict of :meth:`loop` (see :func:`allmargin`).

        The range ends at the simulator's Nyquist frequency ``π/dt`` by default: the sampled
        controller does not act above it, so crossings there are not reported (the Nyquist
        count still looks beyond it in continuous mode).  ``fast`` passes the plant delay
        to :func:`allmargin` (its ``delay``), which then leaves out the points that only
        follow that delay's phase turn where ``|L|`` is small, and counts the controller's
        unstable poles on a coarser grid (:meth:`_controller_unstable`); ``False`` refines
        everywhere as the margins' own grid is refined (the same numbers, to a few units in
        the last place, and the same counts): the reference the fast path is tested against.
        """
        P, k = self.open_loop_poles(dense=not fast)
        w_hi = self._omega_max() if omega_max is None else omega_max
        # the plant's delay is a factor of the loop: the grid need not follow its turn
        # where |L| is small (allmargin's delay; the numbers are those without it)
        m = allmargin(lambda w: self.loop(w, at), omega_min=omega_min, omega_max=w_hi,
                      dt=self.dt if self.mode == "discrete" else None,
                      open_loop_unstable_poles=P, poles_at_origin=k,
                      delay=self._tau_plant if fast else None)
        m.notes = list(self.notes) + m.notes
        return m

    def paper_style_margins(self, omega_min: float = 1e-6,
                            omega_max: float | None = None) -> Margins:
        """PAPER-STYLE, NOT A STABILITY MARGIN: margins of the closed loop ``T_ry``.

        Feeds the closed-loop reference-to-output response to the margin routine as if it
        were a loop transfer, which is (we believe) how the paper's Section 4.7 numbers
        arose.  ``T_ry`` is stable when the loop is, so ``P = 0`` is used for its count.
        """
        w_hi = self._omega_max() if omega_max is None else omega_max
        m = allmargin(self.closed_loop, omega_min=omega_min, omega_max=w_hi,
                      dt=self.dt if self.mode == "discrete" else None,
                      open_loop_unstable_poles=0, poles_at_origin=0)
        m.notes = ["paper-style: margins of the closed-loop r->y response, not of the loop"
                   ] + m.notes
        return m

    # ---- interoperability ---------------------------------------------------------------
    def default_grid(self, n: int = 2000, omega_min: float = 1e-3,
                     omega_max: float | None = None) -> np.ndarray:
        """Logarithmic grid up to ``π/dt`` [rad/s]."""
        return np.geomspace(omega_min, self._omega_max() if omega_max is None else omega_max,
                            n)

    def to_frd(self, omega: np.ndarray | None = None, what: str = "loop"):
        """The response as a ``control.FrequencyResponseData``.

        Parameters
        ----------
        omega : array_like, optional
            Frequencies [rad/s]; default :meth:`default_grid`.
        what : {"loop", "closed_loop", "disturbance", "sensitivity"}
        """
        import control

        fns = {"loop": self.loop, "closed_loop": self.closed_loop,
               "disturbance": self.disturbance_response, "sensitivity": self.sensitivity}
        if what not in fns:
            raise LinearizationError(f"what = {what!r}: must be one of {sorted(fns)}")
        w = self.default_grid() if omega is None else np.asarray(omega, float)
        return control.FrequencyResponseData(fns[what](w), w, smooth=False)

    def delays(self) -> dict[str, float]:
        """Every transport delay of the loop [s] (zero ones included)."""
        if self._pid is not None:
            return {"plant": self._tau_plant, "smith.delay": self._pid.theta}
        b = self._blocks
        return {"plant": self._tau_plant, "eso.design_delay": b.tau_d,
                "tde.L": b.tau_L if b.tde else 0.0}

    def to_tf(self):
        """The loop transfer as a rational ``control.TransferFunction`` (delay-free loops).

        Continuous mode only.  The controller's descriptor system is reduced to state
        space (its two algebraic signals eliminated) and put in series with the plant; the
        measured ``ÿ`` of the TDE is realised as ``s² P``, which is proper when the plant
        has relative degree 2 or more (``C B = 0``).

        Raises
        ------
        LinearizationError
            If any delay is non-zero, in discrete mode, or for an improper ``ÿ`` term.
        """
        import control

        if self.mode != "continuous":
            raise LinearizationError("to_tf: only in mode = 'continuous'")
        if self._pid is not None:
            raise LinearizationError(f"to_tf: not available for structure "
                                     f"{self.controller.structure!r}; use to_frd")
        nz = {k: v for k, v in self.delays().items() if v != 0.0}
        if nz:
            raise LinearizationError(f"to_tf: the loop has transport delays {nz} (s); use "
                                     "to_frd, or a Pade approximation of your own")
        A, B, C = self._plant.A, self._plant.B, self._plant.C
        b = self._blocks
        ydd = b.tde and b.eta != 0.0 and not b.ydd_eso
        if ydd and abs(C @ B) > 0.0:
            raise LinearizationError("to_tf: the TDE's measured y'' of a relative-degree-1 "
                                     "plant (C B != 0) makes the loop improper")
        Ac, Bc, Cc, Dc = self._controller_ss()
        # plant outputs (y, y''); y'' = C A² x + C A B u_p when C B = 0
        Cp = np.vstack([C, C @ A @ A])
        Dp = np.array([[0.0], [C @ A @ B]])
        plant = control.ss(A, B[:, None], Cp, Dp)
        ctrl = control.ss(Ac, Bc, -Cc, -Dc)  # input (y, y''), output -u
        return control.minreal(control.tf(ctrl * plant) * self.actuator_gain, verbose=False)

    def _controller_ss(self):
        """State space of the delay-free controller from ``(y, ÿ)`` to ``u``."""
        b = self._blocks
        s0 = np.array([0.0])
        # M(s) = s E − A_all (delays = 1): read A_all from M(0) and E from the structure
        M0, _, _ = self._system(s0)
        M0 = M0[0].real
        n = self.n_controller_states
        nw = M0.shape[0]
        A_all = -M0
        by0 = np.zeros(nw)
        ne = b.A_o.shape[0]
        by0[:ne] = 0.0 if b.peso else b.l
        if b.peso:
            by0[ne:n] = b.Gi
        byy = np.zeros(nw)
        if b.tde and not b.ydd_eso:
            byy[nw - 1] = -b.eta
        Bin = np.column_stack([by0, byy])
        A11, A12 = A_all[:n, :n], A_all[:n, n:]
        A21, A22 = A_all[n:, :n], A_all[n:, n:]
        # algebraic rows: 0 = A21 x + A22 a + B2 in  ->  a = −A22⁻¹ (A21 x + B2 in)
        iA22 = np.linalg.inv(A22)
        Ac = A11 - A12 @ iA22 @ A21
        Bc = Bin[:n] - A12 @ iA22 @ Bin[n:]
        Ca = -iA22 @ A21
        Da = -iA22 @ Bin[n:]
        return Ac, Bc, Ca[-1:, :], Da[-1:, :]


def linearize(scenario: Scenario, controller: str | Controller, mode: str = "continuous",
              actuator_gain: float = 1.0) -> LinearLoop:
    """Shorthand for :class:`LinearLoop` ``(scenario, controller, mode, actuator_gain)``."""
    return LinearLoop(scenario, controller, mode, actuator_gain)


__all__ = ["LinearLoop", "LinearizationError", "linearize", "hysteresis_small_signal_gain", "MODES", "BREAKS", "MarginError"]
