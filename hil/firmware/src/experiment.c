/* The experiment runner (see experiment.h): scenario, the per-sample loop around
 * mptsc_loop_step, limits, the int16 record. */
#include <math.h>
#include <string.h>

#include "experiment.h"

static void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }

void experiment_init(experiment_t *e, const bench_hal_t *hal)
{
    memset(e, 0, sizeof *e);
    e->hal = hal;
    e->status = EXP_IDLE;
}

int experiment_begin(experiment_t *e, const experiment_params_t *p, uint32_t scenario)
{
    double u0 = 0.0;
    int i;
    if (scenario >= (uint32_t)BCFG_N_SCEN) return -1;
    if (bench_cfg.sc_steps[scenario] > BCFG_MAX_SAMPLES) return -1;
    if (mptsc_loop_check(&bench_cfg.loop) != 0) return -1;
    /* every local model's tables (tuning.sim.sim_model.SimModel.prepare refuses the candidate
     * if any of them is not finite) */
    for (i = 0; i < BCFG_N_MODELS; ++i)
        if (mptsc_build_tables(&e->tables[i], i, p->q11, p->q22, p->zeta, p->lambda, p->t_p) != 0) return -1;
    if (e->hal->plant_begin(e->hal->ctx, bench_cfg.sc_start[scenario], &u0) != 0 || !isfinite(u0)) return -1;
    e->scenario = (int32_t)scenario;
    e->start = bench_cfg.sc_start[scenario];
    e->target = bench_cfg.sc_target[scenario];
    e->ff_start = bench_cfg.sc_ff_start[scenario];
    e->ff_target = bench_cfg.sc_ff_target[scenario];
    mptsc_loop_begin(&bench_cfg.loop, &bench_cfg.set, &e->ls, e->start, u0, e->ff_start);
    e->k = 0;
    e->n_total = bench_cfg.n_pre + bench_cfg.sc_steps[scenario];
    e->result.outcome = OUT_COMPLETE;
    e->result.limit = LIM_NONE;
    e->result.record_fault = 0;
    e->result.n_rec = 0;
    e->status = EXP_RUNNING;
    return 0;
}

static void stop(experiment_t *e, int outcome, int limit)
{
    e->hal->safe_state(e->hal->ctx);
    e->status = EXP_DONE;
    e->result.outcome = outcome;
    e->result.limit = limit;
}

static int store(uint8_t *p, double value, double scale)
{
    double raw = nearbyint(value / scale);
    if (!(raw >= -32768.0 && raw <= 32767.0)) return -1;
    put_u16(p, (uint16_t)(int16_t)raw);
    return 0;
}

int experiment_sample(experiment_t *e)
{
    const bench_hal_t *h = e->hal;
    double ref, ff, y, a, u;
    int32_t j;
    int limit = LIM_NONE;
    if (e->status != EXP_RUNNING) return e->status;
    ref = e->k < bench_cfg.n_pre ? e->start : e->target;
    ff = e->k < bench_cfg.n_pre ? e->ff_start : e->ff_target;
    y = h->read_position(h->ctx);
    a = h->read_current(h->ctx);
    u = mptsc_loop_step(&bench_cfg.loop, e->tables, &e->ls, y, ref, ff);
    j = e->k - bench_cfg.n_pre;
    if (j >= 0) {
        uint8_t *p = e->record + EXPERIMENT_SAMPLE_BYTES * j;
        if (store(p, ref, 0.005) | store(p + 2, y, 0.005) | store(p + 4, u, 0.005) | store(p + 6, a, 1e-4))
            e->result.record_fault = 1; /* must not clip silently */
        e->result.n_rec = j + 1;
    }
    if (!(fabs(y) <= bench_cfg.loop.position_limit)) limit = LIM_POSITION;
    else if (!(fabs(a) <= bench_cfg.loop.current_limit)) limit = LIM_CURRENT;
    if (limit != LIM_NONE) {
        stop(e, OUT_LIMIT_ABORT, limit);
        return e->status;
    }
    h->write_input(h->ctx, u);
    e->k++;
    if (!isfinite(e->ls.xhat[0]) || !(fabs(e->ls.xhat[0]) < 1e12)) {
        /* a diverging loop counts as a position limit; its last sample is dropped */
        if (j >= 0) e->result.n_rec = j;
        stop(e, OUT_LIMIT_ABORT, LIM_POSITION);
    } else if (e->k >= e->n_total) {
        stop(e, OUT_COMPLETE, LIM_NONE);
    }
    return e->status;
}

int experiment_abort(experiment_t *e, int outcome)
{
    if (e->status != EXP_RUNNING) {
        e->hal->safe_state(e->hal->ctx);
        return 0;
    }
    stop(e, outcome, LIM_NONE);
    return 1;
}

int experiment_status(const experiment_t *e) { return e->status; }

const experiment_result_t *experiment_result(const experiment_t *e) { return &e->result; }

const uint8_t *experiment_record(const experiment_t *e, size_t *n_bytes)
{
    if (n_bytes) *n_bytes = (size_t)e->result.n_rec * EXPERIMENT_SAMPLE_BYTES;
    return e->record;
}
