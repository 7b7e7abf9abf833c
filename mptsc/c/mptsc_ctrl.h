/* mptsc_ctrl: the MPTSC controller that is tuned, exported and run on the benches, in C99 -
 * the trajectory-set step (mptsc.kernel.select_index) and one loop sample around it
 * (mptsc.loop: schedule, target and controller state, moved bounds, adaptive input set, the
 * step, integration, observer). No HAL, no static state, no malloc: the caller owns every
 * struct, so one build can run any number of controllers of its dimensions.
 *
 * One definition, two users: the C bench (hil/firmware) compiles this unit; `mptsc export
 * --format c-header` pastes it into the header it writes, after the dimensions and before
 * the tables. Its NumPy mirror, mptsc.c_mirror, is the host's reference of every build
 * (tests compare them bit for bit).
 *
 * Build configuration: defined before this header, or in "mptsc_ctrl_config.h" (included
 * when MPTSC_PC is not defined):
 *   MPTSC_PC        controller states pc (model states pm, + 1 in input-rate form)
 *   MPTSC_PO        observer states po (pm, or pm + 1 with the input disturbance d last)
 *   MPTSC_NP        prediction points;  MPTSC_NU  candidate inputs
 *   MPTSC_M         weighted rows of the cost factor F (Q = F^T F)
 *   MPTSC_N_MODELS  local models (1 .. ; one table set each)
 *   MPTSC_STEP_DOUBLE  the step in double (default: float32)
 *   MPTSC_LOOP_FLOAT   the loop in float32 (default: double)
 *   MPTSC_API       linkage of the functions (default extern; the exported header: static)
 *
 * Precision, stated per build by two types:
 *   mptsc_real_t   the step: its tables, the candidates and state box it sees, z and x_f
 *                  rounded to it at the call, every cost and violation.
 *   mptsc_lreal_t  the loop around it: schedule, target x_f, controller state z, moved
 *                  bounds (rounded to mptsc_real_t when stored), the adaptive candidates (the
 *                  step sees their mptsc_real_t copies; the chosen v is the mptsc_lreal_t
 *                  candidate), integration and clipping, the observer, every loop constant.
 *   The C bench: mptsc_lreal_t double, mptsc_real_t float32 (STEP=double: double, the
 *   Python loop's bits). The exported header: float32 both (a single-precision FPU).
 * Arithmetic is IEEE in the operation order written here; build with -ffp-contract=off (no
 * fused multiply-add), as the references assume. Units: positions and u in %, v in %/s (rate
 * form), dt in s.
 */
#ifndef MPTSC_CTRL_H
#define MPTSC_CTRL_H

#ifndef MPTSC_PC
#include "mptsc_ctrl_config.h"
#endif

#include <math.h>

#ifndef MPTSC_API
#define MPTSC_API
#endif

/* MPTSC_SAFE_MAGNITUDE: |prediction| below which the step skips its finiteness checks;
 * MPTSC_MARGIN, MPTSC_TINY, MPTSC_MARGIN_LIMIT: the feasible input interval's relative and
 * absolute margins (about 450 and 1700 ulp of the magnitudes involved) and the largest margin
 * it is claimed with */
#ifdef MPTSC_STEP_DOUBLE
typedef double mptsc_real_t;
#define MPTSC_SAFE_MAGNITUDE 1e300
#define MPTSC_MARGIN 1e-13
#define MPTSC_TINY 1e-300
#define MPTSC_MARGIN_LIMIT 1e290
#else
typedef float mptsc_real_t;
#define MPTSC_SAFE_MAGNITUDE 1e30f
#define MPTSC_MARGIN 1e-4f
#define MPTSC_TINY 1e-36f
#define MPTSC_MARGIN_LIMIT 1e25f
#endif
#ifdef MPTSC_LOOP_FLOAT
typedef float mptsc_lreal_t;
#else
typedef double mptsc_lreal_t;
#endif

/* schedule thresholds held (C has no empty arrays: one unused with one model) */
#define MPTSC_N_THRESH (MPTSC_N_MODELS > 1 ? MPTSC_N_MODELS - 1 : 1)

/* One local model's step tables (mptsc.kernel.ControllerTables; built on a host or by the
 * bench at START, then loaded with mptsc_tables_load). */
