/* The C bench's side of the MPTSC: matrix exponential, the prediction and cost tables of a
 * candidate built at START from the received float32 parameters (in double, one table set
 * per local model, mirroring mptsc.kernel.assemble_tables and mptsc.prediction), then
 * rounded into the shared controller unit's tables (mptsc_tables_load).
 *
 * The step and the loop around it are not here: they are the shared unit
 * mptsc/c/mptsc_ctrl.h (mptsc_select, mptsc_loop_step), the one C definition the exported
 * header carries too. Its precision on the bench (include/mptsc_ctrl_config.h): the loop in
 * double, the step in float32 (STEP=double: double). No HAL, no CAN.
 */
#ifndef MPTSC_C_H
#define MPTSC_C_H

#include <stddef.h>

#include "bench_cfg.h"
#include "mptsc_ctrl.h"

/* largest matrix mptsc_expm accepts */
#define MPTSC_EXPM_MAX 12

/* E = expm(A) for the n x n row-major A (n <= MPTSC_EXPM_MAX): Pade scaling and squaring
 * (degrees 3/5/7/9/13; degree and scaling as Al-Mohy & Higham 2009). Returns 0, or -1 for bad n / non-finite input. */
int mptsc_expm(int n, const double *A, double *E);

/* ZOH of dx/dt = A x + b u over t [s]: Phi (p x p), Gamma (p), via expm([[A, b], [0, 0]] t). */
int mptsc_zoh(int p, const double *A, const double *b, double t, double *Phi, double *Gamma);

/* Tables of one candidate (q11, q22, zeta, lambda, t_p as received) for the compiled-in local
 * controller model `model` (0 .. BCFG_N_MODELS - 1; tuning.sim.closed_loop.candidate_tables).
 * Returns 0, or -1 for a bad model index or a table that is not finite (bench answers BAD_VALUE). */
int mptsc_build_tables(mptsc_tables_t *t, int model, double q11, double q22, double zeta, double lam, double t_p);

/* Copy a table out (for checks from the host; exact in the double build): which 0 phi,
 * 1 gamma, 2 factor, 3 gamma_f, 4 weights, 5 reach; returns the number of values written
 * (<= cap), -1 bad. */
int mptsc_table_copy(const mptsc_tables_t *t, int which, double *out, int cap);

/* sizes for hosts that allocate the structs themselves (ctypes) */
size_t mptsc_tables_sizeof(void);
size_t mptsc_work_sizeof(void);
int mptsc_real_bytes(void); /* 4 (float32 step) or 8 (double) */
int mptsc_n_models(void);   /* BCFG_N_MODELS */
size_t mptsc_loop_sizeof(void);
size_t mptsc_loop_state_sizeof(void);
size_t mptsc_candidates_sizeof(void);
/* the loop constants and the candidate set of the compiled-in configuration (bench_cfg) */
const mptsc_loop_t *mptsc_bench_loop(void);
const mptsc_set_t *mptsc_bench_set(void);
/* mptsc_schedule_index with the compiled-in thresholds */
int mptsc_bench_schedule(double ref_dev, double x1_dev);
/* what a loop state holds after a sample (for checks from the host): out[0 .. BCFG_PO - 1]
 * xhat, then u, v_prev, model, index (BCFG_PO + 4 values) */
void mptsc_state_peek(const mptsc_loop_state_t *s, double *out);

#endif
