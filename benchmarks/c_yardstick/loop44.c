/*
 * C yardstick for tdeadrc's compiled closed loop (tdeadrc.loop.run_loop).
 *
 * A hand-written C99 transcription of the loop *as configured for Section 4.4 with
 * TDE-PESO-ADRC*: Han TD with fhan, fhan NLSEF, the paper's control law, the nonlinear ESO
 * (fal) fed u_A(t - tau_d), the model-based ESPO (predictor matrices), the paper's TDE law
 * with the measured y'' (backward difference), series Duhem hysteresis (exact or Euler, as
 * ip[I_HMETH] says), optional saturation, the Eq. 26 state disturbance and the time-only
 * input/output disturbance samples, and the plant ZOH over its segments (realisation
 * switch and output-delay change).
 *
 * Every floating-point operation is written in the order the numba kernel evaluates it
 * (Python evaluates a + b + c as (a + b) + c and a * b * c as (a * b) * c; numba keeps
 * that order because fastmath is off), so that, compiled without FMA contraction
 * (-ffp-contract=off, which is also GCC's default in an ISO -std=c99 mode), the output
 * is bit-identical to the kernel's.  Settings arrive in the same packed vectors fp/ip as
 * the kernel's (layouts F_* and I_* of tdeadrc/loop.py, mirrored below), built by
 * tdeadrc.build.compile_run, so no number is transcribed here.
 *
 * Other structural choices (a linear NLSEF, the textbook law, an ESO fed the applied
 * control, classical TDE, y'' from the ESO, other hysteresis placements, no TD) are not
 * transcribed: loop44_run returns LOOP44_UNSUPPORTED for them rather than computing
 * something else.  The per-step recording of every channel is not transcribed either
 * (it is the record=False path).
 *
 * Build (as a shared library for ctypes):
 *     cc -O2 -std=c99 -ffp-contract=off -shared -fPIC loop44.c indices.c -o libloop44.so -lm
 */

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "indices.h"

/* ---- float parameter layout (tdeadrc.loop.F_*) ------------------------------------- */
enum {
    F_DT = 0, F_R0, F_H0, F_C, F_R, F_H1, F_KP, F_KD, F_B01, F_B02, F_B03, F_A2, F_A3,
    F_DELTA, F_B0, F_G0, F_B0DC, F_ETA, F_GAMMA, F_ALPHA, F_BETA, F_UMIN, F_UMAX, F_DEXP,
    F_DU, F_BOUND, F_RATE,
    /* PID / Smith entries: read only by the PID family, which this yardstick does not run */
    F_PKP, F_PKI, F_PKD, F_PTF, F_PB, F_PC, F_PAW, F_STF, F_SLR,
    /* controller sample time, ZOH ESO gains, ESO initial state: only Ts = dt, the Euler
       ESO and a zero initial state are run here (checked below) */
    F_TS, F_EL1, F_EL2, F_EL3, F_Z01, F_Z02, F_Z03,
    /* orders 1 and 3 and the fal NLSEF: not run here (second-order ADRC only) */
    F_B04, F_A4, F_KDD, F_NA1, F_NA2, F_NA3, F_NDELTA, NF
};

/* ---- integer parameter layout (tdeadrc.loop.I_*) ----------------------------------- */
enum {
    I_N = 0, I_ND, I_NL, I_TD, I_NLSEF, I_LAW, I_ESO_IN, I_PESO, I_ESPO_IN, I_NP, I_TDE,
    I_YDD, I_HYST, I_HMETH, I_SAT, I_DSTATE, I_DIDX, I_AW,
    I_PID, I_PAW, I_SN, I_ORDER,     /* PID family and orders 1, 3: not run here */
    I_NS, I_ESOD, I_EINIT,           /* Ts = dt, Euler ESO, zero initial state only */
    I_REFD, NI                       /* profile derivatives of the reference: not run here */
};

/* codes of the one configuration transcribed here (tdeadrc.td, nlsef, eso, espo, tde,
 * loop.H_*, hysteresis) */
#define TD_HAN 0
#define NLSEF_FHAN 0
#define LAW_PAPER 0
#define ESO_INPUT_UA 0
#define ESPO_INPUT_UP 0
#define TDE_PAPER 1
#define YDD_MEASURED 0
#define H_SERIES 1
#define HYST_EXACT 0
#define HYST_EULER 1

/* return codes besides a step count */
#define LOOP44_UNSUPPORTED (-1)
#define LOOP44_NOMEM (-2)

/* number of control-effort indices (tdeadrc.loop.NEFF), see effort_out */
#define NEFF 7

