"""One sample of the ADRC controller: steps 2–8 of SPEC §11, as the closed loop runs them.

:func:`controller_step` is the controller's part of :func:`tdeadrc.sim.loop.run_loop`, and
the same compiled function is what :class:`tdeadrc.deploy.realtime.RealTimeController` calls
once per sample outside the simulator, so a deployed controller computes exactly what the
simulation did.  Per sample ``k`` (``t = k dt``), given the reference ``r`` and the
measured output ``y``.  The controller runs at its own sample time ``Ts``
(``controller.sample_time``, a multiple of the simulation step): ``k`` counts controller
samples, every discretisation below uses ``Ts``, and the loop holds the outputs between
samples.  Per sample:

2. predictor outputs ``ŷ = c·ξ(t − τd)`` and ``δ̂ = g·ξ`` (PESO only);
3. tracking differentiator derivative (or ``v1 = r``, ``v2 = 0`` without TD);
4. NLSEF ``u0``, control law ``u_A``, predictor compensation ``u_P = u_A − δ̂``;
5. time-delay estimation ``ζ̂`` and the command ``u``; the actuator limits (magnitude, then
   rate) give ``u_sat`` (or the caller gives the applied value); with anti-windup on,
   every observer input loses the excess ``u − u_sat``;
6. ESO Euler step (tracking ``y`` or ``ŷ``, fed ``b0 u_A(t − τd)``); or, for the ZOH ESO
   in current-estimator form, the correction with this sample's measurement before step 4
   (so the control law uses it) and the prediction here;
7. TD Euler step;  8. ESPO step.

State is split the way the compiled loop wants it: the scalars (ESO ``z1..z4``, TD
``v1, v2``, the rate limiter's memory) travel in and out as values, so that inside the
loop they stay in registers; the predictor state ``ξ`` and the ring buffers are arrays.
Settings are unpacked once into two tuples (:func:`controller_settings`).

The ADRC order ``n`` (``eso.order``, read once per run) picks the ESO of ``n + 1``
states (order 1: ``z1, z2``; order 2: ``z1..z3``; order 3: ``z1..z4``, ``z_{n+1}`` the
total disturbance), the feedback on ``e1..en`` (``e3 = −z3``: the TD gives no third
reference derivative, ``v3 = 0``) and the TDE's ``n``-th derivative of ``y``.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit
from ..blocks.delay import new_ring, ring_read, ring_write
from ..blocks.eso import (INPUT_UA, ZOH, eso1_step, eso3_step, eso_step, zoh1_predict,
                          zoh_correct, zoh_predict)
from ..blocks.espo import INPUT_UP
from ..blocks.limiter import limit
from ..blocks.linalg import affine_step, dot
from ..blocks.nlsef import FAL, LAW_PAPER, control_law, nlsef, nlsef_n
from ..blocks.td import HAN, td_accel
from ..blocks.tde import PAPER, YDD_MEASURED, tde_estimate, yn_backward
from ..blocks.pid import integrator_step, lag_step, pid_command
from ..blocks.smith import predicted_output
from .layout import (F_EL1, F_EL2, F_EL3, F_PAW, F_PB, F_PC, F_PKD, F_PKI, F_PKP, F_PTF,
                     F_SLR, F_STF, F_TS, I_EINIT, I_ESOD, I_ORDER, I_PAW, I_PID, I_REFD,
                     I_SN)
from .layout import F_A4, F_B04, F_KDD, F_NA1, F_NA2, F_NA3, F_NDELTA
from .layout import (F_A2, F_A3, F_B0, F_B01, F_B02, F_B03, F_B0DC, F_C, F_DELTA, F_ETA,
                     F_G0, F_H0, F_H1, F_KD, F_KP, F_R, F_R0, F_RATE, F_UMAX, F_UMIN, I_AW,
                     I_ESO_IN, I_ESPO_IN, I_LAW, I_ND, I_NL, I_NLSEF, I_NP, I_PESO, I_SAT,
                     I_TD, I_TDE, I_YDD)

#: order of the controller's scalar state (see :func:`controller_step`; ``z4``: order 3)
STATE_NAMES = ("z1", "z2", "z3", "v1", "v2", "u_sat_prev", "z4")


@jit
def controller_settings(fp: np.ndarray, ip: np.ndarray):
    """The controller's settings as two tuples ``(floats, flags)``, read once per run.

    The step of every discretisation is the controller's sample time ``fp[F_TS]``.
    """
    dt = fp[F_TS]
    delta = fp[F_DELTA]
    a2 = fp[F_A2]
    a3 = fp[F_A3]
    rate_dt = fp[F_RATE] * dt
    a4 = fp[F_A4]
    order = ip[I_ORDER]
    if order == 0:
        order = 2
    # feedback gains on e1..e3; the fal NLSEF's carry δ^(1−α) so its linear zone is kp e1 ...
    k1 = fp[F_KP]
    k2 = fp[F_KD]
    k3 = fp[F_KDD]
    na1 = fp[F_NA1]
    na2 = fp[F_NA2]
    na3 = fp[F_NA3]
    nde = fp[F_NDELTA]
    np1 = 1.0
    np2 = 1.0
    np3 = 1.0
    if ip[I_NLSEF] == FAL:
        np1 = nde ** (1.0 - na1)
        np2 = nde ** (1.0 - na2)
        np3 = nde ** (1.0 - na3)
    f = (dt, fp[F_R0], fp[F_H0], fp[F_C], fp[F_R], fp[F_H1], fp[F_KP], fp[F_KD], fp[F_B01],
         fp[F_B02], fp[F_B03], a2, a3, delta, fp[F_B0], fp[F_G0], fp[F_B0DC], fp[F_ETA],
         fp[F_UMIN], fp[F_UMAX], rate_dt, delta ** (1.0 - a2), delta ** (1.0 - a3),
         fp[F_EL1], fp[F_EL2], fp[F_EL3],
         fp[F_B04], a4, delta ** (1.0 - a4), k1 * np1, k2 * np2, k3 * np3, na1, na2, na3,
         nde, np1, np2, np3)
    i = (ip[I_ND], ip[I_NL], ip[I_TD], ip[I_NLSEF], ip[I_LAW], ip[I_ESO_IN], ip[I_PESO] != 0,
         ip[I_ESPO_IN], ip[I_NP], ip[I_TDE], ip[I_YDD], ip[I_SAT] != 0, ip[I_AW] != 0,
         rate_dt < math.inf, order, ip[I_ESOD] == ZOH, ip[I_EINIT] != 0, ip[I_REFD] != 0)
    return f, i


@jit
def controller_rings(ip: np.ndarray):
    """Zeroed ring buffers ``(y, u_A, u, ÿ, ŷ)`` sized for the controller's delays."""
    nd = ip[I_ND]
    nL = ip[I_NL]
    # the third backward difference reads one sample further back than the second
    ny = nL + 1 if ip[I_ORDER] == 3 else nL
    return (new_ring(ny), new_ring(max(nd, nL)), new_ring(max(nd, nL)), new_ring(nL),
            new_ring(max(ip[I_NP], ip[I_SN])))


