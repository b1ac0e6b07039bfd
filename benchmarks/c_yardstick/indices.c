/*
 * C transcription of what the numba batch computes for every run after its loop: the
 * performance indices (tdeadrc.sim.metrics.metric_vector: ITAE, IAE, ISE by the trapezoid
 * rule, rise and settling time, steady-state error, windowed overshoots and integrals) and
 * the status (tdeadrc.sim.status.classify_run: converged, oscillating or diverged).
 *
 * With these the C batch of the yardstick can deliver what a batch of tdeadrc delivers for
 * each set, so the two batches can be timed doing the same job.  As in loop44.c, every
 * floating-point operation is written in the order the compiled Python evaluates it, and
 * Python's max(a, b) / min(a, b) are written as the selections they are (b only if it is
 * strictly greater / smaller), so the results are bit-identical to the package's; the
 * settings arrive in the package's own vectors (layouts M_* and S_* below, mirrored from
 * metrics.py and status.py).
 *
 * Not transcribed: judging the tracking error y - r (status setting S_TRACK, for a
 * reference that still moves at the end of the run); indices44_status returns -1 for it.
 *
 * Built together with loop44.c (see bench_c_yardstick.build_library).
 */

#include <math.h>
#include <stdint.h>

#include "indices.h"

/* settings of metric_vector (tdeadrc.sim.metrics.M_*) */
enum {
    M_HORIZON = 0, M_FINAL, M_BAND, M_SETTLE_FROM, M_RISE_LOW, M_RISE_HIGH,
    M_SETTLE_TO_FINAL, M_SS_T0, M_SS_T1, M_SINGLE_MOVE, NM
};
/* kinds of a window row (t0, t1, kind) (tdeadrc.sim.metrics.W_*) */
enum { W_OVERSHOOT = 0, W_ITAE, W_IAE, W_ISE };
/* settings of classify_run (tdeadrc.sim.status.S_*) */
enum { S_SCALE = 0, S_TAIL, S_DECAY, S_GROWTH, S_SWING, S_REST, S_BAND, S_TRACK, NS };
/* status codes (tdeadrc.sim.status) */
enum { CONVERGED = 0, OSCILLATING = 1, DIVERGED = 2 };

int64_t indices44_layout(void) { return (INDICES44_NBASE * 100 + NM) * 100 + NS; }

/* samples k with t0 <= k dt <= t1 (metrics._window) */
static void window(int64_t n, double dt, double t0, double t1, int64_t *k0, int64_t *k1)
{
    int64_t a = (int64_t)ceil(t0 / dt - 1e-9);
    double b = floor(t1 / dt + 1e-9);
    *k0 = a > 0 ? a : 0;
    *k1 = b < (double)(n - 1) ? (int64_t)b : n - 1;
}

/* ITAE, IAE, ISE over [t0, t1], composite trapezoid rule (metrics._integrals) */
static void integrals(const double *y, int64_t n, const double *ref, double dt, double t0,
                      double t1, double out[3])
{
    int64_t k0, k1;
    window(n, dt, t0, t1, &k0, &k1);
    if (k1 <= k0) {
        out[0] = out[1] = out[2] = 0.0;
        return;
    }
    double e0 = ref[k0] - y[k0];
    double e1 = ref[k1] - y[k1];
    double s_t = 0.5 * ((double)k0 * dt * fabs(e0) + (double)k1 * dt * fabs(e1));
    double s_a = 0.5 * (fabs(e0) + fabs(e1));
    double s_s = 0.5 * (e0 * e0 + e1 * e1);
    for (int64_t k = k0 + 1; k < k1; k++) {
        double e = ref[k] - y[k];
        double a = fabs(e);
        s_t += (double)k * dt * a;
        s_a += a;
        s_s += e * e;
    }
    out[0] = s_t * dt;
    out[1] = s_a * dt;
    out[2] = s_s * dt;
}

static double first_crossing(const double *y, int64_t n, double dt, double level, double sgn,
                             int64_t k_from)
{
    for (int64_t k = k_from; k < n; k++) {
        if (sgn * y[k] >= sgn * level) {
            if (k == 0 || sgn * y[k - 1] >= sgn * level)
                return (double)k * dt;
            double frac = (level - y[k - 1]) / (y[k] - y[k - 1]);
            return ((double)(k - 1) + frac) * dt;
        }
    }
    return NAN;
}

static double rise_time(const double *y, int64_t n, double dt, double final, double low,
                        double high)
{
    double sgn = final > 0.0 ? 1.0 : -1.0;
    double t_lo = first_crossing(y, n, dt, low * final, sgn, 0);
    if (isnan(t_lo))
        return NAN;
    double t_hi = first_crossing(y, n, dt, high * final, sgn, (int64_t)(t_lo / dt));
    return t_hi - t_lo;
}

static double settling_time(const double *y, int64_t n, double dt, double final, double band,
                            double t0)
{
    double tol = band * fabs(final);
    int64_t c = (int64_t)ceil(t0 / dt - 1e-9);
    int64_t k0 = c > 0 ? c : 0;
    if (fabs(y[n - 1] - final) > tol)
        return NAN;
    int64_t last_out = -1;
    for (int64_t k = n - 1; k > k0 - 1; k--) {
        if (fabs(y[k] - final) > tol) {
            last_out = k;
            break;
        }
    }
    if (last_out < 0)
        return (double)k0 * dt;
    double a = fabs(y[last_out] - final) - tol;
    double b = fabs(y[last_out + 1] - final) - tol;
    double frac = a != b ? a / (a - b) : 1.0;
    return ((double)last_out + frac) * dt;
}