/* Sizes of the two layouts, checked by the Python driver against tdeadrc.loop.NF, NI;
 * returns the number of effort indices, checked against tdeadrc.loop.NEFF. */
int64_t loop44_layout(int64_t *nf, int64_t *ni)
{
    *nf = NF;
    *ni = NI;
    return NEFF;
}

/* ---- Han's functions (tdeadrc/han.py) ---------------------------------------------- */

static inline double sign(double x)
{
    /* sign(0) = 0 and, as the kernel's comparisons give, sign(NaN) = 0 */
    if (x > 0.0)
        return 1.0;
    if (x < 0.0)
        return -1.0;
    return 0.0;
}

static inline double fhan(double x1, double x2, double r, double h)
{
    double d = r * h * h;
    double a0 = h * x2;
    double y = x1 + a0;
    double a1 = sqrt(d * (d + 8.0 * fabs(y)));
    double a2 = a0 + sign(y) * (a1 - d) * 0.5;
    double sy = (sign(y + d) - sign(y - d)) * 0.5;
    double a = (a0 + y - a2) * sy + a2;
    double sa = (sign(a + d) - sign(a - d)) * 0.5;
    return -r * (a / d - sign(a)) * sa - r * sign(a);
}

static inline double fal_scaled(double e, double a, double delta, double delta_pow)
{
    double ae = fabs(e);
    if (ae <= delta)
        return e / delta_pow;
    if (a == 1.0)
        return e;
    if (a == 0.5)
        return sqrt(ae) * sign(e);
    if (a == 0.25)
        return sqrt(sqrt(ae)) * sign(e);
    return pow(ae, a) * sign(e);
}

/* ---- Duhem hysteresis (tdeadrc/hysteresis.py) --------------------------------------- */

static inline double duhem_exact(double w, double v_old, double v_new, double gamma,
                                 double alpha, double beta)
{
    double dv = v_new - v_old;
    if (dv == 0.0)
        return w;
    double s = dv > 0.0 ? 1.0 : -1.0;
    double decay = exp(-gamma * fabs(dv));
    double q = (w - alpha * v_old) * decay + (beta - alpha) / (gamma * s) * (1.0 - decay);
    return alpha * v_new + q;
}

static inline double duhem_euler(double w, double v_old, double v_new, double gamma,
                                 double alpha, double beta)
{
    double dv = v_new - v_old;
    return w + gamma * fabs(dv) * (alpha * v_old - w) + beta * dv;
}

/* ---- ring buffers (tdeadrc/delay.py) ------------------------------------------------ */

typedef struct {
    double *buf;
    int64_t mask;
} ring;

/* smallest power of two >= max_lag + 3, at least 4 (delay.new_ring) */
static int64_t ring_size(int64_t max_lag)
{
    int64_t size = 4;
    while (size < max_lag + 3)
        size *= 2;
    return size;
}

static inline void ring_write(ring r, int64_t k, double value)
{
    r.buf[k & r.mask] = value;
}

static inline double ring_read(ring r, int64_t k, int64_t lag)
{
    int64_t j = k - lag;
    if (j < 0)
        return 0.0;
    return r.buf[j & r.mask];
}

/* ---- small linear algebra (tdeadrc/linalg.py), same summation order ----------------- */

static inline double dot(const double *c, const double *x, int64_t n)
{
    double acc = 0.0;
    for (int64_t i = 0; i < n; i++)
        acc += c[i] * x[i];
    return acc;
}

/* out = Phi x + G1 u1 + G2 u2, Phi row-major n x n */
static inline void affine_step(const double *Phi, const double *x, const double *G1,
                               double u1, const double *G2, double u2, double *out,
                               int64_t n)
{
    for (int64_t i = 0; i < n; i++) {
        double acc = 0.0;
        for (int64_t j = 0; j < n; j++)
            acc += Phi[i * n + j] * x[j];
        acc += G1[i] * u1;
        acc += G2[i] * u2;
        out[i] = acc;
    }
}

static inline int64_t max64(int64_t a, int64_t b)
{
    return a > b ? a : b;
}

/* The kernel's control-effort indices, accumulated at every step (sim/loop.py,
 * EFFORT_METRICS): over the limited command va (what the plant receives) the peak |va|, the
 * total variation, the sum of va^2 and the number of steps the limits acted, then the same
 * first three over the command u before the limits; effort_out scales the sums of squares
 * and the step count by dt. */
typedef struct {
    double peak, tv, u2, last;
    int64_t sat;
    double c_peak, c_tv, c_u2, c_last;
} effort;