@jit
def controller_step(f, i, P_Phi: np.ndarray, P_Gu: np.ndarray, P_Gi: np.ndarray,
                    P_c: np.ndarray, P_g: np.ndarray, xi: np.ndarray, xin: np.ndarray,
                    y_ring: np.ndarray, ua_ring: np.ndarray, u_ring: np.ndarray,
                    ydd_ring: np.ndarray, yh_ring: np.ndarray, k: int, ref: float,
                    ref_d1: float, ref_d2: float, y: float, z1: float, z2: float, z3: float,
                    v1: float, v2: float, v_lim: float, z4: float, external: bool,
                    u_applied: float):
    """One controller sample.

    Parameters
    ----------
    f, i : tuple
        Settings from :func:`controller_settings`.
    P_Phi, P_Gu, P_Gi, P_c, P_g : ndarray
        Predictor observer ``ξ⁺ = Φξ + Γu u + Γi (y − ŷ)``, ``ŷ = c·ξ(t − τd)``, ``δ̂ = g·ξ``.
    xi, xin : ndarray
        Predictor state (updated in place) and a scratch vector of the same size.
    y_ring, ua_ring, u_ring, ydd_ring, yh_ring : ndarray
        Ring buffers from :func:`controller_rings`; updated in place.  (Separate
        arguments, not a tuple: a tuple of arrays costs reference counting every step.)
    k : int
        Controller sample index (``t = k Ts``); the rings read zeros before ``k = 0``.
    ref, y : float
        Reference and measured output at this sample.
    ref_d1, ref_d2 : float
        The reference's ``dr/dt`` and ``d²r/dt²``, read only with
        ``reference.derivatives = "profile"`` (``ip[I_REFD]``): then ``v1 = r``,
        ``v2 = dr/dt`` replace the TD, and ``u0`` gets the feedforward of the reference's
        ``n``-th derivative: ``dr/dt`` at order 1 (``u0`` is a velocity), ``d²r/dt²`` at
        order 2, none at order 3 (whose error ``e3`` uses ``d²r/dt²`` as ``v3``); times
        ``g0 b0DC`` under the paper's law, whose ``u0`` is already divided by ``b0``, as
        its ``z_(n+1)`` term is.
    z1, z2, z3, v1, v2, v_lim, z4 : float
        Scalar state (:data:`STATE_NAMES`): ESO, TD, last limited output, the fourth ESO
        state (order 3; carried unchanged otherwise).
    external, u_applied : bool, float
        When ``external``, ``u_applied`` is what the actuator got (limited outside); the
        observers are then fed it and the settings' limits are not applied here.

    Returns
    -------
    tuple
        ``(u, u_sat, z1, z2, z3, v1, v2, v_lim, z4, u_A, ŷ, δ̂, ζ̂, z1_k, z2_k, z3_k)``: the
        command, what the actuator gets, the new scalar state, and the signals a recording
        keeps (``z*_k`` are the ESO estimates used at this sample; order 3's ``z4`` is not
        recorded).
    """
    (dt, r0, h0, c, r, h1, kp, kd, b01, b02, b03, a2, a3, delta, b0, g0, b0dc, eta, umin,
     umax, rate_dt, dpow2, dpow3, l1, l2, l3, b04, a4, dpow4, g1, g2, g3, na1, na2, na3,
     ndelta, np1, np2, np3) = f
    (nd, nL, td_kind, nlsef_kind, law, eso_in_kind, peso, espo_in_kind, npd, tde_kind,
     ydd_kind, sat, aw, rate_on, order, zoh, init_out, profile) = i
    if init_out and k == 0:  # eso.init = "output": z1 starts at the first measurement
        z1 = y
    ring_write(y_ring, k, y)
    # 2. predictor outputs
    if peso:
        ring_write(yh_ring, k, dot(P_c, xi))
        y_hat = ring_read(yh_ring, k, npd)
        d_hat = dot(P_g, xi)
    else:
        y_hat = y
        d_hat = 0.0
    # 3. tracking differentiator (or the profile's own derivatives)
    if profile:
        v1 = ref
        v2 = ref_d1
        fv = 0.0
    elif td_kind == HAN:
        fv = td_accel(td_kind, v1, v2, ref, r0, h0)
    else:
        v1 = ref
        v2 = 0.0
        fv = 0.0
    # 4. NLSEF and control law (the ZOH ESO first corrects with this sample's output)
    if zoh:
        z1, z2, z3 = zoh_correct(z1, z2, z3, y_hat, l1, l2, l3)
    z1k = z1
    z2k = z2
    z3k = z3
    z4k = z4
    if order == 2 and nlsef_kind != FAL:
        u0 = nlsef(nlsef_kind, v1 - z1k, v2 - z2k, c, r, h1, kp, kd)
    else:  # e3 = v3 − z3: v3 = d²r/dt² of the profile, or 0 (the TD gives v1, v2 only)
        e3 = (ref_d2 if profile else 0.0) - z3k
        u0 = nlsef_n(nlsef_kind, order, v1 - z1k, v2 - z2k, e3, g1, g2, g3, na1, na2, na3,
                     ndelta, np1, np2, np3)
    if profile and order != 3:  # feedforward of the n-th derivative, in the law's scale
        ff = ref_d1 if order == 1 else ref_d2
        u0 += ff if law != LAW_PAPER else g0 * b0dc * ff
    # z_{n+1}: the total disturbance
    z_ext = z3k if order == 2 else (z2k if order == 1 else z4k)
    u_a = control_law(law, u0, z_ext, b0, g0, b0dc)
    ring_write(ua_ring, k, u_a)
    u_a_d = ring_read(ua_ring, k, nd)
    ring_write(ydd_ring, k, z_ext + b0 * u_a_d)
    base = u_a - d_hat
    # 5. time-delay estimation
    zeta = 0.0
    if tde_kind != 0:
        if ydd_kind == YDD_MEASURED:
            ydd = yn_backward(y_ring, k, nL, dt, order)
        else:
            ydd = ring_read(ydd_ring, k, nL)
        if tde_kind == PAPER:
            zeta = tde_estimate(ring_read(ua_ring, k, nL), ydd, eta)
            u = base + zeta
        else:  # CLASSICAL
            zeta = tde_estimate(ring_read(u_ring, k, nL), ydd, eta)
            u = zeta + eta * u0
    else:
        u = base
    # 5b. actuator limits
    va, v_lim = limit(u, v_lim, external, u_applied, sat, umin, umax, rate_on, rate_dt)
    fed_limited = aw or external
    if fed_limited and (sat or external):
        excess = u - va
        if excess != 0.0:
            # the observers must not integrate what never reached the plant
            ring_write(ua_ring, k, u_a - excess)
            u_a_d = ring_read(ua_ring, k, nd)
            ring_write(ydd_ring, k, z_ext + b0 * u_a_d)
            base -= excess
    u_obs = va if fed_limited else u
    ring_write(u_ring, k, u_obs)
    # 6. ESO
    eso_in = u_a_d if eso_in_kind == INPUT_UA else ring_read(u_ring, k, nd)
    if zoh:                  # orders 1 and 2 (the configuration refuses order 3 with zoh)
        if order == 1:
            z1, z2 = zoh1_predict(z1, z2, eso_in, dt, b0)
        else:
            z1, z2, z3 = zoh_predict(z1, z2, z3, eso_in, dt, b0)
    elif order == 2:
        z1, z2, z3 = eso_step(z1, z2, z3, y_hat, eso_in, dt, b01, b02, b03, a2, a3, delta,
                              b0, dpow2, dpow3)
    elif order == 1:
        z1, z2 = eso1_step(z1, z2, y_hat, eso_in, dt, b01, b02, b0, a2, delta, dpow2)
    else:
        z1, z2, z3, z4 = eso3_step(z1, z2, z3, z4, y_hat, eso_in, dt, b01, b02, b03, b04, a2,
                                   a3, a4, delta, b0, dpow2, dpow3, dpow4)
    # 7. TD
    if td_kind == HAN and not profile:
        v1, v2 = v1 + dt * v2, v2 + dt * fv
    # 8. ESPO
    if peso:
        espo_u = base if espo_in_kind == INPUT_UP else u_obs
        affine_step(P_Phi, xi, P_Gu, espo_u, P_Gi, y - y_hat, xin)
        for j in range(xi.shape[0]):
            xi[j] = xin[j]
    return (u, va, z1, z2, z3, v1, v2, v_lim, z4, u_a, y_hat, d_hat, zeta, z1k, z2k, z3k)


