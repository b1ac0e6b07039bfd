"""Layouts of the packed settings and of the recorded channels of the closed loop.

Scalar settings reach the compiled code in two vectors, ``fp`` (floats, indices ``F_*``)
and ``ip`` (integers, indices ``I_*``); :mod:`tdeadrc.sim.build` fills them from a validated
configuration, and :mod:`tdeadrc.sim.controller` and :mod:`tdeadrc.sim.loop` read them.
``CHANNELS`` are the columns a recorded run keeps (``R_*`` their indices).
"""

from __future__ import annotations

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
F_PKP = 27      # PID proportional gain kp
F_PKI = 28      # PID integral gain ki [1/s]
F_PKD = 29      # PID derivative gain kd [s]
F_PTF = 30      # PID derivative filter time tf [s]
F_PB = 31       # PID setpoint weight b (proportional term)
F_PC = 32       # PID setpoint weight c (derivative term)
F_PAW = 33      # PID back-calculation gain dt/tt (0: none)
F_STF = 34      # Smith robustness filter time constant [s] (0: SP, no filter)
F_SLR = 35      # Smith robustness filter lead ratio lead/tf
F_TS = 36       # controller sample time Ts [s] (a whole number I_NS of steps dt)
F_EL1 = 37      # ZOH ESO current-estimator gains l1, l2, l3 (eso.discretization = "zoh")
F_EL2 = 38
F_EL3 = 39
F_Z01 = 40      # ESO initial state z1(0), z2(0), z3(0) (eso.z0)
F_Z02 = 41
F_Z03 = 42
F_B04 = 43      # third-order ESO: gain and fal exponent of z4
F_A4 = 44
F_KDD = 45      # third-order NLSEF gain on e3
F_NA1 = 46      # fal NLSEF exponents on e1, e2, e3 (1: linear)
F_NA2 = 47
F_NA3 = 48
F_NDELTA = 49   # fal NLSEF linear zone
NF = 50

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
I_PID = 18      # pid.ADRC (0) / PID / SMITH / FSP: which controller family runs
I_PAW = 19      # pid.BACK_CALCULATION / CLAMPING / NO_ANTI_WINDUP
I_SN = 20       # Smith internal model delay [samples]
I_ORDER = 21    # ADRC order n = 1, 2, 3 (ESO of n + 1 states; 0 reads as 2)
I_NS = 22       # controller sample time Ts in simulation steps (>= 1)
I_ESOD = 23     # eso.EULER / eso.ZOH: the ESO's discretisation
I_EINIT = 24    # 1: z1 starts from the first measurement (eso.init = "output")
I_REFD = 25     # 1: reference.derivatives = "profile": ref holds r, dr/dt, d2r/dt2 (3N)
NI = 26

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