static inline void effort_step(effort *e, int64_t k, double u, double va)
{
    if (fabs(va) > e->peak)
        e->peak = fabs(va);
    if (k > 0)
        e->tv += fabs(va - e->last);
    e->last = va;
    e->u2 += va * va;
    if (u != va)
        e->sat += 1;
    if (fabs(u) > e->c_peak)
        e->c_peak = fabs(u);
    if (k > 0)
        e->c_tv += fabs(u - e->c_last);
    e->c_last = u;
    e->c_u2 += u * u;
}

static inline void effort_out(const effort *e, double dt, double *eff)
{
    eff[0] = e->peak;
    eff[1] = e->tv;
    eff[2] = e->u2 * dt;
    eff[3] = (double)e->sat * dt;
    eff[4] = e->c_peak;
    eff[5] = e->c_tv;
    eff[6] = e->c_u2 * dt;
}

/*
 * One closed-loop run; the arguments are tdeadrc.build.CompiledRun.kernel_args() in
 * order (all C-contiguous), with the dimensions made explicit: S plant segments of order
 * n, a predictor of m states.  Writes y_out[0..N) and returns N, or the step at which
 * |y| left fp[F_BOUND] / u became non-finite (as the kernel does), or a negative
 * LOOP44_* code.  A completed run also writes the kernel's control-effort indices
 * (peak |u_sat|, total variation, integral of u_sat^2, time in saturation, then the
 * first three of the command u) to eff[0..NEFF),
 * which the kernel accumulates at every step.
 */
