/* step-bench: time of the C MPTSC step (mptsc_select) per sample.
 *   step-bench N   reads N states (BCFG_PC doubles) then N targets from stdin, builds the
 *                  tables (local model 0) of q11 3, q22 1e-5, zeta 20, lambda 0.8, t_p 2 ms, runs the step over
 *                  the states repeatedly for >= 0.3 s and prints "ns_per_step CHECKSUM". */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "mptsc_c.h"

static mptsc_tables_t g_tables;
static mptsc_work_t g_work;
static mptsc_candidates_t g_cand;

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int main(int argc, char **argv)
{
    long n = argc > 1 ? strtol(argv[1], NULL, 0) : 0, k, reps = 0, checksum = 0;
    int i;
    mptsc_real_t *x, *xf;
    double t0, t;
    if (n <= 0) return 2;
    x = malloc(sizeof(mptsc_real_t) * (size_t)(n * BCFG_PC)); /* the tool, not the bench core */
    xf = malloc(sizeof(mptsc_real_t) * (size_t)(n * BCFG_PC));
    if (!x || !xf) return 1;
    for (k = 0; k < 2 * n * BCFG_PC; ++k) {
        double v;
        if (scanf("%lf", &v) != 1) return 3;
        if (k < n * BCFG_PC) x[k] = (mptsc_real_t)v; else xf[k - n * BCFG_PC] = (mptsc_real_t)v;
    }
    if (mptsc_build_tables(&g_tables, 0, 3.0, (double)1e-5f, 20.0, (double)0.8f, (double)0.002f) != 0) return 4;
    mptsc_candidates_init(&g_cand, &bench_cfg.set);
    t0 = now_s();
    do {
        for (k = 0; k < n; ++k) checksum += mptsc_select(&g_tables, &g_cand, x + k * BCFG_PC, xf + k * BCFG_PC, &g_work);
        reps++;
        t = now_s() - t0;
    } while (t < 0.3);
    i = (int)(checksum / reps);
    printf("%.1f %d\n", 1e9 * t / (double)(reps * n), i);
    free(x);
    free(xf);
    return 0;
}
