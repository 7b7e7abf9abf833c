/* MPTSC tables and step (see mptsc_c.h; mirrors mptsc.kernel and mptsc.prediction). */
#include <math.h>
#include <string.h>

#include "mptsc_c.h"

/* |prediction| below which the step may skip the per-candidate finiteness check
 * (mptsc.kernel._SAFE_MAGNITUDE) */
#define SAFE_MAGNITUDE 1e300

static int prediction(mptsc_tables_t *t, int model, double t_p)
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

int mptsc_build_tables(mptsc_tables_t *t, int model, double q11, double q22, double zeta, double lam, double t_p)
{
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
        if (fabs(bench_cfg.inputs[i]) > umax) umax = fabs(bench_cfg.inputs[i]);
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
    /* real_t copies */
    for (l = 0; l < BCFG_NP; ++l) {
        for (i = 0; i < p; ++i) {
            for (k = 0; k < p; ++k) t->rphi[l][i][k] = (real_t)t->phi[l][i][k];
            t->rgamma[l][i] = (real_t)t->gamma[l][i];
        }
        for (row = 0; row < BCFG_M; ++row) t->rgamma_f[l][row] = (real_t)t->gamma_f[l][row];
        t->rweights[l] = (real_t)t->weights[l];
    }
    for (row = 0; row < BCFG_M; ++row)
        for (k = 0; k < p; ++k) t->rfactor[row][k] = (real_t)t->factor[row][k];
    for (i = 0; i < BCFG_NU; ++i) t->rinputs[i] = (real_t)bench_cfg.inputs[i];
    t->n_bounded = 0;
    for (i = 0; i < p; ++i) {
        t->rx_min[i] = (real_t)bench_cfg.x_min[i];
        t->rx_max[i] = (real_t)bench_cfg.x_max[i];
        if (isfinite(bench_cfg.x_min[i]) || isfinite(bench_cfg.x_max[i])) t->bounded[t->n_bounded++] = i;
    }
    t->rr = (real_t)t->r;
    t->rzeta = (real_t)t->zeta;
    return 0;
}

int mptsc_schedule(double ref_dev, double x1_dev)
{
    /* tuning.sim.closed_loop.schedule_index: same difference, same comparison */
    const double e = fabs(ref_dev - x1_dev);
    int m = 0, t;
    for (t = 0; t < BCFG_N_MODELS - 1; ++t)
        if (e >= bench_cfg.thresholds[t]) m += 1;
    return m;
}

static int choose_index(const real_t *costs, const real_t *violation)
{
    int best = -1, j;
    real_t best_cost = (real_t)INFINITY, best_violation;
    for (j = 0; j < BCFG_NU; ++j) {
        real_t c = costs[j];
        if (violation[j] == (real_t)0 && c < best_cost) { best = j; best_cost = c; }
    }
    if (best >= 0) return best;
    best = 0;
    best_violation = violation[0];
    best_cost = costs[0] < (real_t)INFINITY ? costs[0] : (real_t)INFINITY;
    for (j = 1; j < BCFG_NU; ++j) {
        real_t v = violation[j];
        real_t c = costs[j] < (real_t)INFINITY ? costs[j] : (real_t)INFINITY;
        if (v < best_violation || (v == best_violation && c < best_cost)) {
            best = j;
            best_violation = v;
            best_cost = c;
        }
    }
    return best;
}

int mptsc_select(const mptsc_tables_t *t, const real_t *x, const real_t *x_f, mptsc_work_t *w)
{
    const int p = BCFG_PC, m = BCFG_M, n_u = BCFG_NU;
    const real_t x_ref = x_f[0], side = x[0] - x_ref, r = t->rr, zeta = t->rzeta;
    const real_t *inputs = t->rinputs;
    int safe = 1, l, i, k, q, j, n;
    for (l = 0; l < BCFG_NP; ++l) {
        for (i = 0; i < p; ++i) {
            real_t s = 0;
            for (k = 0; k < p; ++k) s += t->rphi[l][i][k] * x[k];
            w->b[l][i] = s;
            if (!((double)fabs((double)s) + t->reach[l][i] < SAFE_MAGNITUDE)) safe = 0;
        }
        for (q = 0; q < m; ++q) {
            real_t s = 0;
            for (k = 0; k < p; ++k) s += t->rfactor[q][k] * (w->b[l][k] - x_f[k]);
            w->z[l][q] = s;
        }
    }
    for (j = 0; j < n_u; ++j) { w->costs[j] = 0; w->violation[j] = 0; }
    for (l = 0; l < BCFG_NP; ++l) {
        const real_t weight = t->rweights[l], a0 = w->b[l][0] - x_ref, g0 = t->rgamma[l][0];
        for (j = 0; j < n_u; ++j) w->square[j] = 0;
        for (q = 0; q < m; ++q) {
            const real_t zq = w->z[l][q], hq = t->rgamma_f[l][q];
            for (j = 0; j < n_u; ++j) {
                real_t e = zq + inputs[j] * hq;
                w->square[j] += e * e;
            }
        }
        for (j = 0; j < n_u; ++j) {
            const real_t u = inputs[j];
            const real_t wt = (a0 + u * g0) * side < (real_t)0 ? zeta : (real_t)1;
            w->costs[j] += weight * (wt * w->square[j] + r * u * u);
        }
        if (safe) {
            for (n = 0; n < t->n_bounded; ++n) {
                const int ii = t->bounded[n];
                const real_t bl = w->b[l][ii], g = t->rgamma[l][ii], lo = t->rx_min[ii], hi = t->rx_max[ii];
                for (j = 0; j < n_u; ++j) {
                    real_t xh = bl + inputs[j] * g, v = 0, a = xh - hi, c = lo - xh;
                    if (a > v) v = a;
                    if (c > v) v = c;
                    w->violation[j] += v;
                }
            }
        } else {
            for (i = 0; i < p; ++i) {
                const real_t bl = w->b[l][i], g = t->rgamma[l][i], lo = t->rx_min[i], hi = t->rx_max[i];
                for (j = 0; j < n_u; ++j) {
                    real_t xh = bl + inputs[j] * g;
                    if (!isfinite(xh)) w->violation[j] = (real_t)INFINITY;
                    else if (xh > hi) w->violation[j] += xh - hi;
                    else if (xh < lo) w->violation[j] += lo - xh;
                }
            }
        }
    }
    return choose_index(w->costs, w->violation);
}

int mptsc_table_copy(const mptsc_tables_t *t, int which, double *out, int cap)
{
    const double *src;
    int n;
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
    memcpy(out, src, sizeof(double) * (size_t)n);
    return n;
}

size_t mptsc_tables_sizeof(void) { return sizeof(mptsc_tables_t); }
size_t mptsc_work_sizeof(void) { return sizeof(mptsc_work_t); }
int mptsc_real_bytes(void) { return (int)sizeof(real_t); }
int mptsc_n_models(void) { return BCFG_N_MODELS; }