int64_t loop44_run(const double *fp, const int64_t *ip, int64_t S, int64_t n, int64_t m,
                   const int64_t *seg_start, const double *seg_Ad, const double *seg_Bd,
                   const double *seg_Ed, const double *seg_C, const int64_t *seg_nin,
                   const int64_t *seg_nout,
                   const double *P_Phi, const double *P_Gu, const double *P_Gi,
                   const double *P_c, const double *P_g,
                   const double *ref, const double *d_in, const double *d_out,
                   double *y_out, double *eff)
{
    if (ip[I_TD] != TD_HAN || ip[I_NLSEF] != NLSEF_FHAN || ip[I_LAW] != LAW_PAPER ||
        ip[I_ESO_IN] != ESO_INPUT_UA || ip[I_PESO] == 0 || ip[I_ESPO_IN] != ESPO_INPUT_UP ||
        ip[I_TDE] != TDE_PAPER || ip[I_YDD] != YDD_MEASURED || ip[I_HYST] != H_SERIES ||
        (ip[I_SAT] != 0 && (ip[I_AW] != 0 || isfinite(fp[F_RATE]))) ||
        (ip[I_HMETH] != HYST_EXACT && ip[I_HMETH] != HYST_EULER) || n < 1 || m < 1 ||
        S < 1 || (ip[I_DSTATE] != 0 && (ip[I_DIDX] < 0 || ip[I_DIDX] >= n)) ||
        ip[I_NS] != 1 || ip[I_ESOD] != 0 || ip[I_EINIT] != 0 || fp[F_TS] != fp[F_DT] ||
        fp[F_Z01] != 0.0 || fp[F_Z02] != 0.0 || fp[F_Z03] != 0.0 ||
        (ip[I_ORDER] != 0 && ip[I_ORDER] != 2))
        return LOOP44_UNSUPPORTED;

    const int64_t N = ip[I_N];
    const double dt = fp[F_DT];
    const double r0 = fp[F_R0], h0 = fp[F_H0];
    const double c = fp[F_C], r = fp[F_R], h1 = fp[F_H1];
    const double b01 = fp[F_B01], b02 = fp[F_B02], b03 = fp[F_B03];
    const double a2 = fp[F_A2], a3 = fp[F_A3], delta = fp[F_DELTA], b0 = fp[F_B0];
    const double g0 = fp[F_G0], b0dc = fp[F_B0DC], eta = fp[F_ETA];
    const double gamma = fp[F_GAMMA], alpha = fp[F_ALPHA], beta = fp[F_BETA];
    const double umin = fp[F_UMIN], umax = fp[F_UMAX];
    const double dexp = fp[F_DEXP], du = fp[F_DU], bound = fp[F_BOUND];
    const double dpow2 = pow(delta, 1.0 - a2);
    const double dpow3 = pow(delta, 1.0 - a3);
    const int64_t nd = ip[I_ND], nL = ip[I_NL], npd = ip[I_NP];
    const int exact = ip[I_HMETH] == HYST_EXACT;
    const int sat = ip[I_SAT] != 0;
    const int dstate = ip[I_DSTATE] != 0;
    const int64_t didx = ip[I_DIDX];

    int64_t max_out = 0, max_in = 0;
    for (int64_t s = 0; s < S; s++) {
        max_out = max64(max_out, seg_nout[s]);
        max_in = max64(max_in, seg_nin[s]);
    }
    /* one zeroed block for the states and the seven rings, as the kernel allocates its
     * own (zeroed) arrays once per run */
    const int64_t len[7] = {ring_size(max_out), ring_size(max_in), ring_size(nL),
                            ring_size(max64(nd, nL)), ring_size(max64(nd, nL)),
                            ring_size(nL), ring_size(npd)};
    int64_t total = 2 * n + 2 * m;
    for (int i = 0; i < 7; i++)
        total += len[i];
    double *mem = calloc((size_t)total, sizeof(double));
    if (mem == NULL)
        return LOOP44_NOMEM;
    double *x = mem, *xn = x + n, *xi = xn + n, *xin = xi + m;
    ring rings[7];
    double *p = xin + m;
    for (int i = 0; i < 7; i++) {
        rings[i].buf = p;
        rings[i].mask = len[i] - 1;
        p += len[i];
    }
    const ring y_und = rings[0], u_plant = rings[1], y_ring = rings[2], ua_ring = rings[3],
               u_ring = rings[4], ydd_ring = rings[5], yh_ring = rings[6];

    double z1 = 0.0, z2 = 0.0, z3 = 0.0;
    double v1 = 0.0, v2 = 0.0;
    double w = 0.0, v_prev = 0.0;
    effort ef = {0.0, 0.0, 0.0, 0.0, 0, 0.0, 0.0, 0.0, 0.0};
    int64_t seg = 0;
    int64_t result = N;
    for (int64_t k = 0; k < N; k++) {
        while (seg + 1 < S && k >= seg_start[seg + 1])
            seg++;
        const double *Ad = seg_Ad + seg * n * n, *Bd = seg_Bd + seg * n,
                     *Ed = seg_Ed + seg * n;
        /* 1. measured output */
        ring_write(y_und, k, dot(seg_C + seg * n, x, n));
        double y = ring_read(y_und, k, seg_nout[seg]) + d_out[k];
        if (!(fabs(y) <= bound)) {
            result = k;
            break;
        }
        ring_write(y_ring, k, y);
        y_out[k] = y;
        /* 2. predictor outputs */
        ring_write(yh_ring, k, dot(P_c, xi, m));
        double y_hat = ring_read(yh_ring, k, npd);
        double d_hat = dot(P_g, xi, m);
        /* 3. tracking differentiator */
        double fv = fhan(v1 - ref[k], v2, r0, h0);
        /* 4. NLSEF and control law */
        double z1k = z1, z2k = z2, z3k = z3;
        double u0 = -fhan(v1 - z1k, c * (v2 - z2k), r, h1);
        double u_a = u0 - g0 * b0dc * z3k;
        ring_write(ua_ring, k, u_a);
        double u_a_d = ring_read(ua_ring, k, nd);
        /* the kernel keeps the ESO's y'' estimate too, though this configuration
         * does not read it: store it so the two loops do the same work */
        ring_write(ydd_ring, k, z3k + b0 * u_a_d);
        double base = u_a - d_hat;
        /* 5. time-delay estimation (paper law, measured y'') */
        double y0 = ring_read(y_ring, k, nL);
        double y1 = ring_read(y_ring, k, nL + 1);
        double y2 = ring_read(y_ring, k, nL + 2);
        double ydd = (y0 - 2.0 * y1 + y2) / (dt * dt);
        double zeta = ring_read(ua_ring, k, nL) - eta * ydd;
        double u = base + zeta;
        ring_write(u_ring, k, u);
        /* 6. ESO, fed u_A(t - tau_d), tracking y_hat */
        {
            double e = z1 - y_hat;
            double d1 = z2 - b01 * e;
            double d2 = z3 - b02 * fal_scaled(e, a2, delta, dpow2) + b0 * u_a_d;
            double d3 = -b03 * fal_scaled(e, a3, delta, dpow3);
            z1 = z1 + dt * d1;
            z2 = z2 + dt * d2;
            z3 = z3 + dt * d3;
        }
        /* 7. TD */
        {
            double v1n = v1 + dt * v2;
            v2 = v2 + dt * fv;
            v1 = v1n;
        }
        /* 8. ESPO, fed u_P */
        affine_step(P_Phi, xi, P_Gu, base, P_Gi, y - y_hat, xin, m);
        for (int64_t i = 0; i < m; i++)
            xi[i] = xin[i];
        /* 9. actuator: saturation, series hysteresis, disturbances */
        double va = u;
        if (sat)
            va = fmin(fmax(va, umin), umax);
        effort_step(&ef, k, u, va);
        w = exact ? duhem_exact(w, v_prev, va, gamma, alpha, beta)
                  : duhem_euler(w, v_prev, va, gamma, alpha, beta);
        v_prev = va;
        double up = w;
        up += d_in[k];
        if (dstate)
            up += dexp * exp(cos(x[didx])) + du * va;
        /* 10. plant ZOH step (no state-entering hysteresis: w_state = 0) */
        ring_write(u_plant, k, up);
        double u_del = ring_read(u_plant, k, seg_nin[seg]);
        for (int64_t i = 0; i < n; i++) {
            double acc = 0.0;
            for (int64_t j = 0; j < n; j++)
                acc += Ad[i * n + j] * x[j];
            acc += Bd[i] * u_del;
            acc += Ed[i] * 0.0;
            xn[i] = acc;
        }
        for (int64_t i = 0; i < n; i++)
            x[i] = xn[i];
        if (!isfinite(u)) {
            result = k;
            break;
        }
    }
    free(mem);
    if (result == N)
        effort_out(&ef, dt, eff);
    return result;
}

