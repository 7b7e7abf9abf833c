/* The C bench's tables of a candidate (see mptsc_c.h; mirrors mptsc.kernel.assemble_tables
 * and mptsc.prediction), built in double and loaded into the shared unit's tables. */
#include <math.h>
#include <string.h>

#include "mptsc_c.h"

/* the tables in double, in mptsc_tables_load's flat layout (only doubles: no padding) */
typedef struct tables_d {
    double phi[BCFG_NP][BCFG_PC][BCFG_PC];
    double gamma[BCFG_NP][BCFG_PC];
    double factor[BCFG_M][BCFG_PC];
    double gamma_f[BCFG_NP][BCFG_M];
    double weights[BCFG_NP];
    double reach[BCFG_NP][BCFG_PC];
    double r, zeta;
} tables_d_t;
/* C99 static assertion: the struct is MPTSC_TABLES_DOUBLES doubles */
typedef char tables_d_is_flat[sizeof(tables_d_t) == MPTSC_TABLES_DOUBLES * sizeof(double) ? 1 : -1];

static int prediction(tables_d_t *t, int model, double t_p)
{
    const int p = BCFG_PC;
    double dt = t_p / BCFG_NP;
    int l;
#if BCFG_PREDICTION_EULER
    /* powers of [[I + A dt, b dt], [0, 1]] hold (Phi_l, Gamma_l) in their blocks */
    double step[BCFG_NE][BCFG_NE], power[BCFG_NE][BCFG_NE], tmp[BCFG_NE][BCFG_NE];
    int i, j, k;
    memset(step, 0, sizeof step);
    memset(power, 0, sizeof power);
    for (i = 0; i < BCFG_NE; ++i) { step[i][i] = 1.0; power[i][i] = 1.0; }
    for (i = 0; i < p; ++i) {
        for (j = 0; j < p; ++j) step[i][j] += bench_cfg.ctrl_A[model][i][j] * dt;
        step[i][p] = bench_cfg.ctrl_B[model][i] * dt;
    }
    for (l = 0; l < BCFG_NP; ++l) {
        for (i = 0; i < BCFG_NE; ++i)
            for (j = 0; j < BCFG_NE; ++j) {
                double s = 0.0;
                for (k = 0; k < BCFG_NE; ++k) s += step[i][k] * power[k][j];
                tmp[i][j] = s;
            }
        memcpy(power, tmp, sizeof power);
        for (i = 0; i < p; ++i) {
            for (j = 0; j < p; ++j) t->phi[l][i][j] = power[i][j];
            t->gamma[l][i] = power[i][p];
        }
    }
#else
    /* each point directly (repeated products of the one-interval map accumulate rounding) */
    for (l = 0; l < BCFG_NP; ++l)
        if (mptsc_zoh(p, &bench_cfg.ctrl_A[model][0][0], bench_cfg.ctrl_B[model], dt * (l + 1),
                      &t->phi[l][0][0], t->gamma[l]) != 0)
            return -1;
#endif
    return 0;
}

