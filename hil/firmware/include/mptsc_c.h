/* The MPTSC in C: matrix exponential, prediction and cost tables, the per-sample step and
 * the controller half of one loop sample. No HAL, no CAN: the experiment runner
 * (experiment.h) and the tools call it.
 *
 * Mirrors mptsc.kernel (select_index, assemble_tables) and mptsc.prediction: tables are
 * computed in double at START from the received float32 parameters (one table set per local
 * model; mptsc_schedule picks the model per sample); the step runs in
 * real_t (float32, or double when built with -DBENCH_STEP_DOUBLE) with the operation order
 * of mptsc.kernel.evaluate_candidates / choose_index, so that in double it picks the same
 * index as the Python kernel (tests/hil/bench/test_firmware_mptsc.py).
 * mptsc_loop_step is one sample of the loop around the step (mptsc.loop; its precision is
 * stated there).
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
 * with the operation order of mptsc.loop.schedule_index; 0 with one model. */
int mptsc_schedule(double ref_dev, double x1_dev);

/* The index into bench_cfg.inputs of the input to apply at state x (BCFG_PC) for the
 * target state x_f (BCFG_PC); select_index of mptsc.kernel. */
int mptsc_select(const mptsc_tables_t *t, const real_t *x, const real_t *x_f, mptsc_work_t *w);

/* The local model that serves a sample for the schedule `thresholds` (n_thresholds of them,
 * ascending, % stroke): what mptsc_schedule does for bench_cfg.thresholds. */
int mptsc_schedule_in(const double *thresholds, int n_thresholds, double ref_dev, double x1_dev);

/* ------------------------------------------------------------------ one loop sample */

/* The constants of the loop around the step: the C twin of mptsc.loop.LoopConstants (same
 * names; the limits are the experiment runner's). Dimensions are the compiled-in ones
 * (BCFG_PC controller states, BCFG_PO observer states, BCFG_NU candidates); pm, the model
 * states, is BCFG_PC - 1 in input-rate form, else BCFG_PC, and the observer carries the input
 * disturbance d as its last state when BCFG_PO = pm + 1 (mptsc_loop_check). Arrays are
 * borrowed, not copied: mptsc_loop_from_cfg points them into bench_cfg. */
typedef struct mptsc_loop {
    /* observer, predictor form: x_hat <- Phi x_hat + Gamma (u - u_op) + L ((y - x_op) - x_hat1) */
    const double (*obs_phi)[BCFG_PO];  /* BCFG_PO x BCFG_PO */
    const double *obs_gamma, *obs_L;   /* BCFG_PO */
    const double (*target)[BCFG_PC];   /* target direction per model: x_f = (ref - x_op) target[m] */
    const double *thresholds;          /* schedule [% stroke], n_models - 1 ascending */
    int n_models;                      /* local models (1 .. BCFG_N_MODELS) */
    double pattern[5];  /* adaptive set [n_coarse, step, lo, hi, ratio]; pattern[0] = 0: fixed set */
    const double *inputs;              /* the candidate set (BCFG_NU; adaptive: at rest) */
    double x_op, u_op;                 /* operating point [%] */
    double u_min, u_max;               /* bounds of the applied input [%] */
    double dt;                         /* sample time [s] */
    int input_rate;   /* the candidates are rates v [%/s]: u += v dt, clipped (else u = v) */
    int observer_on;  /* the controller sees x_hat; must be 1 (a bench measures x1 only) */
    int shift_bounds; /* input-rate with d: the bounds of u + d move with d (bound the applied u) */
} mptsc_loop_t;

/* What one loop carries from sample to sample. */
typedef struct mptsc_loop_state {
    double xhat[BCFG_PO];    /* observer state (deviation from the operating point) */
    double u;                /* the controller's input [%] (the plant gets u + ff) */
    double v_prev;           /* the previous candidate chosen (rate or input) */
    int model;               /* the local model of the last sample */
    double inputs[BCFG_NU];  /* the candidates of the last sample (adaptive: placed at v_prev) */
    mptsc_work_t work;       /* scratch of mptsc_select */
} mptsc_loop_state_t;

