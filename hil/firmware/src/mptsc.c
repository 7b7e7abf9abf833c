/* MPTSC tables, step and loop sample (see mptsc_c.h; mirrors mptsc.kernel, mptsc.prediction
 * and mptsc.loop). */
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

int mptsc_schedule_in(const double *thresholds, int n_thresholds, double ref_dev, double x1_dev)
{
    /* mptsc.loop.schedule_index: same difference, same comparison */
    const double e = fabs(ref_dev - x1_dev);
    int m = 0, t;
    for (t = 0; t < n_thresholds; ++t)
        if (e >= thresholds[t]) m += 1;
    return m;
}

int mptsc_schedule(double ref_dev, double x1_dev)
{
    return mptsc_schedule_in(bench_cfg.thresholds, BCFG_N_MODELS - 1, ref_dev, x1_dev);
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

/* ------------------------------------------------------------------ one loop sample */
/* the input disturbance d: the observer's last state (present when BCFG_PO = pm + 1,
 * mptsc_loop_check; indexed so that a build without it has no out-of-bounds code) */
#define D_STATE (BCFG_PO - 1)

static int model_states(const mptsc_loop_t *c) { return c->input_rate ? BCFG_PC - 1 : BCFG_PC; }

void mptsc_loop_from_cfg(mptsc_loop_t *c)
{
    int i;
    memset(c, 0, sizeof *c);
    c->obs_phi = bench_cfg.obs_Phi;
    c->obs_gamma = bench_cfg.obs_Gamma;
    c->obs_L = bench_cfg.obs_L;
    c->target = bench_cfg.eq1;
    c->thresholds = bench_cfg.thresholds;
    c->n_models = BCFG_N_MODELS;
    for (i = 0; i < 5; ++i) c->pattern[i] = bench_cfg.pattern[i];
    c->inputs = bench_cfg.inputs;
    c->x_op = bench_cfg.x_op;
    c->u_op = bench_cfg.u_op;
    c->u_min = bench_cfg.u_min;
    c->u_max = bench_cfg.u_max;
    c->dt = bench_cfg.dt;
    c->input_rate = BCFG_INPUT_RATE;
    c->observer_on = 1;
    c->shift_bounds = BCFG_SHIFT_BOUNDS;
}

int mptsc_loop_check(const mptsc_loop_t *c)
{
    const int pm = model_states(c);
    if (!c->obs_phi || !c->obs_gamma || !c->obs_L || !c->target || !c->inputs) return -1;
    if (c->n_models < 1 || c->n_models > BCFG_N_MODELS || (c->n_models > 1 && !c->thresholds)) return -1;
    if (!c->observer_on || pm != BCFG_PM || (BCFG_PO != pm && BCFG_PO != pm + 1)) return -1;
    if (c->pattern[0] > 0.0 && !(c->pattern[0] >= 1.0 && c->pattern[0] <= (double)BCFG_NU)) return -1;
    return 0;
}

void mptsc_loop_begin(const mptsc_loop_t *c, mptsc_loop_state_t *s, double start, double u_hold, double ff)
{
    /* mptsc.loop.start_estimate: the model equilibrium at start (+ the disturbance that explains
     * the holding input) */
    const int pm = model_states(c);
    const double dstart = start - c->x_op;
    int i;
    s->u = u_hold - ff;
    for (i = 0; i < BCFG_PO; ++i) s->xhat[i] = 0.0;
    for (i = 0; i < pm; ++i) s->xhat[i] = dstart * c->target[0][i];
    if (BCFG_PO > pm && c->input_rate) s->xhat[D_STATE] = dstart * c->target[0][pm] - (s->u - c->u_op);
    s->v_prev = 0.0;
    s->model = 0;
    for (i = 0; i < BCFG_NU; ++i) s->inputs[i] = c->inputs[i];
}

/* mptsc.adaptive_inputs.fill_adaptive_inputs: coarse grid + fine grid around v_prev */
static void fill_adaptive(const double pattern[5], double v_prev, double *inputs)
{
    const int n_coarse = (int)pattern[0], last = n_coarse - 1, m = (BCFG_NU - n_coarse - 1) / 2;
    const double step = pattern[1], lo = pattern[2], hi = pattern[3];
    const double ratio = pattern[4], spacing = (hi - lo) / last;
    int i;
    for (i = 0; i < last; ++i) inputs[i] = i * spacing + lo;
    inputs[last] = hi;
    if (ratio == 0.0) {
        for (i = 0; i < BCFG_NU - n_coarse; ++i) {
            double c = v_prev + (i - m) * step;
            inputs[n_coarse + i] = c < lo ? lo : (c > hi ? hi : c);
        }
    } else { /* geometric: v_prev, v_prev +- step ratio^(k-1), by repeated multiplication */
        double d = step, c = v_prev;
        inputs[n_coarse + m] = c < lo ? lo : (c > hi ? hi : c);
        for (i = 1; i <= m; ++i) {
            c = v_prev + d;
            inputs[n_coarse + m + i] = c < lo ? lo : (c > hi ? hi : c);
            c = v_prev - d;
            inputs[n_coarse + m - i] = c < lo ? lo : (c > hi ? hi : c);
            d = d * ratio;
        }
    }
}

double mptsc_loop_step(const mptsc_loop_t *c, mptsc_tables_t *tables, mptsc_loop_state_t *s,
                       double y, double ref, double ff)
{
    const int pm = model_states(c);
    double z[BCFG_PC], x_f[BCFG_PC], xnew[BCFG_PO], v;
    real_t rz[BCFG_PC], rx_f[BCFG_PC];
    mptsc_tables_t *t;
    int i, k, idx;
    /* the scheduled model's tables and target, the controller state (mptsc.loop: schedule_index,
     * target_entry, state_entry, input_entry, bounds_moved) */
    s->model = mptsc_schedule_in(c->thresholds, c->n_models - 1, ref - c->x_op, s->xhat[0]);
    t = &tables[s->model];
    for (i = 0; i < BCFG_PC; ++i) x_f[i] = (ref - c->x_op) * c->target[s->model][i];
    for (i = 0; i < pm; ++i) z[i] = s->xhat[i];
    if (c->input_rate) {
        z[pm] = s->u - c->u_op;
        if (BCFG_PO > pm) {
            z[pm] += s->xhat[D_STATE];
            if (c->shift_bounds) {
                /* bound_applied_input: the u bounds of u + d move with the disturbance estimate */
                t->rx_min[pm] = (real_t)(c->u_min - ff - c->u_op + s->xhat[D_STATE]);
                t->rx_max[pm] = (real_t)(c->u_max - ff - c->u_op + s->xhat[D_STATE]);
            }
        }
    }
    if (c->pattern[0] > 0.0) {
        fill_adaptive(c->pattern, s->v_prev, s->inputs);
        for (i = 0; i < BCFG_NU; ++i) t->rinputs[i] = (real_t)s->inputs[i];
    }
    /* the step (real_t) */
    for (i = 0; i < BCFG_PC; ++i) { rz[i] = (real_t)z[i]; rx_f[i] = (real_t)x_f[i]; }
    idx = mptsc_select(t, rz, rx_f, &s->work);
    v = s->inputs[idx];
    s->v_prev = v;
    /* mptsc.loop.integrate */
    if (c->input_rate) {
        const double lo = c->u_min - ff, hi = c->u_max - ff;
        double un = s->u + v * c->dt;
        if (lo > un) un = lo;
        if (un > hi) un = hi;
        s->u = un;
    } else {
        s->u = v;
    }
    /* the observer, predictor form (mptsc.loop.observer_start, then the Phi x_hat terms in order) */
    {
        const double innovation = (y - c->x_op) - s->xhat[0];
        for (i = 0; i < BCFG_PO; ++i) {
            double sum = c->obs_gamma[i] * (s->u - c->u_op) + c->obs_L[i] * innovation;
            for (k = 0; k < BCFG_PO; ++k) sum += c->obs_phi[i][k] * s->xhat[k];
            xnew[i] = sum;
        }
        for (i = 0; i < BCFG_PO; ++i) s->xhat[i] = xnew[i];
    }
    return s->u + ff;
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
size_t mptsc_loop_sizeof(void) { return sizeof(mptsc_loop_t); }
size_t mptsc_loop_state_sizeof(void) { return sizeof(mptsc_loop_state_t); }
