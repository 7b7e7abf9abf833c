/* The experiment runner: one scenario of the compiled-in table (pre-roll at the start
 * position, then the step to the target), the 10 kHz loop around mptsc_loop_step, the
 * position / current limits and the int16 record - whatever protocol drives it. bench.c
 * drives it for mptsc-bench-1.0 over CAN; another protocol (e.g. XCP) calls the same five
 * functions:
 *
 *   experiment_begin(e, &params, scenario)  tables of every local model, pre-positioning,
 *                                           loop start; 0, or -1 (nothing runs)
 *   experiment_sample(e)                    one sample (every 100 us); EXP_RUNNING while
 *                                           samples are due, EXP_DONE once it has stopped
 *   experiment_abort(e, outcome)            stop now (OUT_HOST_ABORT, OUT_WATCHDOG_ABORT)
 *   experiment_result(e)                    why it stopped, the samples recorded so far
 *   experiment_record(e, &n_bytes)          the record
 *
 * Plant I/O through the HAL's plant entries (bench_hal.h); the runner calls safe_state
 * whenever a run stops (complete, limit, abort). It has no clock, no CAN and no protocol
 * state: leases, watchdog timing, replies and upload are the protocol's. No malloc.
 */
#ifndef EXPERIMENT_H
#define EXPERIMENT_H

#include <stddef.h>
#include <stdint.h>

#include "bench_cfg.h"
#include "bench_hal.h"
#include "mptsc_c.h"

/* the record: per sample 8 bytes, int16 little endian: reference, measured x1, applied u
 * [0.005 % per LSB] and coil current [1e-4 A per LSB] */
#define EXPERIMENT_SAMPLE_BYTES 8
#define EXPERIMENT_RECORD_BYTES (BCFG_MAX_SAMPLES * EXPERIMENT_SAMPLE_BYTES)

/* why a run stopped (the codes RESULT carries) */
enum bench_outcome { OUT_COMPLETE = 0, OUT_LIMIT_ABORT = 1, OUT_WATCHDOG_ABORT = 2, OUT_HOST_ABORT = 3, OUT_FAULT = 4 };
/* which limit stopped it */
enum bench_limit { LIM_NONE = 0, LIM_POSITION = 1, LIM_CURRENT = 2, LIM_INPUT = 3, LIM_RATE = 4 };
enum experiment_status { EXP_IDLE = 0, EXP_RUNNING = 1, EXP_DONE = 2 };

/* the decision variables of one experiment (the PARAM_* values, float32 as received, widened) */
typedef struct experiment_params {
    double q11, q22, zeta, lambda, t_p;
} experiment_params_t;

typedef struct experiment_result {
    int outcome;      /* enum bench_outcome (once EXP_DONE) */
    int limit;        /* enum bench_limit (OUT_LIMIT_ABORT) */
    int record_fault; /* a recorded value did not fit its int16: the record is not to be sent */
    int32_t n_rec;    /* samples in the record (so far, while running) */
} experiment_result_t;

typedef struct experiment {
    const bench_hal_t *hal;
    int status;                           /* enum experiment_status */
    int32_t scenario, k, n_total;         /* scenario index, sample, samples incl. pre-roll */
    double start, target;                 /* [%] */
    double ff_start, ff_target;           /* the feed-forward at start and target [%] */
    mptsc_loop_state_t ls;                /* observer, input, previous candidate, model */
    mptsc_tables_t tables[BCFG_N_MODELS]; /* one table set per local model (built by begin) */
    experiment_result_t result;
    uint8_t record[EXPERIMENT_RECORD_BYTES];
} experiment_t;

/* Everything forgotten (EXP_IDLE); hal: the plant entries are used. */
void experiment_init(experiment_t *e, const bench_hal_t *hal);
/* Start scenario `scenario` with the parameters *p: tables of every local model (refused if
 * one is not finite), the valve brought to the start (plant_begin), the loop started there.
 * 0: EXP_RUNNING; -1: bad scenario, tables or plant_begin (the previous status is kept). */
int experiment_begin(experiment_t *e, const experiment_params_t *p, uint32_t scenario);
/* One sample while EXP_RUNNING: read x1 and the current, mptsc_loop_step, record, limits,
 * write the input; returns the status afterwards (EXP_DONE: see experiment_result). A
 * diverging observer (|x_hat1| >= 1e12 or not finite) stops it as a position limit and drops
 * that sample from the record. */
int experiment_sample(experiment_t *e);
/* Safe state; a running experiment stops with `outcome` (OUT_HOST_ABORT, OUT_WATCHDOG_ABORT).
 * Returns 1 if one was running, 0 if not. */
int experiment_abort(experiment_t *e, int outcome);
int experiment_status(const experiment_t *e);
const experiment_result_t *experiment_result(const experiment_t *e);
/* the record (experiment_result()->n_rec samples); *n_bytes its length if n_bytes */
const uint8_t *experiment_record(const experiment_t *e, size_t *n_bytes);

#endif