/* The loop constants of the compiled-in configuration (arrays point into bench_cfg). */
void mptsc_loop_from_cfg(mptsc_loop_t *c);
/* 0 if *c fits the compiled-in dimensions (input_rate as BCFG_INPUT_RATE, observer on,
 * BCFG_PO = pm or pm + 1, 1 .. BCFG_N_MODELS models, an adaptive pattern within BCFG_NU),
 * -1 otherwise. */
int mptsc_loop_check(const mptsc_loop_t *c);

/* Start a loop at x1 = start [%] held by the applied input u_hold [%] (ff: the feed-forward
 * of the start reference, 0 without): u = u_hold - ff, x_hat the model-0 equilibrium at start
 * (plus the disturbance that explains u; mptsc.loop.start_estimate), v_prev = 0, model 0, the
 * candidates at rest. Double. */
void mptsc_loop_begin(const mptsc_loop_t *c, mptsc_loop_state_t *s, double start, double u_hold, double ff);

/* The controller half of one sample, the steps of mptsc.loop in their order:
 *   1. m = the schedule of |(ref - x_op) - x_hat1| (mptsc.loop.schedule_index), tables[m];
 *   2. the target x_f = (ref - x_op) target[m] and the controller state
 *      z = [x_hat1..pm, (u - u_op) + d] (input-rate; without d: u - u_op; direct form: x_hat);
 *   3. shift_bounds: tables[m].rx_min/rx_max[pm] = u_min/u_max - ff - u_op + d
 *      (mptsc.loop.bounds_moved; written into the tables, as tuning writes tables.x_min/x_max);
 *   4. adaptive (pattern[0] > 0): the candidates placed around v_prev (s->inputs;
 *      mptsc.adaptive_inputs.fill_adaptive_inputs) and their real_t copy into tables[m].rinputs;
 *   5. the step: v = s->inputs[mptsc_select(&tables[m], z, x_f)]; v_prev = v;
 *   6. u = clip(u + v dt, u_min - ff, u_max - ff) in input-rate form, else u = v
 *      (mptsc.loop.integrate);
 *   7. the observer update with this sample's y and the new u (mptsc.loop.observer_start plus
 *      the Phi x_hat terms in order): x_hat becomes the estimate for the next sample.
 * y: measured x1 [%]; ref: reference [%]; ff: feed-forward [%] (0 without; the C bench has
 * none). Returns the applied input u + ff [%]. No HAL call, no global state.
 * Precision: only the step runs in real_t (float32; double with -DBENCH_STEP_DOUBLE): the
 * tables' real_t copies, and z and x_f rounded to real_t at the call (its finiteness guard
 * adds the double reach table to |b| in double). Everything else is double: the schedule,
 * z and x_f, the moved bounds (rounded to real_t when stored in the tables), the adaptive
 * candidates (the step sees their real_t copies; v is the double candidate), the
 * integration and clipping, and the observer. */
double mptsc_loop_step(const mptsc_loop_t *c, mptsc_tables_t *tables, mptsc_loop_state_t *s,
                       double y, double ref, double ff);

/* Copy a double table out (for checks from the host): which 0 phi, 1 gamma, 2 factor,
 * 3 gamma_f, 4 weights, 5 reach; returns the number of values written (<= cap), -1 bad. */
int mptsc_table_copy(const mptsc_tables_t *t, int which, double *out, int cap);

/* sizes for hosts that allocate the structs themselves (ctypes) */
size_t mptsc_tables_sizeof(void);
size_t mptsc_work_sizeof(void);
int mptsc_real_bytes(void); /* 4 (float32 step) or 8 (double) */
int mptsc_n_models(void);   /* BCFG_N_MODELS */
size_t mptsc_loop_sizeof(void);
size_t mptsc_loop_state_sizeof(void);

#endif