typedef struct mptsc_tables {
    mptsc_real_t phi[MPTSC_NP][MPTSC_PC][MPTSC_PC]; /* free response Phi_l */
    mptsc_real_t gamma[MPTSC_NP][MPTSC_PC];         /* input response Gamma_l */
    mptsc_real_t factor[MPTSC_M][MPTSC_PC];         /* F, Q = F^T F */
    mptsc_real_t gamma_f[MPTSC_NP][MPTSC_M];        /* F Gamma_l */
    mptsc_real_t weights[MPTSC_NP];                 /* dt_J lambda^l */
    mptsc_real_t reach[MPTSC_NP][MPTSC_PC];         /* max|u| |Gamma_l| */
    mptsc_real_t r, zeta;
} mptsc_tables_t;

/* doubles in the flat layout mptsc_tables_load reads: phi, gamma, factor, gamma_f, weights,
 * reach (row-major, in that order), r, zeta (mptsc.c_unit.pack_tables writes it) */
#define MPTSC_TABLES_DOUBLES (MPTSC_NP * MPTSC_PC * MPTSC_PC + MPTSC_NP * MPTSC_PC + MPTSC_M * MPTSC_PC \
                              + MPTSC_NP * MPTSC_M + MPTSC_NP + MPTSC_NP * MPTSC_PC + 2)

/* What the local models share, at rest: the candidates (rates v in input-rate form, else
 * inputs u; an adaptive set holds its coarse grid and the fine values at v = 0) and the
 * controller-state box (+-HUGE_VAL where unbounded). */
typedef struct mptsc_set {
    mptsc_lreal_t inputs[MPTSC_NU];
    mptsc_lreal_t x_min[MPTSC_PC], x_max[MPTSC_PC];
} mptsc_set_t;

/* The loop constants: mptsc.loop.LoopConstants field for field (the generators write both
 * from that tuple by name, so a field missing here does not compile). Deviation form: z and
 * the observer are relative to the operating point (x_op, u_op). */
typedef struct mptsc_loop {
    /* observer, predictor form: xhat <- Phi xhat + Gamma (u - u_op) + L ((y - x_op) - xhat1) */
    mptsc_lreal_t obs_phi[MPTSC_PO][MPTSC_PO];
    mptsc_lreal_t obs_gamma[MPTSC_PO];
    mptsc_lreal_t obs_L[MPTSC_PO];
    mptsc_lreal_t target[MPTSC_N_MODELS][MPTSC_PC]; /* x_f = (ref - x_op) target[m] */
    mptsc_lreal_t thresholds[MPTSC_N_THRESH];       /* schedule [% stroke], ascending */
    mptsc_lreal_t pattern[5]; /* adaptive set [n_coarse, step, lo, hi, ratio]; [0] = 0: fixed */
    mptsc_lreal_t x_op, u_op;                       /* operating point [%] */
    mptsc_lreal_t u_min, u_max;                     /* bounds of the applied input [%] */
    mptsc_lreal_t dt;                               /* sample time [s] */
    int input_rate;   /* the candidates are rates: u += v dt, clipped (else u = v) */
    int observer_on;  /* the controller sees xhat; must be 1 (the loop measures x1 only) */
    int shift_bounds; /* input-rate with d: the bounds of u + d move with d */
    mptsc_lreal_t position_limit, current_limit;    /* a bench's limits [%], [A] (not used here) */
} mptsc_loop_t;

/* One sample's candidates and state box as the step sees them (mptsc_real_t). */
typedef struct mptsc_candidates {
    mptsc_real_t inputs[MPTSC_NU];
    mptsc_real_t x_min[MPTSC_PC], x_max[MPTSC_PC];
    int bounded[MPTSC_PC]; /* the states with a finite bound, ascending */
    int n_bounded;
} mptsc_candidates_t;

typedef struct mptsc_work {
    mptsc_real_t b[MPTSC_NP][MPTSC_PC];
    mptsc_real_t z[MPTSC_NP][MPTSC_M];
    mptsc_real_t costs[MPTSC_NU];
    mptsc_real_t violation[MPTSC_NU];
} mptsc_work_t;

/* What one loop carries from sample to sample. */
typedef struct mptsc_loop_state {
    mptsc_lreal_t xhat[MPTSC_PO];  /* observer state (deviation) */
    mptsc_lreal_t u;               /* the controller's input [%] (the plant gets u + ff) */
    mptsc_lreal_t v_prev;          /* the candidate chosen last (rate or input) */
    int model;                     /* the local model of the last sample */
    int index;                     /* the candidate chosen last */
    mptsc_lreal_t inputs[MPTSC_NU]; /* the last sample's candidates (adaptive: placed at v_prev) */
    mptsc_candidates_t cand;       /* what the step saw */
    mptsc_work_t work;             /* scratch of mptsc_select */
} mptsc_loop_state_t;

