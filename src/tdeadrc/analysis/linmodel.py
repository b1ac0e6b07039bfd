"""The blocks of a configured ADRC loop as linear frequency responses (SPEC §14).

:class:`LinearModel` holds the numbers of the linear controller (ESO, NLSEF, control law,
TD, predictor observer, TDE) and of the plant, in continuous or exact discrete time, and
evaluates the controller's internal linear system and the plant at given frequencies.
:class:`tdeadrc.analysis.freqresp.LinearLoop` closes the loop from these and analyses it;
see its module for the linear model and the two time bases.  The discrete model runs at
the controller's sample time ``Ts`` (the plant sampled under its hold, a delay that is not a
whole number of ``Ts`` by the modified z-transform) with the ESO as configured (explicit
Euler, or the exact ZOH current estimator).

The module is long because the rows of every block, for the ADRC and the PID families and
in both time bases, are transcribed here side by side, next to the sampled plant.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

from ..blocks.delay import delay_samples
from ..blocks.eso import zoh_gains, zoh_matrices
from ..blocks.espo import continuous as espo_continuous
from ..blocks.linalg import zoh
from ..scenario.config import Controller, Scenario
from ..sim.build import (_smith_filter, base_plant, plant_schedule, predictor,
                         sample_time, smith_model, step_name)

MODES = ("continuous", "discrete")
#: ``mode = "auto"`` picks one of :data:`MODES` (:func:`default_mode`)
AUTO = "auto"
BREAKS = ("input", "output")

#: below this singular-value ratio the controller matrix counts as singular at s = 0
_SINGULAR = 1e-11
#: numbers per matrix-vector product small enough for OpenBLAS to keep on one thread
_BLAS_BLOCK = 4096


class LinearizationError(InputError):
    """The configured loop has no linear model here (the message names the field)."""


def default_mode(scenario: Scenario, controller: Controller) -> str:
    """The time base that matches what the simulator computes for ``controller``.

    ``"discrete"`` when the controller samples slower than the simulation
    (``sample_time > dt``) or runs the exact ZOH ESO, whose effects the continuous design
    model does not show; otherwise ``"continuous"`` (the design, SPEC §14, from which the
    Euler loop at ``dt`` differs by a phase lag of about ``ω dt``).
    """
    _, ns = sample_time(scenario, controller)
    zoh_eso = not controller.is_pid and controller.eso.discretization == "zoh"
    return "discrete" if ns > 1 or zoh_eso else "continuous"


@dataclass
class _Blocks:
    """Numbers of the linear controller in one time base."""

    A_o: np.ndarray           # (n+1, n+1) ESO state matrix with linear-zone gains
    l: np.ndarray             # (n+1,) ESO output-injection gains
    b0: float
    # ZOH ESO (discrete mode): x̂ = x̂⁻ + L (y − x̂⁻_1), x̂⁻⁺ = Φ x̂ + Γ b0 u, i.e.
    # (zI − F) x̂ = z L y + G b0 u with F = (I − L C) Φ, G = (I − L C) Γ (None: Euler)
    zoh_F: np.ndarray | None
    zoh_L: np.ndarray | None
    zoh_G: np.ndarray | None
    K: np.ndarray             # (n+1,) u_A = sc (kp v1 + kd v2) − K·z
    sc: float
    kp: float
    kd: float
    td: bool
    h0: float
    eso_applied: bool
    peso: bool
    Phi: np.ndarray           # ESPO: continuous A_a, or discrete Φ
    Gu: np.ndarray
    Gi: np.ndarray
    c: np.ndarray
    g: np.ndarray
    espo_applied: bool
    tde: bool
    eta: float
    ydd_eso: bool
    tau_d: float              # ESO input delay [s] (whole samples in discrete mode)
    tau_p: float              # predictor output delay [s]
    tau_L: float              # TDE delay [s]


@dataclass
class _PIDBlocks:
    """Numbers of a PID, SP-PID or FSP-PID controller in one time base."""

    kp: float
    ki: float
    kd: float
    tf: float
    b: float
    c: float
    smith: bool
    fsp: bool
    Am: np.ndarray            # model: continuous A, or discrete Φ
    Bm: np.ndarray
    Cm: np.ndarray
    theta: float              # model delay [s] (whole samples in discrete mode)
    ftf: float                # FSP filter T_f [s]
    lead_ratio: float         # FSP filter λ / T_f


class LinearModel:
    """Linear blocks of one (scenario, controller) loop in their linear zones.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario (the plant's initial realisation and base delays are used).
    controller : str or Controller
        A controller of ``scenario`` or a controller object.
    mode : {"continuous", "discrete", "auto"}
        Time base of the model (see the module docstring); ``"auto"`` is
        :func:`default_mode`.  The discrete model runs at the controller's sample time
        ``Ts`` (:attr:`dt`), with the ESO discretised as configured.
    actuator_gain : float
        Static gain between controller output and plant input (1: no actuator model).

    Raises
    ------
    LinearizationError
        For a block without a linear model (classical TDE), a bad mode or gain.
    """

    def __init__(self, scenario: Scenario, controller: str | Controller,
                 mode: str = "continuous", actuator_gain: float = 1.0):
        if mode not in MODES + (AUTO,):
            raise LinearizationError(f"mode = {mode!r}: must be one of {MODES + (AUTO,)}")
        if not (math.isfinite(actuator_gain) and actuator_gain != 0.0):
            raise LinearizationError(f"actuator_gain = {actuator_gain!r}: must be a finite, "
                                     "non-zero number")
        self.scenario = scenario
        self.controller = (controller if isinstance(controller, Controller)
                           else scenario.controller(controller))
        if mode == AUTO:
            mode = default_mode(scenario, self.controller)
        self.mode = mode
        self.actuator_gain = float(actuator_gain)
        # the sampled loop's period: the controller's sample time Ts (a multiple of the
        # simulation step, over which the plant is held)
        self.dt, self._ns = sample_time(scenario, self.controller)
        self.notes: list[str] = []
        ctrl = self.controller
        if ctrl.uses_tde and ctrl.tde.kind == "classical":
            raise LinearizationError(
                f"controller {ctrl.name!r}: tde.kind = 'classical' has no linear model here "
                "(its recursion u(t) = u(t - L) + ... puts poles on the imaginary axis); use "
                "tde.kind = 'paper'")
        self._plant = _linear_plant(scenario)
        self._rounding = scenario.simulation.delay_rounding
        self._pid = self._build_pid() if ctrl.is_pid else None
        self._blocks = None if ctrl.is_pid else self._build_blocks()
        self._plant_discrete()
        self._collect_notes()

    # ---- construction -------------------------------------------------------------------
    def _samples(self, tau: float, name: str) -> int:
        return delay_samples(tau, self.dt, name, self._rounding, step_name(self._ns))

    def _build_blocks(self) -> _Blocks:
        ctrl, scn = self.controller, self.scenario
        # ESO of n + 1 states: −l in the first column, ones on the superdiagonal
        n = ctrl.eso.order
        l = np.array(ctrl.eso.linear_zone_gains())
        A_o = np.diag(np.ones(n), 1)
        A_o[:, 0] = -l
        b0 = ctrl.eso.b0
        kp, kd, kdd = ctrl.nlsef.state_gains(n)
        if ctrl.law.kind == "paper":
            sc, kz = 1.0, ctrl.law.g0 * ctrl.law.b0dc
        else:
            sc, kz = 1.0 / b0, 1.0
        # u_A = sc (kp (v1 − z1) + kd (v2 − z2) + kdd (0 − z3)) − (sc kz) z_{n+1}
        K = sc * np.array([kp, kd, kdd][:n] + [kz])
        K[n] = sc * kz
        tau_d = ctrl.eso.design_delay
        tau_L = ctrl.tde.L if ctrl.uses_tde else 0.0
        discrete = self.mode == "discrete"
        if discrete:
            tau_d = self._samples(tau_d, "eso.design_delay") * self.dt
            if ctrl.uses_tde:
                tau_L = self._samples(tau_L, "tde.L") * self.dt
        zF = zL = zG = None
        if discrete and ctrl.eso.discretization == "zoh":
            ne = A_o.shape[0]
            Phi_e, Gam_e = zoh_matrices(ne, self.dt)
            zL = np.array(zoh_gains(ne, ctrl.eso.omega_o, self.dt))
            ILC = np.eye(ne) - np.outer(zL, np.eye(ne)[0])
            zF, zG = ILC @ Phi_e, ILC @ Gam_e
        peso = ctrl.uses_predictor
        if peso:
            if discrete:
                pm = predictor(scn, ctrl, plant_schedule(scn))
                Phi, Gu, Gi, c, g = pm.Phi, pm.Gu, pm.Gi, pm.c, pm.g
            else:
                Phi, Gu, Gi, c, g = _continuous_predictor(scn, ctrl, self._plant)
        else:
            Phi = np.zeros((0, 0))
            Gu = Gi = c = g = np.zeros(0)
        return _Blocks(A_o=A_o, l=l, b0=b0, zoh_F=zF, zoh_L=zL, zoh_G=zG, K=K, sc=sc, kp=kp,
                       kd=kd,
                       td=ctrl.td.kind == "han", h0=ctrl.td.h0,
                       eso_applied=ctrl.eso.input == "applied", peso=peso,
                       Phi=np.asarray(Phi, float), Gu=np.asarray(Gu, float),
                       Gi=np.asarray(Gi, float), c=np.asarray(c, float),
                       g=np.asarray(g, float),
                       espo_applied=peso and ctrl.espo.input == "applied",
                       tde=ctrl.uses_tde, eta=ctrl.tde.eta if ctrl.uses_tde else 0.0,
                       ydd_eso=ctrl.uses_tde and ctrl.tde.ydd == "eso", tau_d=tau_d,
                       tau_p=tau_d, tau_L=tau_L)

    def _build_pid(self) -> _PIDBlocks:
        ctrl, scn = self.controller, self.scenario
        p = ctrl.pid
        n0 = np.zeros(0)
        Am, Bm, Cm, theta, ftf, lr = np.zeros((0, 0)), n0, n0, 0.0, 0.0, 0.0
        if ctrl.uses_smith:
            sm = smith_model(scn, ctrl)
            theta = sm.delay
            if self.mode == "discrete":
                theta = self._samples(theta, "smith.delay") * self.dt
                if sm.nominal and self._ns == 1:
                    seg = plant_schedule(scn).segments[0]
                    Am, Bm = seg.Ad, seg.Bd
                else:
                    Am, Bm = zoh(sm.A, sm.B, self.dt)
            else:
                Am, Bm = sm.A, sm.B
            Cm = sm.C
            ftf, lr = _smith_filter(ctrl, sm.delay)
        return _PIDBlocks(kp=p.kp, ki=p.ki, kd=p.kd, tf=p.tf, b=p.b, c=p.c,
                          smith=ctrl.uses_smith, fsp=ctrl.structure == "FSP-PID",
                          Am=np.asarray(Am, float), Bm=np.asarray(Bm, float),
                          Cm=np.asarray(Cm, float), theta=theta, ftf=ftf, lead_ratio=lr)

    def _plant_discrete(self) -> None:
        p = self._plant
        self._tau_plant = p.input_delay + p.output_delay
        if self.mode == "discrete":
            seg = plant_schedule(self.scenario).segments[0]
            self._Ad, self._Bd, self._Cd = seg.Ad, seg.Bd, seg.C
            if self.scenario.plant.kind == "nonlinear" or self._ns > 1:
                # the loop integrates f itself / the input is held over Ts, not dt
                self._Ad, self._Bd = zoh(p.A, p.B, self.dt)
                self._Cd = p.C
            n_tot = seg.n_in + seg.n_out         # [simulation steps]
            m, r = divmod(n_tot, self._ns)
            self._tau_plant = m * self.dt
            if r:
                self._fractional_delay(r * self.scenario.simulation.dt)

    def _fractional_delay(self, lam: float) -> None:
        """Sampled plant with a delay ``λ`` (``0 < λ < Ts``) on top of whole samples.

        The held input ``u_k`` reaches the plant ``λ`` late, so over a period it sees
        ``u_{k−1}`` for ``λ`` and ``u_k`` for ``Ts − λ``: ``x⁺ = Φ x + Γ1 u_{k−1} + Γ0 u_k``
        with ``Γ0 = ∫₀^{Ts−λ} e^{As} ds B`` and ``Γ1 = e^{A(Ts−λ)} ∫₀^λ e^{As} ds B``
        (the modified z-transform).  Realised with ``u_{k−1}`` as an extra state.
        """
        p, ts = self._plant, self.dt
        E0, G0 = zoh(p.A, p.B, ts - lam)
        _, Gl = zoh(p.A, p.B, lam)
        n = p.order
        Ad = np.zeros((n + 1, n + 1))
        Ad[:n, :n] = self._Ad
        Ad[:n, n] = E0 @ Gl
        Bd = np.zeros(n + 1)
        Bd[:n] = G0
        Bd[n] = 1.0
        self._Ad, self._Bd = Ad, Bd
        self._Cd = np.concatenate([np.asarray(p.C, float), [0.0]])

    @property
    def plant_order(self) -> int:
        """States of the plant model in this time base (the sampled plant with a
        fractional delay has one more, the previous input)."""
        return self._plant.order if self.mode == "continuous" else self._Ad.shape[0]

    def _collect_notes(self) -> None:
        scn, ctrl = self.scenario, self.controller
        if scn.hysteresis.enabled:
            self.notes.append(f"hysteresis ({scn.hysteresis.placement}) is not in the linear "
                              f"model (actuator gain {self.actuator_gain:g} used)")
        if scn.disturbance.eq26.enabled:
            self.notes.append("the Eq. 26 disturbance is not in the linear model")
        if ctrl.saturation.enabled:
            self.notes.append("actuator saturation is assumed inactive")
        if scn.plant.kind == "nonlinear":
            self.notes.append("the nonlinear plant is linearised at its operating point for "
                              f"r = {scn.reference.amplitude:g}")
        if scn.plant.switches or scn.plant.delay_schedule:
            self.notes.append("the plant's initial realisation and delays are used; later "
                              "switches and delay changes are not")
        if not ctrl.is_pid and (ctrl.nlsef.kind in ("fhan", "fal") or ctrl.td.kind == "han"
                                or ctrl.eso.kind == "nonlinear"):
            self.notes.append("fhan and fal are replaced by their linear zones")

    # ---- elementary responses -----------------------------------------------------------
    def _vars(self, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, p, s2)``: Euler integrator variable, shift/derivative variable, ``d²/dt²``."""
        w = np.asarray(omega, float)
        if self.mode == "continuous":
            s = 1j * w
            return s, s, s * s
        z = np.exp(1j * w * self.dt)
        q = (z - 1.0) / self.dt
        zi = 1.0 / z
        return q, z, ((1.0 - zi) / self.dt) ** 2

    def _derivative(self, omega: np.ndarray, n: int) -> np.ndarray:
        """``d^n/dt^n``: ``s^n``, or the ``n``-th backward difference ``((1 − z⁻¹)/dt)^n``."""
        w = np.asarray(omega, float)
        if self.mode == "continuous":
            return (1j * w) ** n
        return ((1.0 - np.exp(-1j * w * self.dt)) / self.dt) ** n

    @staticmethod
    def _delay(omega: np.ndarray, tau: float) -> np.ndarray:
        return np.exp(-1j * np.asarray(omega, float) * tau)

    def plant_response(self, omega: np.ndarray, with_delay: bool = True) -> np.ndarray:
        """Plant ``P(jω) = C (sI − A)^{-1} B e^{−jω(τ_in + τ_out)}`` (discrete: ZOH, ``z^{-n}``).

        Parameters
        ----------
        omega : array_like
            Frequencies [rad/s].
        with_delay : bool
            Include the transport delays.
        """
        w = np.atleast_1d(np.asarray(omega, float))
        if self.mode == "continuous":
            A, B, C, p = self._plant.A, self._plant.B, self._plant.C, 1j * w
        else:
            A, B, C, p = self._Ad, self._Bd, self._Cd, np.exp(1j * w * self.dt)
        n = A.shape[0]
        k = self._constants()
        Mp = p[:, None, None] * k["eye_n"] - A[None, :, :]
        x = np.linalg.solve(Mp, k["B"][:, None])    # B broadcast over the frequencies
        # C x row by row, in blocks of a few thousand numbers: OpenBLAS splits a longer
        # matrix-vector product over threads, whose hand-over cost ~300x the product on
        # a busy machine (3.5 ms instead of 0.01 ms for 4000 frequencies); each row is
        # the same dot product either way
        xs, Cc = x[..., 0], k["C"]
        step = max(1, _BLAS_BLOCK // n)
        if xs.shape[0] <= step:
            P = xs @ Cc
        else:
            P = np.concatenate([xs[i:i + step] @ Cc for i in range(0, xs.shape[0], step)])
        if with_delay:
            P = P * self._delay(w, self._tau_plant)
        return P

    def reference_filter(self, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TD in its linear zone: ``(v1/r, v2/r) = (1/(h0 s + 1)², s/(h0 s + 1)²)``."""
        w = np.atleast_1d(np.asarray(omega, float))
        b = self._blocks
        if not b.td:
            return np.ones(w.size, complex), np.zeros(w.size, complex)
        q, _, _ = self._vars(w)
        T = 1.0 / (b.h0 * q + 1.0) ** 2
        return T, q * T

    # ---- the controller as a linear system ----------------------------------------------
    @property
    def n_controller_states(self) -> int:
        """Dynamic states of the controller (ESO 3 + predictor; PID family: see
        :meth:`_pid_system`)."""
        return sum(self._state_orders())

    def _state_orders(self) -> tuple[int, int]:
        """``(n_q, n_p)``: controller states whose rows grow like the Euler integrator
        variable ``q`` (discrete ``(z − 1)/dt``) and like the shift ``z`` (continuous: both
        ``s``); they set the normalisation of ``det M``."""
        if self._pid is None:
            return self._blocks.A_o.shape[0], self._blocks.Phi.shape[0]
        return self._pid_layout()[1:]

    def _pid_layout(self) -> tuple[dict[str, int], int, int]:
        """Positions of the PID family's internal signals, and ``(n_q, n_p)``.

        States first: integral ``I`` (if ``ki ≠ 0``), derivative filter memory ``X`` (if
        ``kd ≠ 0`` and, in continuous mode, ``tf > 0``), the Smith model ``x_m``, the FSP
        filter ``x_f``; then the algebraic signals ``D`` (if ``kd ≠ 0``), ``y_p``, ``u``.
        """
        b = self._pid
        idx: dict[str, int] = {}
        n = 0
        nq = 0
        if b.ki != 0.0:
            idx["I"] = n
            n += 1
            nq = 1
        if b.kd != 0.0 and (self.mode == "discrete" or b.tf > 0.0):
            idx["X"] = n
            n += 1
        if b.smith:
            idx["xm"] = n
            n += b.Am.shape[0]
        if b.fsp:
            idx["xf"] = n
            n += 1
        n_states = n
        if b.kd != 0.0:
            idx["D"] = n
            n += 1
        idx["yp"] = n
        idx["u"] = n + 1
        return idx, nq, n_states - nq

    def _pid_system(self, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``M w = b_y y + b_r r`` of the PID family; the rows transcribe the discrete
        equations of :mod:`tdeadrc.blocks.pid` and :mod:`tdeadrc.blocks.smith` (discrete
        mode) or their continuous originals (``σ = s``)."""
        b = self._pid
        w = np.atleast_1d(np.asarray(omega, float))
        N = w.size
        idx, _, _ = self._pid_layout()
        nw = idx["u"] + 1
        q, z, _ = self._vars(w)
        disc = self.mode == "discrete"
        h = self.dt
        M, by, br = _frequency_last(N, nw)
        iy, iu = idx["yp"], idx["u"]
        if "I" in idx:  # q I = ki (r − y_p)
            i = idx["I"]
            M[:, i, i] = q
            M[:, i, iy] = b.ki
            br[:, i] = b.ki
        if "D" in idx:
            iD = idx["D"]
            M[:, iD, iD] = 1.0
            if "X" in idx:
                iX = idx["X"]
                if disc:  # z X = (tf X + h e_d)/(tf + h);  D = kd (e_d − X)/(tf + h)
                    g = 1.0 / (b.tf + h)
                    M[:, iX, iX] = z - b.tf * g
                    M[:, iX, iy] = h * g
                    br[:, iX] = h * g * b.c
                else:     # tf s X = e_d − X;  D = kd (e_d − X)/tf
                    g = 1.0 / b.tf
                    M[:, iX, iX] = q + g
                    M[:, iX, iy] = g
                    br[:, iX] = g * b.c
                M[:, iD, iX] = b.kd * g
                M[:, iD, iy] = b.kd * g
                br[:, iD] = b.kd * g * b.c
            else:         # continuous, tf = 0: D = kd s e_d
                M[:, iD, iy] = b.kd * q
                br[:, iD] = b.kd * q * b.c
        # y_p = y (PID) or the Smith prediction
        M[:, iy, iy] = 1.0
        if b.smith:
            m = b.Am.shape[0]
            xm = slice(idx["xm"], idx["xm"] + m)
            Dth = self._delay(w, b.theta)
            M[:, xm, xm] = z[:, None, None] * np.eye(m) - b.Am
            M[:, xm, iu] -= b.Bm
            Cd = Dth[:, None] * b.Cm[None, :]        # C_m x_m(t − θm)
            if not b.fsp:  # y_p = C x_m + y − C x_m(t − θm)
                M[:, iy, xm] = -b.Cm + Cd
                by[:, iy] = 1.0
            else:
                ix = idx["xf"]
                lr = b.lead_ratio
                if disc:  # z XF = (Tf XF + h ε) g;  y_p = C x_m + lr ε + (1 − lr)(Tf XF + h ε) g
                    g = 1.0 / (b.ftf + h)
                    M[:, ix, ix] = z - b.ftf * g
                    M[:, ix, xm] = h * g * Cd
                    by[:, ix] = h * g
                    a = lr + (1.0 - lr) * h * g
                    M[:, iy, ix] = -(1.0 - lr) * b.ftf * g
                else:     # Tf s x_f = ε − x_f;  y_p = C x_m + lr ε + (1 − lr) x_f
                    g = 1.0 / b.ftf
                    M[:, ix, ix] = q + g
                    M[:, ix, xm] = g * Cd
                    by[:, ix] = g
                    a = lr
                    M[:, iy, ix] = -(1.0 - lr)
                M[:, iy, xm] = -b.Cm + a * Cd
                by[:, iy] = a
        else:
            by[:, iy] = 1.0
        # u = kp (b r − y_p) + I + D
        M[:, iu, iu] = 1.0
        M[:, iu, iy] = b.kp
        br[:, iu] = b.kp * b.b
        if "I" in idx:
            M[:, iu, idx["I"]] = -1.0
        if "D" in idx:
            M[:, iu, idx["D"]] = -1.0
        return M, by, br

    def _system(self, omega: np.ndarray, reference: bool = True
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``M(ω)``, ``b_y(ω)``, ``b_r(ω)`` of ``M w = b_y y + b_r r`` (see module docstring).

        ``reference = False`` leaves ``b_r`` zero (ADRC family): the loop transfer and the
        determinant do not need the tracking differentiator, whose response is a good part
        of the cost of a call on a few frequencies (the margins' root searches make dozens
        of those).  ``M`` and ``b_y`` are the same either way.
        """
        if self._pid is not None:
            return self._pid_system(omega)
        b = self._blocks
        w = np.atleast_1d(np.asarray(omega, float))
        N = w.size
        m = b.Phi.shape[0]
        ne = b.A_o.shape[0]          # 3, or 2 for first-order ADRC
        k = self._constants()
        nw = ne + 2 + m
        iz, ix, ia, iu = slice(0, ne), slice(ne, ne + m), ne + m, ne + 1 + m
        q, p, s2 = self._vars(w)
        n = ne - 1
        if n != 2:      # the TDE's n-th derivative of y
            s2 = self._derivative(w, n)
        Dd = self._delay(w, b.tau_d)
        # the predictor's output delay is the ESO's input delay (the same numbers)
        Dp = Dd if b.tau_p == b.tau_d else self._delay(w, b.tau_p)
        DL = self._delay(w, b.tau_L)
        M, by, br = _frequency_last(N, nw)
        # ESO: (qI − A_o) z − l y_m − e2 b0 Dd u_E = 0 (Euler); the ZOH ESO, divided by
        # Ts so that its rows grow like q: ((zI − F) z − z L y_m − G b0 Dd u_E)/Ts = 0
        iuE = iu if b.eso_applied else ia
        if b.zoh_F is None:
            M[:, iz, iz] = q[:, None, None] * k["eye_e"] - b.A_o
            ly = k["l"][None, :]     # the same gains at every frequency
            M[:, ne - 2, iuE] -= b.b0 * Dd
        else:
            h = self.dt
            M[:, iz, iz] = (p[:, None, None] * k["eye_e"] - b.zoh_F) / h
            ly = p[:, None] * b.zoh_L[None, :] / h
            M[:, iz, iuE] -= (b.b0 / h) * Dd[:, None] * b.zoh_G[None, :]
        if b.peso:
            M[:, iz, ix] -= ly[:, :, None] * (Dp[:, None, None] * b.c[None, None, :])
        else:
            by[:, iz] += ly
        # ESPO: (pI − Φ + Gi c Dp) ξ − Gu u_X = Gi y,  u_X = u_A − g·ξ or u
        if b.peso:
            M[:, ix, ix] = (p[:, None, None] * k["eye_p"] - b.Phi
                            + Dp[:, None, None] * k["Gi_c"])
            if b.espo_applied:
                M[:, ix, iu] -= b.Gu
            else:
                M[:, ix, ia] -= b.Gu
                M[:, ix, ix] += k["Gu_g"]
            by[:, ix] += b.Gi
        # control law: u_A + K z = sc (kp v1 + kd v2)
        M[:, ia, ia] = 1.0
        M[:, ia, iz] = b.K
        if reference:
            T, Td = self.reference_filter(w)
            br[:, ia] = b.sc * (b.kp * T + b.kd * Td)
        # controller output: u = u_A − g·ξ [+ DL u_A − η DL ÿ]
        M[:, iu, iu] = 1.0
        M[:, iu, ia] -= 1.0
        if b.peso:
            M[:, iu, ix] += b.g
        if b.tde:
            M[:, iu, ia] -= DL
            if b.ydd_eso:
                M[:, iu, ne - 1] += b.eta * DL
                M[:, iu, ia] += b.eta * b.b0 * DL * Dd
            else:
                by[:, iu] -= b.eta * DL * s2
        return M, by, br

    def _constants(self) -> dict[str, np.ndarray]:
        """The frequency-independent arrays of :meth:`_system` and :meth:`plant_response`,
        made once per model (the values that each call used to rebuild, unchanged)."""
        k = self.__dict__.get("_const")
        if k is None:
            if self.mode == "continuous":
                A, B, C = self._plant.A, self._plant.B, self._plant.C
            else:
                A, B, C = self._Ad, self._Bd, self._Cd
            k = {"eye_n": np.eye(A.shape[0]), "B": B.astype(complex), "C": C.astype(complex)}
            b = self._blocks
            if b is not None:
                k.update(eye_e=np.eye(b.A_o.shape[0]), eye_p=np.eye(b.Phi.shape[0]),
                         l=b.l.astype(complex), Gi_c=np.outer(b.Gi, b.c),
                         Gu_g=np.outer(b.Gu, b.g))
            self._const = k
        return k

    def _solve(self, M: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """``M x = rhs`` at every frequency (``rhs`` of shape ``(N, n, k)``)."""
        try:
            return np.linalg.solve(M, rhs)
        except np.linalg.LinAlgError:
            raise LinearizationError(
                f"controller {self.controller.name!r}: its response is infinite at one of "
                "the frequencies asked for (a controller pole on the contour, e.g. the "
                "integrator of the predictor at s = 0)") from None

    def controller_response(self, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(C_r, C_y)`` with ``u = C_r r − C_y y`` at the frequencies ``omega`` [rad/s]."""
        M, by, br = self._system(omega)
        x = self._solve(M, np.stack([by, br], axis=-1))
        iu = M.shape[1] - 1
        return x[:, iu, 1], -x[:, iu, 0]

    def _feedback_response(self, omega: np.ndarray) -> np.ndarray:
        """``C_y`` alone, what the loop transfer needs.

        LAPACK's ``getrs`` substitutes each right-hand side on its own, so this is, bit for
        bit, the ``C_y`` of :meth:`controller_response`, without the work for ``C_r``.
        """
        M, by, _ = self._system(omega, reference=False)
        return -self._solve(M, by[..., None])[:, M.shape[1] - 1, 0]

    def controller_determinant(self, omega: np.ndarray) -> np.ndarray:
        """``det M(ω)`` normalised to tend to 1: ``/(jω + 1)^n`` or ``/(z/dt)^{n_q} z^{n_p}``."""
        M, _, _ = self._system(omega, reference=False)
        d = np.linalg.det(M)
        w = np.atleast_1d(np.asarray(omega, float))
        nq, m = self._state_orders()
        if self.mode == "continuous":
            return d / (1j * w + 1.0) ** (nq + m)
        z = np.exp(1j * w * self.dt)
        return d / ((z / self.dt) ** nq * z ** m)

    # ---- loop quantities ----------------------------------------------------------------
def _frequency_last(N: int, nw: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero ``M (N, nw, nw)``, ``b_y``, ``b_r (N, nw)``, stored frequency-last.

    The systems are filled one entry ``[:, i, j]`` at a time over all frequencies, which
    then is one contiguous row instead of a stride of ``nw²`` numbers (about 15x faster
    per entry for thousands of frequencies); the values, and what NumPy's solver makes of
    them (it copies each matrix anyway), are the same.
    """
    M = np.zeros((nw, nw, N), complex).transpose(2, 0, 1)
    by = np.zeros((nw, N), complex).T
    br = np.zeros((nw, N), complex).T
    return M, by, br


#: recent linearised plants: ``[(plant config, reference level, LTIPlant)]``, newest last
_PLANTS: list[tuple] = []
_PLANTS_LOCK = threading.Lock()


def _linear_plant(scn: Scenario):
    """:func:`tdeadrc.sim.build.base_plant`, remembered for a nonlinear plant.

    Linearising an expression plant generates and compiles its Jacobian functions (about
    4 ms); one analysis builds up to four models of the same plant (both time bases, the
    small-signal gain) and a tuner change leaves the plant as it is.  The linearisation
    depends on the plant's configuration and the reference level only (the operating
    point), which form the key; the plant returned is frozen.
    """
    if scn.plant.kind != "nonlinear":
        return base_plant(scn)
    level = scn.reference_level()
    with _PLANTS_LOCK:
        for cfg, lev, plant in _PLANTS:
            if lev == level and cfg == scn.plant:
                return plant
    plant = base_plant(scn)
    with _PLANTS_LOCK:
        _PLANTS.append((scn.plant.model_copy(deep=True), level, plant))
        del _PLANTS[:-4]
    return plant


def _continuous_predictor(scn: Scenario, ctrl: Controller, plant) -> tuple:
    """Continuous ESPO ``ξ̇ = Φ ξ + Gu u + Gi (y − c·ξ(t − τd))``, ``δ̂ = g·ξ``."""
    e = ctrl.espo
    model = e.model.lti(field="espo.model") if e.model is not None else plant
    return espo_continuous(e.kind, e.omega_e, ctrl.eso.b0, model)


def hysteresis_small_signal_gain(scenario: Scenario) -> float:
    """Small-signal slope of the actuator for the linear model (1 without hysteresis).

    For small oscillations about an operating point the Duhem model (Eq. 1) rises with slope
    ``β − γ q`` and falls with ``β + γ q`` (``q = w − α v``), and ``q`` relaxes towards 0
    over such cycles, so its describing function tends to the real gain ``β``: series
    placement ``β``, additive ``1 + β``.  The ``"state"`` placement has no such gain (1).
    """
    h = scenario.hysteresis
    if not h.enabled:
        return 1.0
    return {"series": h.beta, "additive": 1.0 + h.beta}.get(h.placement, 1.0)