/*
 * `count` runs that differ only in eta (fp[F_ETA] = etas[i]): the C side of the batch
 * comparison.  y_scratch (ip[I_N] samples) is reused run after run, as the numba batch
 * reuses one buffer per thread; done[i] receives the step count, y_last[i] the last
 * completed output sample and eff[NEFF i .. NEFF i + NEFF) the effort indices, for checking.
 * Called from several Python threads at once (ctypes releases the GIL), each with its
 * own scratch.
 *
 * With next == NULL the call runs sets 0 .. count - 1 (a caller hands each thread a
 * fixed share, as separate processes would split a batch).  Otherwise the threads share
 * the counter *next and each takes the next set as it finishes one, which is how the
 * numba batch schedules its sets: a thread slowed by other load then does fewer sets
 * instead of leaving the others idle at the end.
 *
 * With metrics != NULL each set also gets what the numba batch computes after its loop
 * (indices.c): its INDICES44_NBASE + nw indices in that row of metrics (NaN if the run stopped at
 * the divergence bound, as the package reports it) and its status in status[2 i ..],
 * from the package's settings vectors ms and ss and window rows windows (nw x 3).
 */
void loop44_many(int64_t count, const double *etas, int64_t *next,
                 const double *fp, const int64_t *ip, int64_t S, int64_t n, int64_t m,
                 const int64_t *seg_start, const double *seg_Ad, const double *seg_Bd,
                 const double *seg_Ed, const double *seg_C, const int64_t *seg_nin,
                 const int64_t *seg_nout,
                 const double *P_Phi, const double *P_Gu, const double *P_Gi,
                 const double *P_c, const double *P_g,
                 const double *ref, const double *d_in, const double *d_out,
                 double *y_scratch, int64_t *done, double *y_last, double *eff,
                 const double *ms, const double *windows, int64_t nw, const double *ss,
                 double *metrics, int64_t *status)
{
    double fpi[NF];
    memcpy(fpi, fp, sizeof fpi);
    for (int64_t k = 0; ; k++) {
        int64_t i = next ? __atomic_fetch_add(next, 1, __ATOMIC_RELAXED) : k;
        if (i >= count)
            break;
        fpi[F_ETA] = etas[i];
        int64_t d = loop44_run(fpi, ip, S, n, m, seg_start, seg_Ad, seg_Bd, seg_Ed, seg_C,
                               seg_nin, seg_nout, P_Phi, P_Gu, P_Gi, P_c, P_g, ref, d_in,
                               d_out, y_scratch, eff + NEFF * i);
        done[i] = d;
        y_last[i] = d > 0 ? y_scratch[d - 1] : NAN;
        if (metrics) {
            double *row = metrics + (INDICES44_NBASE + nw) * i;
            if (d == ip[I_N]) {
                indices44_metrics(y_scratch, d, ref, fpi[F_DT], ms, windows, nw, row);
            } else {
                for (int64_t j = 0; j < INDICES44_NBASE + nw; j++)
                    row[j] = NAN;
            }
            indices44_status(y_scratch, d, ip[I_N], fpi[F_DT], ss, status + 2 * i);
        }
    }
}