int mptsc_build_tables(mptsc_tables_t *out, int model, double q11, double q22, double zeta, double lam, double t_p)
{
    tables_d_t tables, *t = &tables;
    const int p = BCFG_PC;
    double q[BCFG_PC], umax = 0.0;
    int l, i, k, row, ramp;
    if (model < 0 || model >= BCFG_N_MODELS) return -1;
    if (!(t_p > 0.0) || !isfinite(t_p)) return -1;
    if (prediction(t, model, t_p) != 0) return -1;
    /* ramp_points (n > 0): Gamma_l - Gamma_(l - n) (mptsc.prediction.ramp_then_hold); from the
       last point down, so every Gamma_(l - n) read is still the held-rate one */
    ramp = bench_cfg.ramp_points[model];
    if (ramp < 0 || ramp > BCFG_NP) return -1;
    if (ramp > 0)
        for (l = BCFG_NP - 1; l >= ramp; --l)
            for (i = 0; i < p; ++i) t->gamma[l][i] -= t->gamma[l - ramp][i];
    for (i = 0; i < p; ++i) q[i] = bench_cfg.q_diag[i];
    q[0] = q11;
    q[1] = q22;
    memset(t->factor, 0, sizeof t->factor);
    for (row = 0; row < BCFG_M; ++row) t->factor[row][bench_cfg.active[row]] = sqrt(q[bench_cfg.active[row]]);
    for (l = 0; l < BCFG_NP; ++l)
        for (row = 0; row < BCFG_M; ++row) {
            double s = 0.0;
            for (k = 0; k < p; ++k) s += t->gamma[l][k] * t->factor[row][k];
            t->gamma_f[l][row] = s;
        }
    for (l = 0; l < BCFG_NP; ++l) t->weights[l] = (t_p / BCFG_NP) * pow(lam, (double)(l + 1));
    for (i = 0; i < BCFG_NU; ++i)
        if (fabs(bench_cfg.set.inputs[i]) > umax) umax = fabs(bench_cfg.set.inputs[i]);
    for (l = 0; l < BCFG_NP; ++l)
        for (i = 0; i < p; ++i) t->reach[l][i] = umax * fabs(t->gamma[l][i]);
    t->r = bench_cfg.r;
    t->zeta = zeta;
    /* finiteness as tuning.sim.sim_model.SimModel.prepare checks it */
    for (l = 0; l < BCFG_NP; ++l) {
        if (!isfinite(t->weights[l])) return -1;
        for (i = 0; i < p; ++i) {
            if (!isfinite(t->gamma[l][i]) || !isfinite(t->reach[l][i])) return -1;
            for (k = 0; k < p; ++k)
                if (!isfinite(t->phi[l][i][k])) return -1;
        }
        for (row = 0; row < BCFG_M; ++row)
            if (!isfinite(t->gamma_f[l][row])) return -1;
    }
    for (row = 0; row < BCFG_M; ++row)
        for (k = 0; k < p; ++k)
            if (!isfinite(t->factor[row][k])) return -1;
    /* into the shared unit's tables (rounded to mptsc_real_t) */
    return mptsc_tables_load(out, &t->phi[0][0][0]);
}

int mptsc_table_copy(const mptsc_tables_t *t, int which, double *out, int cap)
{
    const mptsc_real_t *src;
    int n, i;
    switch (which) {
    case 0: src = &t->phi[0][0][0]; n = BCFG_NP * BCFG_PC * BCFG_PC; break;
    case 1: src = &t->gamma[0][0]; n = BCFG_NP * BCFG_PC; break;
    case 2: src = &t->factor[0][0]; n = BCFG_M * BCFG_PC; break;
    case 3: src = &t->gamma_f[0][0]; n = BCFG_NP * BCFG_M; break;
    case 4: src = t->weights; n = BCFG_NP; break;
    case 5: src = &t->reach[0][0]; n = BCFG_NP * BCFG_PC; break;
    default: return -1;
    }
    if (n > cap) return -1;
    for (i = 0; i < n; ++i) out[i] = (double)src[i];
    return n;
}

const mptsc_loop_t *mptsc_bench_loop(void) { return &bench_cfg.loop; }
int mptsc_bench_schedule(double ref_dev, double x1_dev)
{
    return mptsc_schedule_index(bench_cfg.loop.thresholds, BCFG_N_MODELS - 1, ref_dev, x1_dev);
}
const mptsc_set_t *mptsc_bench_set(void) { return &bench_cfg.set; }

void mptsc_state_peek(const mptsc_loop_state_t *s, double *out)
{
    int i;
    for (i = 0; i < BCFG_PO; ++i) out[i] = (double)s->xhat[i];
    out[BCFG_PO] = (double)s->u;
    out[BCFG_PO + 1] = (double)s->v_prev;
    out[BCFG_PO + 2] = (double)s->model;
    out[BCFG_PO + 3] = (double)s->index;
}

size_t mptsc_tables_sizeof(void) { return sizeof(mptsc_tables_t); }
size_t mptsc_work_sizeof(void) { return sizeof(mptsc_work_t); }
int mptsc_real_bytes(void) { return (int)sizeof(mptsc_real_t); }
int mptsc_n_models(void) { return BCFG_N_MODELS; }
size_t mptsc_loop_sizeof(void) { return sizeof(mptsc_loop_t); }
size_t mptsc_loop_state_sizeof(void) { return sizeof(mptsc_loop_state_t); }
size_t mptsc_candidates_sizeof(void) { return sizeof(mptsc_candidates_t); }
