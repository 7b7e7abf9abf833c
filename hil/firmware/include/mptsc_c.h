/* The MPTSC in C: matrix exponential, prediction and cost tables, the per-sample step.
 *
 * Mirrors mptsc.kernel (select_index, assemble_tables) and mptsc.prediction: tables are
 * computed in double at START from the received float32 parameters (one table set per local
 * model; mptsc_schedule picks the model per sample); the step runs in
 * real_t (float32, or double when built with -DBENCH_STEP_DOUBLE) with the operation order
 * of mptsc.kernel.evaluate_candidates / choose_index, so that in double it picks the same
 * index as the Python kernel (tests/hil/bench/test_firmware_mptsc.py).
 */
#ifndef MPTSC_C_H
#define MPTSC_C_H

#include <stddef.h>

#include "bench_cfg.h"

#ifdef BENCH_STEP_DOUBLE
typedef double real_t;
#else
typedef float real_t;
#endif

/* largest matrix mptsc_expm accepts */
#define MPTSC_EXPM_MAX 12

/* E = expm(A) for the n x n row-major A (n <= MPTSC_EXPM_MAX): Pade scaling and squaring
 * (degrees 3/5/7/9/13; degree and scaling as Al-Mohy & Higham 2009). Returns 0, or -1 for bad n / non-finite input. */
int mptsc_expm(int n, const double *A, double *E);

/* ZOH of dx/dt = A x + b u over t [s]: Phi (p x p), Gamma (p), via expm([[A, b], [0, 0]] t). */
int mptsc_zoh(int p, const double *A, const double *b, double t, double *Phi, double *Gamma);

typedef struct mptsc_tables {
    /* double tables as mptsc.kernel.assemble_tables builds them */
    double phi[BCFG_NP][BCFG_PC][BCFG_PC];
    double gamma[BCFG_NP][BCFG_PC];
    double factor[BCFG_M][BCFG_PC];
    double gamma_f[BCFG_NP][BCFG_M];
    double weights[BCFG_NP];
    double reach[BCFG_NP][BCFG_PC];
    double r, zeta;
    /* what the step uses (real_t copies) */
    real_t rphi[BCFG_NP][BCFG_PC][BCFG_PC];
    real_t rgamma[BCFG_NP][BCFG_PC];
    real_t rfactor[BCFG_M][BCFG_PC];
    real_t rgamma_f[BCFG_NP][BCFG_M];
    real_t rweights[BCFG_NP];
    real_t rinputs[BCFG_NU];
    real_t rx_min[BCFG_PC], rx_max[BCFG_PC];
    real_t rr, rzeta;
    int bounded[BCFG_PC];
    int n_bounded;
} mptsc_tables_t;

typedef struct mptsc_work {
    real_t b[BCFG_NP][BCFG_PC];
    real_t z[BCFG_NP][BCFG_M];
    real_t square[BCFG_NU];
    real_t costs[BCFG_NU];
    real_t violation[BCFG_NU];
} mptsc_work_t;

/* Tables of one candidate (q11, q22, zeta, lambda, t_p as received) for the compiled-in local
 * controller model `model` (0 .. BCFG_N_MODELS - 1; tuning.sim.closed_loop.candidate_tables).
 * Returns 0, or -1 for a bad model index or a table that is not finite (bench answers BAD_VALUE). */
int mptsc_build_tables(mptsc_tables_t *t, int model, double q11, double q22, double zeta, double lam, double t_p);

/* The local model that serves a sample: the number of bench_cfg.thresholds [% stroke] that
 * |ref_dev - x1_dev| reaches (ref_dev = x_ref - x_op, x1_dev = the observer's x_hat1), in double
 * with the operation order of tuning.sim.closed_loop.schedule_index; 0 with one model. */
int mptsc_schedule(double ref_dev, double x1_dev);

/* The index into bench_cfg.inputs of the input to apply at state x (BCFG_PC) for the
 * target state x_f (BCFG_PC); select_index of mptsc.kernel. */
int mptsc_select(const mptsc_tables_t *t, const real_t *x, const real_t *x_f, mptsc_work_t *w);

/* Copy a double table out (for checks from the host): which 0 phi, 1 gamma, 2 factor,
 * 3 gamma_f, 4 weights, 5 reach; returns the number of values written (<= cap), -1 bad. */
int mptsc_table_copy(const mptsc_tables_t *t, int which, double *out, int cap);

/* sizes for hosts that allocate the structs themselves (ctypes) */
size_t mptsc_tables_sizeof(void);
size_t mptsc_work_sizeof(void);
int mptsc_real_bytes(void); /* 4 (float32 step) or 8 (double) */
int mptsc_n_models(void);   /* BCFG_N_MODELS */

#endif
