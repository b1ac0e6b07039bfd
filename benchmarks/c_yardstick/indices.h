/* Indices and status of one run, transcribed from tdeadrc (see indices.c). */
#ifndef TDEADRC_YARDSTICK_INDICES_H
#define TDEADRC_YARDSTICK_INDICES_H

#include <stdint.h>

/* entries before the windowed ones (tdeadrc.sim.metrics.BASE_METRICS) */
#define INDICES44_NBASE 6

/* (NBASE * 100 + NM) * 100 + NS: the layouts this file was written for, checked by the
 * caller */
int64_t indices44_layout(void);

/* metric_vector: y[0 .. n), ref (at least n samples), the metric settings ms (M_*), nw
 * window rows (t0, t1, kind); writes INDICES44_NBASE + nw entries to out */
void indices44_metrics(const double *y, int64_t n, const double *ref, double dt,
                       const double *ms, const double *windows, int64_t nw, double *out);

/* classify_run: st = (status code, step of divergence or -1); returns -1 (and writes
 * nothing) for the tracking-error mode, which is not transcribed, 0 otherwise */
int64_t indices44_status(const double *y, int64_t n_done, int64_t n_total, double dt,
                         const double *ss, int64_t st[2]);

#endif