/* The index into c->inputs of the input to apply at controller state x (MPTSC_PC) for the
 * target x_f (MPTSC_PC) with tables t: mptsc.kernel.select_index in mptsc_real_t, with the
 * operation order of mptsc.kernel.evaluate_candidates / choose_index (in double: the
 * kernel's index). */
MPTSC_API int mptsc_select(const mptsc_tables_t *t, const mptsc_candidates_t *c, const mptsc_real_t *x,
                           const mptsc_real_t *x_f, mptsc_work_t *w);

/* The local model that serves a sample: the number of the n ascending thresholds [% stroke]
 * that |ref_dev - x1_dev| reaches (ref_dev = ref - x_op, x1_dev = xhat1; mptsc.loop.schedule_index). */
MPTSC_API int mptsc_schedule_index(const mptsc_lreal_t *thresholds, int n, mptsc_lreal_t ref_dev, mptsc_lreal_t x1_dev);

/* t from MPTSC_TABLES_DOUBLES doubles (layout above), each rounded to mptsc_real_t. Returns 0,
 * or -1 if one is not finite (r, zeta included). */
MPTSC_API int mptsc_tables_load(mptsc_tables_t *t, const double *flat);

/* c: set's candidates and box rounded to mptsc_real_t, and the bounded states. */
MPTSC_API void mptsc_candidates_init(mptsc_candidates_t *c, const mptsc_set_t *set);

/* The adaptive set of pattern placed around v_prev into inputs (MPTSC_NU): the coarse grid,
 * then the fine values clipped to [lo, hi] (mptsc.adaptive_inputs.fill_adaptive_inputs). */
MPTSC_API void mptsc_fill_adaptive(const mptsc_lreal_t pattern[5], mptsc_lreal_t v_prev, mptsc_lreal_t *inputs);

/* 0 if c fits the compiled-in dimensions (observer on, MPTSC_PO = pm or pm + 1 with pm =
 * MPTSC_PC - input_rate, an adaptive pattern within MPTSC_NU), -1 otherwise. */
MPTSC_API int mptsc_loop_check(const mptsc_loop_t *c);

/* Start a loop at x1 = start [%] held by the applied input u_hold [%] (ff: the feed-forward
 * at the start reference, 0 without): u = u_hold - ff, xhat the model-0 equilibrium at start
 * plus the disturbance that explains u (mptsc.loop.start_estimate), v_prev = 0, model 0, the
 * candidates of set at rest. */
MPTSC_API void mptsc_loop_begin(const mptsc_loop_t *c, const mptsc_set_t *set, mptsc_loop_state_t *s,
                                mptsc_lreal_t start, mptsc_lreal_t u_hold, mptsc_lreal_t ff);

/* The controller half of one sample, the steps of mptsc.loop in their order:
 *   1. m = mptsc_schedule_index(|(ref - x_op) - xhat1|), tables[m];
 *   2. x_f = (ref - x_op) target[m]; z = [xhat_1..pm, (u - u_op) + d] (input-rate; without
 *      d: u - u_op; direct form: xhat);
 *   3. shift_bounds: the box of z's input entry = u_min/u_max - ff - u_op + d (bounds_moved);
 *   4. adaptive (pattern[0] > 0): s->inputs placed around v_prev, copied into s->cand;
 *   5. the step: s->index = mptsc_select(&tables[m], &s->cand, z, x_f); v = s->inputs[index];
 *   6. u = clip(u + v dt, u_min - ff, u_max - ff) in input-rate form, else u = v (integrate);
 *   7. the observer with this sample's y and the new u: xhat for the next sample.
 * tables: MPTSC_N_MODELS of them; y: measured x1 [%]; ref: reference [%]; ff: feed-forward
 * [%] (0 without). Returns the applied input u + ff [%]. */
MPTSC_API mptsc_lreal_t mptsc_loop_step(const mptsc_loop_t *c, const mptsc_tables_t *tables, mptsc_loop_state_t *s,
                                        mptsc_lreal_t y, mptsc_lreal_t ref, mptsc_lreal_t ff);

#endif /* MPTSC_CTRL_H */
