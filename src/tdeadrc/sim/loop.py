"""The closed loop: every block of ADRC-DI, PESO-ADRC and their TDE variants in one place.

:func:`run_loop` is the single compiled implementation that every path uses (one run,
batches, tuning, sweeps, the checks of the linear analysis).  Scalar settings arrive packed
in two vectors whose layouts are the ``F_*`` (float) and ``I_*`` (integer) indices below;
:mod:`tdeadrc.sim.build` builds them from a validated configuration.

One step ``k`` (``t = k dt``), in this order (SPEC §11):

1. plant output through its output delay (+ output disturbance); divergence check;
2. predictor output ``ŷ = c·ξ(t − τd)`` and ``δ̂ = g·ξ`` (PESO only);
3. tracking differentiator derivative;
4. NLSEF ``u0``, control law ``u_A``, predictor compensation ``u_P = u_A − δ̂``;
5. time-delay estimation ``ζ̂`` and the controller output ``u``; the actuator limits
   (magnitude, then rate) give ``u_sat``; with anti-windup on, every observer input
   (``u_A`` for the ESO and TDE, ``u_P`` for the ESPO, the applied history) loses the part
   of ``u`` the limiter removed, so the observers see what the actuator really got;
6. ESO Euler step (tracking ``y`` or ``ŷ``, fed ``b0 u_A(t − τd)``);
7. TD Euler step;  8. ESPO step;
9. actuator: Duhem hysteresis and input disturbances → plant input ``u_p``;
10. plant ZOH step through its input delay, on the realisation in force at step ``k``.

The loop allocates its state and ring buffers once, before the first step; the steps
themselves allocate nothing.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit
from ..blocks.delay import new_ring, ring_read, ring_write
from ..blocks.disturbance import state_disturbance
from ..blocks.eso import INPUT_UA, eso_step
from ..blocks.espo import INPUT_UP
from ..blocks.hysteresis import duhem_step
from ..blocks.linalg import affine_step, dot, dot_at
from ..blocks.nlsef import control_law, nlsef
from ..blocks.td import HAN, td_accel
from ..blocks.tde import CLASSICAL, PAPER, YDD_MEASURED, tde_estimate, ydd_backward
from ..plants.lti import plant_step

# ---- float parameter layout -------------------------------------------------------------
F_DT = 0        # step [s]
F_R0 = 1        # TD speed factor
F_H0 = 2        # TD filter factor [s]
F_C = 3         # NLSEF damping c
F_R = 4         # NLSEF gain r
F_H1 = 5        # NLSEF precision factor h1 [s]
F_KP = 6        # linear NLSEF kp
F_KD = 7        # linear NLSEF kd
F_B01 = 8       # ESO gains
F_B02 = 9
F_B03 = 10
F_A2 = 11       # fal exponents
F_A3 = 12
F_DELTA = 13    # fal linear zone
F_B0 = 14       # input gain estimate
F_G0 = 15       # control-law gains
F_B0DC = 16
F_ETA = 17      # TDE η
F_GAMMA = 18    # Duhem γ, α, β
F_ALPHA = 19
F_BETA = 20
F_UMIN = 21     # actuator saturation
F_UMAX = 22
F_DEXP = 23     # state disturbance a·exp(cos x_i)
F_DU = 24       # state disturbance b·u
F_BOUND = 25    # divergence bound on |y|
F_RATE = 26     # actuator rate limit [unit/s] (inf: none)
NF = 27

# ---- integer parameter layout -----------------------------------------------------------
I_N = 0         # number of steps
I_ND = 1        # ESO design delay [samples]
I_NL = 2        # TDE delay L [samples]
I_TD = 3        # td.HAN / td.NONE
I_NLSEF = 4     # nlsef.FHAN / nlsef.LINEAR
I_LAW = 5       # nlsef.LAW_PAPER / LAW_TEXTBOOK
I_ESO_IN = 6    # eso.INPUT_UA / INPUT_APPLIED
I_PESO = 7      # 1: predictor observer on
I_ESPO_IN = 8   # espo.INPUT_UP / INPUT_APPLIED
I_NP = 9        # predictor delay [samples]
I_TDE = 10      # tde.OFF / PAPER / CLASSICAL
I_YDD = 11      # tde.YDD_MEASURED / YDD_ESO
I_HYST = 12     # H_* placement
I_HMETH = 13    # hysteresis.EXACT / EULER
I_SAT = 14      # 1: saturate the controller output
I_DSTATE = 15   # 1: state-dependent input disturbance on
I_DIDX = 16     # its state index
I_AW = 17       # 1: observers and TDE see the limited signal (anti-windup)
NI = 18

H_OFF = 0
H_SERIES = 1
H_ADDITIVE = 2
H_STATE = 3

# ---- recorded channels ------------------------------------------------------------------
CHANNELS = ("y", "u", "u_A", "u_p", "z1", "z2", "z3", "y_hat", "delta_hat", "zeta_hat", "w",
            "u_sat", "r", "e")
(R_Y, R_U, R_UA, R_UP, R_Z1, R_Z2, R_Z3, R_YHAT, R_DHAT, R_ZETA, R_W, R_USAT, R_R,
 R_E) = range(14)
NREC = len(CHANNELS)


@jit
def run_loop(fp: np.ndarray, ip: np.ndarray,
             seg_start: np.ndarray, seg_Ad: np.ndarray, seg_Bd: np.ndarray,
             seg_Ed: np.ndarray, seg_C: np.ndarray, seg_nin: np.ndarray,
             seg_nout: np.ndarray,
             P_Phi: np.ndarray, P_Gu: np.ndarray, P_Gi: np.ndarray, P_c: np.ndarray,
             P_g: np.ndarray,
             ref: np.ndarray, d_in: np.ndarray, d_out: np.ndarray,
             y_out: np.ndarray, rec: np.ndarray) -> int:
    """Simulate the closed loop for ``ip[I_N]`` steps.

    Parameters
    ----------
    fp, ip : ndarray
        Packed float and integer settings (layouts ``F_*`` and ``I_*``).
    seg_start, seg_Ad, seg_Bd, seg_Ed, seg_C, seg_nin, seg_nout : ndarray
        Plant segments: first step, ZOH matrices, output row, input/output delay [samples].
    P_Phi, P_Gu, P_Gi, P_c, P_g : ndarray
        Predictor observer ``ξ⁺ = Φξ + Γu u + Γi (y − ŷ)``, ``ŷ = c·ξ(t − τd)``, ``δ̂ = g·ξ``.
    ref, d_in, d_out : ndarray, shape (N,)
        Reference, plant-input disturbance and output disturbance samples.
    y_out : ndarray, shape (N,)
        Receives the measured output.
    rec : ndarray, shape (N, NREC) or (0, NREC)
        Receives every channel of :data:`CHANNELS` when it has ``N`` rows.

    Returns
    -------
    int
        ``N`` when the run completed; otherwise the step at which the output left the
        bound ``fp[F_BOUND]`` or became non-finite (the run is unstable and every array is
        valid only before that step).
    """
    N = ip[I_N]
    dt = fp[F_DT]
    r0 = fp[F_R0]
    h0 = fp[F_H0]
    c = fp[F_C]
    r = fp[F_R]
    h1 = fp[F_H1]
    kp = fp[F_KP]
    kd = fp[F_KD]
    b01 = fp[F_B01]
    b02 = fp[F_B02]
    b03 = fp[F_B03]
    a2 = fp[F_A2]
    a3 = fp[F_A3]
    delta = fp[F_DELTA]
    b0 = fp[F_B0]
    g0 = fp[F_G0]
    b0dc = fp[F_B0DC]
    eta = fp[F_ETA]
    gamma = fp[F_GAMMA]
    alpha = fp[F_ALPHA]
    beta = fp[F_BETA]
    umin = fp[F_UMIN]
    umax = fp[F_UMAX]
    dexp = fp[F_DEXP]
    du = fp[F_DU]
    bound = fp[F_BOUND]
    rate_dt = fp[F_RATE] * dt
    dpow2 = delta ** (1.0 - a2)
    dpow3 = delta ** (1.0 - a3)

    nd = ip[I_ND]
    nL = ip[I_NL]
    td_kind = ip[I_TD]
    nlsef_kind = ip[I_NLSEF]
    law = ip[I_LAW]
    eso_in_kind = ip[I_ESO_IN]
    peso = ip[I_PESO] != 0
    espo_in_kind = ip[I_ESPO_IN]
    npd = ip[I_NP]
    tde_kind = ip[I_TDE]
    ydd_kind = ip[I_YDD]
    hyst = ip[I_HYST]
    hmeth = ip[I_HMETH]
    sat = ip[I_SAT] != 0
    dstate = ip[I_DSTATE] != 0
    didx = ip[I_DIDX]
    aw = ip[I_AW] != 0
    rate_on = rate_dt < math.inf
    record = rec.shape[0] >= N

    n = seg_Ad.shape[1]
    S = seg_start.shape[0]
    m = P_Phi.shape[0]
    x = np.zeros(n)
    xn = np.zeros(n)
    xi = np.zeros(m)
    xin = np.zeros(m)
    z1 = 0.0
    z2 = 0.0
    z3 = 0.0
    max_out = 0
    max_in = 0
    for s in range(S):
        max_out = max(max_out, seg_nout[s])
        max_in = max(max_in, seg_nin[s])
    y_und = new_ring(max_out)
    u_plant = new_ring(max_in)
    y_ring = new_ring(nL)
    ua_ring = new_ring(max(nd, nL))
    u_ring = new_ring(max(nd, nL))
    ydd_ring = new_ring(nL)
    yh_ring = new_ring(npd)

    v1 = 0.0
    v2 = 0.0
    w = 0.0
    v_prev = 0.0
    v_lim = 0.0      # limiter output of the previous step (the rate limit's memory)
    seg = 0
    for k in range(N):
        while seg + 1 < S and k >= seg_start[seg + 1]:
            seg += 1
        # 1. measured output
        ring_write(y_und, k, dot_at(seg_C, seg, x))
        y = ring_read(y_und, k, seg_nout[seg]) + d_out[k]
        if not (abs(y) <= bound):
            return k
        ring_write(y_ring, k, y)
        y_out[k] = y
        # 2. predictor outputs
        if peso:
            ring_write(yh_ring, k, dot(P_c, xi))
            y_hat = ring_read(yh_ring, k, npd)
            d_hat = dot(P_g, xi)
        else:
            y_hat = y
            d_hat = 0.0
        # 3. tracking differentiator
        if td_kind == HAN:
            fv = td_accel(td_kind, v1, v2, ref[k], r0, h0)
        else:
            v1 = ref[k]
            v2 = 0.0
            fv = 0.0
        # 4. NLSEF and control law
        z1k = z1
        z2k = z2
        z3k = z3
        u0 = nlsef(nlsef_kind, v1 - z1k, v2 - z2k, c, r, h1, kp, kd)
        u_a = control_law(law, u0, z3k, b0, g0, b0dc)
        ring_write(ua_ring, k, u_a)
        u_a_d = ring_read(ua_ring, k, nd)
        ring_write(ydd_ring, k, z3k + b0 * u_a_d)
        base = u_a - d_hat
        # 5. time-delay estimation
        zeta = 0.0
        if tde_kind != 0:
            if ydd_kind == YDD_MEASURED:
                ydd = ydd_backward(y_ring, k, nL, dt)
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
        va = u
        if sat:
            va = min(max(va, umin), umax)
            if rate_on:
                va = min(max(va, v_lim - rate_dt), v_lim + rate_dt)
            v_lim = va
            if aw:
                excess = u - va
                if excess != 0.0:
                    # the observers must not integrate what never reached the plant
                    ring_write(ua_ring, k, u_a - excess)
                    u_a_d = ring_read(ua_ring, k, nd)
                    ring_write(ydd_ring, k, z3k + b0 * u_a_d)
                    base -= excess
        u_obs = va if aw else u
        ring_write(u_ring, k, u_obs)
        # 6. ESO
        eso_in = u_a_d if eso_in_kind == INPUT_UA else ring_read(u_ring, k, nd)
        z1, z2, z3 = eso_step(z1, z2, z3, y_hat, eso_in, dt, b01, b02, b03, a2, a3, delta,
                              b0, dpow2, dpow3)
        # 7. TD
        if td_kind == HAN:
            v1, v2 = v1 + dt * v2, v2 + dt * fv
        # 8. ESPO
        if peso:
            espo_u = base if espo_in_kind == INPUT_UP else u_obs
            affine_step(P_Phi, xi, P_Gu, espo_u, P_Gi, y - y_hat, xin)
            for i in range(m):
                xi[i] = xin[i]
        # 9. actuator
        if hyst != H_OFF:
            w = duhem_step(hmeth, w, v_prev, va, gamma, alpha, beta)
            v_prev = va
        if hyst == H_SERIES:
            up = w
        elif hyst == H_ADDITIVE:
            up = va + w
        else:
            up = va
        up += d_in[k]
        if dstate:
            up += state_disturbance(x, didx, dexp, va, du)
        # 10. plant
        ring_write(u_plant, k, up)
        u_del = ring_read(u_plant, k, seg_nin[seg])
        w_state = w if hyst == H_STATE else 0.0
        plant_step(seg_Ad, seg_Bd, seg_Ed, seg, x, u_del, w_state, xn)
        for i in range(n):
            x[i] = xn[i]
        if record:
            rec[k, R_Y] = y
            rec[k, R_U] = u
            rec[k, R_UA] = u_a
            rec[k, R_UP] = up
            rec[k, R_Z1] = z1k
            rec[k, R_Z2] = z2k
            rec[k, R_Z3] = z3k
            rec[k, R_YHAT] = y_hat
            rec[k, R_DHAT] = d_hat
            rec[k, R_ZETA] = zeta
            rec[k, R_W] = w
            rec[k, R_USAT] = va
            rec[k, R_R] = ref[k]
            rec[k, R_E] = ref[k] - y
        if not math.isfinite(u):
            return k
    return N
