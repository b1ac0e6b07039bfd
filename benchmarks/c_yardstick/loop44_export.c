/*
 * The Section 4.4 closed loop with the controller exported by `tdeadrc export`.
 *
 * The plant side (output delay over the segments, series Duhem hysteresis, Eq. 26 state
 * disturbance, time-only disturbances, ZOH plant over its segments) is the yardstick's
 * (loop44.c, included below, its helpers reused as they are); the controller sample is
 * one call of ctrl_step from the generated ctrl.c, compiled as its own translation unit,
 * as a user would link it.  The controller's numbers come from ctrl_default_params (the
 * exported scenario's), the plant's from the packed settings, so the run is the one the
 * simulation does, bit for bit.
 *
 * Built by benchmarks/bench_export_c.py:
 *     cc -O2 -std=c99 -ffp-contract=off -shared -fPIC -I EXPORT_DIR loop44_export.c \
 *        EXPORT_DIR/ctrl.c indices.c -o libloop44x.so -lm
 *
 * It exports the yardstick's entry points with the same signatures (loop44_run is the
 * loop below; the yardstick's own is renamed), so the benchmark drives both with the same
 * ctypes front end; plus ctrlx_steps, the bare controller on a recorded trace.
 */

#define loop44_run loop44_run_yardstick
#include "loop44.c"
#undef loop44_run

#include "ctrl.h"

int64_t loop44_run(const double *fp, const int64_t *ip, int64_t S, int64_t n, int64_t m,
                   const int64_t *seg_start, const double *seg_Ad, const double *seg_Bd,
                   const double *seg_Ed, const double *seg_C, const int64_t *seg_nin,
                   const int64_t *seg_nout,
                   const double *P_Phi, const double *P_Gu, const double *P_Gi,
                   const double *P_c, const double *P_g,
                   const double *ref, const double *d_in, const double *d_out,
                   double *y_out, double *eff)
{
    /* the controller's matrices are in ctrl_default_params */
    (void)m;
    (void)P_Phi;
    (void)P_Gu;
    (void)P_Gi;
    (void)P_c;
    (void)P_g;
    if (ip[I_HYST] != H_SERIES || (ip[I_HMETH] != HYST_EXACT && ip[I_HMETH] != HYST_EULER) ||
        n < 1 || S < 1 || (ip[I_DSTATE] != 0 && (ip[I_DIDX] < 0 || ip[I_DIDX] >= n)))
        return LOOP44_UNSUPPORTED;

    const int64_t N = ip[I_N];
    const double gamma = fp[F_GAMMA], alpha = fp[F_ALPHA], beta = fp[F_BETA];
    const double dexp = fp[F_DEXP], du = fp[F_DU], bound = fp[F_BOUND];
    const int exact = ip[I_HMETH] == HYST_EXACT;
    const int dstate = ip[I_DSTATE] != 0;
    const int64_t didx = ip[I_DIDX];

    int64_t max_out = 0, max_in = 0;
    for (int64_t s = 0; s < S; s++) {
        max_out = max64(max_out, seg_nout[s]);
        max_in = max64(max_in, seg_nin[s]);
    }
    const int64_t len_out = ring_size(max_out), len_in = ring_size(max_in);
    double *mem = calloc((size_t)(2 * n + len_out + len_in), sizeof(double));
    if (mem == NULL)
        return LOOP44_NOMEM;
    double *x = mem, *xn = x + n;
    const ring y_und = {xn + n, len_out - 1}, u_plant = {xn + n + len_out, len_in - 1};

    ctrl_state c;
    ctrl_init(&c, &ctrl_default_params);

    double w = 0.0, v_prev = 0.0;
    effort ef = {0.0, 0.0, 0.0, 0.0, 0, 0.0, 0.0, 0.0, 0.0};
    int64_t seg = 0;
    int64_t result = N;
    for (int64_t k = 0; k < N; k++) {
        while (seg + 1 < S && k >= seg_start[seg + 1])
            seg++;
        const double *Ad = seg_Ad + seg * n * n, *Bd = seg_Bd + seg * n;
        /* 1. measured output */
        ring_write(y_und, k, dot(seg_C + seg * n, x, n));
        double y = ring_read(y_und, k, seg_nout[seg]) + d_out[k];
        if (!(fabs(y) <= bound)) {
            result = k;
            break;
        }
        y_out[k] = y;
        /* 2.-8. the exported controller */
        double va = ctrl_step(&c, ref[k], y);
        double u = c.u;
        effort_step(&ef, k, u, va);
        /* 9. actuator: series hysteresis, disturbances */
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
        const double *Ed = seg_Ed + seg * n;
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
        effort_out(&ef, fp[F_DT], eff);
    return result;
}

/* The bare controller on a recorded trace: n samples of (r, y) in, the commands out. */
void ctrlx_steps(const double *r, const double *y, int64_t n, double *u)
{
    ctrl_state c;
    ctrl_init(&c, &ctrl_default_params);
    for (int64_t k = 0; k < n; k++) {
        ctrl_step(&c, r[k], y[k]);
        u[k] = c.u;
    }
}