static double overshoot(const double *y, int64_t n, double dt, double final, double t0,
                        double t1, double reach)
{
    double sgn = final > 0.0 ? 1.0 : -1.0;
    int64_t k0, k1;
    window(n, dt, t0, t1, &k0, &k1);
    double peak = -INFINITY;
    for (int64_t k = k0; k < k1 + 1; k++)
        if (sgn * y[k] > peak)
            peak = sgn * y[k];
    /* a peak within reach (the settling band) below final reached it without
     * overshooting (0); further short never reached the set point (NaN, "not reached") */
    double rel = (peak - fabs(final)) / fabs(final);
    if (rel >= 0.0)
        return rel * 100.0;
    if (rel >= -reach)
        return 0.0;
    return NAN;
}

static double steady_state_error(const double *y, int64_t n, const double *ref, double dt,
                                 double t0, double t1)
{
    int64_t k0, k1;
    window(n, dt, t0, t1, &k0, &k1);
    if (k1 < k0)
        return NAN;
    double s = 0.0;
    for (int64_t k = k0; k < k1 + 1; k++)
        s += fabs(ref[k] - y[k]);
    return s / (double)(k1 - k0 + 1);
}

void indices44_metrics(const double *y, int64_t n, const double *ref, double dt,
                       const double *ms, const double *windows, int64_t nw, double *out)
{
    double final = ms[M_FINAL];
    int move = ms[M_SINGLE_MOVE] != 0.0;
    double itg[3];
    integrals(y, n, ref, dt, 0.0, ms[M_HORIZON], itg);
    out[0] = itg[0];
    out[1] = itg[1];
    out[2] = itg[2];
    if (move) {
        out[3] = rise_time(y, n, dt, final, ms[M_RISE_LOW], ms[M_RISE_HIGH]);
        double settle = ms[M_SETTLE_TO_FINAL] != 0.0 ? y[n - 1] : final;
        out[4] = settling_time(y, n, dt, settle, ms[M_BAND], ms[M_SETTLE_FROM]);
    } else {
        out[3] = NAN;
        out[4] = NAN;
    }
    out[5] = steady_state_error(y, n, ref, dt, ms[M_SS_T0], ms[M_SS_T1]);
    for (int64_t i = 0; i < nw; i++) {
        const double *w = windows + 3 * i;
        int kind = (int)w[2];
        if (kind == W_OVERSHOOT) {
            out[INDICES44_NBASE + i] = move ? overshoot(y, n, dt, final, w[0], w[1], ms[M_BAND]) : NAN;
        } else {
            integrals(y, n, ref, dt, w[0], w[1], itg);
            out[INDICES44_NBASE + i] = itg[kind - 1];
        }
    }
}

/* status.envelope: a1, a2, swing, window length, first sample of the second window */
static void envelope(const double *y, int64_t n, double dt, double tail_fraction,
                     double *a1, double *a2, double *swing, double *tw, int64_t *k2_out)
{
    double T = (double)(n - 1) * dt;
    double t0 = T * (1.0 - tail_fraction);
    double tm = 0.5 * (t0 + T);
    int64_t k1 = (int64_t)(t0 / dt) - 1;
    if (k1 < 1)
        k1 = 1;
    while (k1 < n && (double)k1 * dt < t0)
        k1++;
    int64_t k2 = (int64_t)(tm / dt) - 1;
    if (k2 < k1)
        k2 = k1;
    while (k2 < n && (double)k2 * dt < tm)
        k2++;
    double d1 = -1.0;
    for (int64_t k = k1; k < k2; k++) {
        double d = fabs(y[k] - y[k - 1]);
        if (d > d1)
            d1 = d;
    }
    double d2 = 0.0, lo = INFINITY, hi = -INFINITY;
    for (int64_t k = k2; k < n; k++) {
        double v = y[k];
        double d = fabs(v - y[k - 1]);
        if (d > d2)
            d2 = d;
        if (v < lo)
            lo = v;
        if (v > hi)
            hi = v;
    }
    *a1 = d1 >= 0.0 ? d1 / dt : -1.0;
    *a2 = d2 / dt;
    *swing = hi >= lo ? hi - lo : 0.0;
    *tw = T - tm;
    *k2_out = k2;
}

int64_t indices44_status(const double *y, int64_t n_done, int64_t n_total, double dt,
                         const double *ss, int64_t st[2])
{
    if (ss[S_TRACK] != 0.0)
        return -1;
    double scale = ss[S_SCALE];
    if (n_done < n_total) {
        st[0] = DIVERGED;
        st[1] = n_done;
        return 0;
    }
    double a1, a2, swing, tw;
    int64_t k2;
    envelope(y, n_total, dt, ss[S_TAIL], &a1, &a2, &swing, &tw, &k2);
    st[1] = -1;
    if (a2 <= ss[S_REST] * scale || swing <= ss[S_BAND] * scale) {
        st[0] = CONVERGED;
        return 0;
    }
    if (a1 < 0.0 || tw <= 0.0) {
        st[0] = OSCILLATING;
        return 0;
    }
    double sigma = log(a2 / (a1 > 1e-300 ? a1 : 1e-300)) / tw;
    if (sigma > ss[S_GROWTH]) {
        int64_t k_div = k2;
        for (int64_t k = k2; k < n_total; k++) {
            if (fabs(y[k] - y[k - 1]) / dt > a1) {
                k_div = k;
                break;
            }
        }
        st[0] = DIVERGED;
        st[1] = k_div;
        return 0;
    }
    if (sigma < -ss[S_DECAY] && swing <= ss[S_SWING] * scale) {
        st[0] = CONVERGED;
        return 0;
    }
    st[0] = OSCILLATING;
    return 0;
}