#: ``ip[I_PID]``: which controller family runs (ADRC: :func:`controller_step`)
ADRC = 0
PID = 1
SMITH = 2
FSP = 3


@jit
def pid_settings(fp: np.ndarray, ip: np.ndarray):
    """Settings of :func:`pid_step` as two tuples ``(floats, flags)``, read once per run
    (the step is the controller's sample time ``fp[F_TS]``)."""
    dt = fp[F_TS]
    tf = fp[F_PTF]
    ftf = fp[F_STF]
    rate_dt = fp[F_RATE] * dt
    f = (dt, fp[F_PKP], fp[F_PKI], fp[F_PKD], tf, fp[F_PB], fp[F_PC], fp[F_PAW],
         1.0 / (tf + dt), ftf, fp[F_SLR], 1.0 / (ftf + dt), fp[F_UMIN], fp[F_UMAX], rate_dt)
    kind = ip[I_PID]
    i = (ip[I_PAW], kind >= SMITH, kind == FSP, ip[I_SN], ip[I_SAT] != 0, rate_dt < math.inf)
    return f, i


@jit
def pid_step(f, i, P_Phi: np.ndarray, P_Gu: np.ndarray, P_Gi: np.ndarray,
             P_c: np.ndarray, P_g: np.ndarray, xi: np.ndarray, xin: np.ndarray,
             y_ring: np.ndarray, ua_ring: np.ndarray, u_ring: np.ndarray,
             ydd_ring: np.ndarray, yh_ring: np.ndarray, k: int, ref: float, ref_d1: float,
             ref_d2: float, y: float,
             z1: float, z2: float, z3: float, v1: float, v2: float, v_lim: float,
             z4: float, external: bool, u_applied: float):
    """One sample of the PID, SP-PID or FSP-PID controller.

    Same call and return shape as :func:`controller_step` (so the loop and a real-time
    caller can pick either), with these meanings:

    * ``f, i``: settings from :func:`pid_settings`;
    * ``ref_d1, ref_d2``: not used (the PID family follows ``r`` alone; its derivative term
      differentiates ``c·r − y`` through its own filter);
    * ``P_Phi, P_Gu, P_c``: the Smith internal model ``x⁺ = Φ x + Γ v``, ``y_m = c·x``
      (:func:`tdeadrc.blocks.smith.model_matrices`); ``xi`` its state, ``yh_ring`` the
      delay line of ``y_m``; ``P_Gi, P_g`` and the other rings are not used;
    * scalar state ``z1`` = integral term ``I_k``, ``z2`` = derivative filter memory
      ``x_{k−1}``, ``z3`` = robustness filter state ``x_f`` (FSP); ``v1, v2`` unused;
      ``v_lim`` the rate limiter's memory; ``z4`` unused.

    Returns ``(u, u_sat, z1, z2, z3, v1, v2, v_lim, z4, u_A, ŷ, δ̂, ζ̂, z1_k, z2_k, z3_k)`` with
    ``u_A = u`` (the command), ``ŷ`` = the output the PID is fed (``y`` for PID, the
    prediction ``y_p`` for the Smith structures), ``δ̂`` = the derivative term ``D_k``,
    ``ζ̂`` = the prediction error ``y − y_m(t − θm)`` (0 for PID) and ``z*_k`` the state
    used at this sample.  The equations are in :mod:`tdeadrc.blocks.pid` and
    :mod:`tdeadrc.blocks.smith`; the actuator limits are those of :func:`controller_step`.
    """
    (dt, kp, ki, kd, tf, bw, cw, aw_gain, inv, ftf, lead_ratio, finv, umin, umax,
     rate_dt) = f
    (aw_kind, smith, fsp, nsm, sat, rate_on) = i
    z1k = z1
    z2k = z2
    z3k = z3
    # Smith predictor: the PID is fed the prediction instead of the measurement
    err = 0.0
    fb = y
    if smith:
        y_m = dot(P_c, xi)
        ring_write(yh_ring, k, y_m)
        err = y - ring_read(yh_ring, k, nsm)
        fb, z3 = predicted_output(y_m, err, z3, fsp, ftf, lead_ratio, dt, finv)
    u, ed, d_term = pid_command(kp, kd, bw, cw, inv, ref, fb, z1, z2)
    # actuator limits (as in controller_step)
    va, v_lim = limit(u, v_lim, external, u_applied, sat, umin, umax, rate_on, rate_dt)
    z1 = integrator_step(z1, ref - fb, u, va, dt, ki, aw_kind, aw_gain)
    z2 = lag_step(z2, ed, tf, dt, inv)
    if smith:
        # the model is fed what the actuator got, so limits cause no prediction error
        affine_step(P_Phi, xi, P_Gu, va, P_Gi, 0.0, xin)
        for j in range(xi.shape[0]):
            xi[j] = xin[j]
    return (u, va, z1, z2, z3, v1, v2, v_lim, z4, u, fb, d_term, err, z1k, z2k, z3k)
