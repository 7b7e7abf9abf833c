/* The compiled-in bench configuration: dimensions (macros) and data (bench_cfg).
 *
 * build/gen/bench_config.h is written by `mptsc export --format bench-c` from the same
 * resolved configuration the host hashes (IDENT config_hash); it defines the BCFG_* macros
 * and, where BENCH_CONFIG_DATA is defined (src/config.c only), the initializer of bench_cfg.
 * Units: positions and u in %, v in %/s, time in s, currents in A.
 */
#ifndef BENCH_CFG_H
#define BENCH_CFG_H

#include <stdint.h>

#include "bench_config.h"
#include "mptsc_ctrl.h"

#define BCFG_PM (BCFG_PC - (BCFG_INPUT_RATE ? 1 : 0)) /* model states */
#define BCFG_NE (BCFG_PC + 1)                         /* augmented size of the ZOH exponent */

/* local linear models (plant_models.identification.model_set): BCFG_N_MODELS of them, at most
 * BENCH_MAX_MODELS (fixed buffers: one table set per model, computed at START); model 0 is the
 * observer's and the sim port's plant. Per sample the model is the number of thresholds that
 * |(x_ref - x_op) - x_hat1| reaches (mptsc_schedule_index). */
#ifndef BCFG_N_MODELS
#define BCFG_N_MODELS 1
#endif
#ifndef BENCH_MAX_MODELS
#define BENCH_MAX_MODELS 8
#endif
#if BCFG_N_MODELS < 1 || BCFG_N_MODELS > BENCH_MAX_MODELS
#error "BCFG_N_MODELS must be within 1 .. BENCH_MAX_MODELS"
#endif

typedef struct bench_cfg {
    /* controller model of each local model (input-rate form if BCFG_INPUT_RATE) */
    double ctrl_A[BCFG_N_MODELS][BCFG_PC][BCFG_PC];
    double ctrl_B[BCFG_N_MODELS][BCFG_PC];
    /* the shared controller unit's constants (mptsc/c/mptsc_ctrl.h), generated from the
     * tuple the simulation and the emulators run (tuning.sim.closed_loop.loop_constants with
     * the bench's limits): observer, target direction of each model (x_f = (ref - x_op)
     * target[m]; model 0's also the sim port's equilibrium), schedule, adaptive pattern,
     * operating point, input bounds, dt, switches and limits */
    mptsc_loop_t loop;
    mptsc_set_t set;                 /* candidates at rest (v in %/s, or u in %), state box */
    /* controller.ramp_points of each model: a candidate rate acts for the first n prediction
     * points, then the input is held (mptsc.prediction.ramp_then_hold); 0: the whole horizon */
    int ramp_points[BCFG_N_MODELS];
    double q_diag[BCFG_PC];          /* Q diagonal; entries 0 and 1 replaced by q11, q22 */
    int active[BCFG_M];              /* rows of the weight factor F */
    double r;
    double u_ss_gain;                /* steady-state input per unit x1 (model 0) */
    double model_A[BCFG_PM][BCFG_PM]; /* identified model 0 (deviation form), sim port plant */
    double model_B[BCFG_PM];
    double sc_start[BCFG_N_SCEN], sc_target[BCFG_N_SCEN]; /* scenario table [%] */
    /* the static-map feed-forward at each scenario's start and target [%] (0 without
     * controller.static_map_feedforward; tuning.sim.closed_loop.feedforward) */
    double sc_ff_start[BCFG_N_SCEN], sc_ff_target[BCFG_N_SCEN];
    int32_t sc_steps[BCFG_N_SCEN];   /* recorded samples per scenario */
    int32_t n_pre;                   /* pre-roll samples (reference = start, not recorded) */
    double sim_noise_std;            /* sim port sensor noise [%] (0 = off) */
    uint32_t config_hash, dbc_hash;
    uint16_t base_id;
} bench_cfg_t;

extern const bench_cfg_t bench_cfg;

#endif
