/* mptsc_ctrl: the MPTSC step and one loop sample (see mptsc_ctrl.h; mirrored by mptsc.c_mirror). */
#ifndef MPTSC_CTRL_H
#include "mptsc_ctrl.h"
#endif

#ifdef MPTSC_STEP_DOUBLE
#define MPTSC_RABS fabs
#else
#define MPTSC_RABS fabsf
#endif
#ifdef MPTSC_LOOP_FLOAT
#define MPTSC_LABS fabsf
#else
#define MPTSC_LABS fabs
#endif
/* unrolling hints for GCC and clang (the loops over the dimensions are short and fixed; the
 * candidate loops are unrolled by two); other compilers ignore them */
#if defined(__GNUC__)
#define MPTSC_UNROLL_ALL _Pragma("GCC unroll 16")
#define MPTSC_UNROLL_TWO _Pragma("GCC unroll 2")
#else
#define MPTSC_UNROLL_ALL
#define MPTSC_UNROLL_TWO
#endif

static int mptsc_choose_index(const mptsc_real_t *costs, const mptsc_real_t *violation)
{
    /* mptsc.kernel.choose_index: the cheapest feasible candidate (first on ties), else the
     * least violation, then the least cost */
    const mptsc_real_t inf = (mptsc_real_t)INFINITY;
    int best = -1, j;
    mptsc_real_t best_cost = inf, best_violation;
    for (j = 0; j < MPTSC_NU; ++j) {
        const mptsc_real_t c = costs[j];
        if (violation[j] == (mptsc_real_t)0 && c < best_cost) { best = j; best_cost = c; }
    }
    if (best >= 0) return best;
    best = 0;
    best_violation = violation[0];
    best_cost = costs[0] < inf ? costs[0] : inf;
    for (j = 1; j < MPTSC_NU; ++j) {
        const mptsc_real_t v = violation[j];
        const mptsc_real_t c = costs[j] < inf ? costs[j] : inf;
        if (v < best_violation || (v == best_violation && c < best_cost)) {
            best = j;
            best_violation = v;
            best_cost = c;
        }
    }
    return best;
}

/* The point-by-point violation sums of every candidate (a step whose predictions are finite):
 * sum over l, then over the bounded states, of max(0, xh - hi, lo - xh), xh = b + u gamma. */
static void mptsc_summed_violation(const mptsc_tables_t *t, const mptsc_candidates_t *c, const mptsc_work_t *w,
                                   mptsc_real_t *violation)
{
    int l, n, j;
    for (j = 0; j < MPTSC_NU; ++j) violation[j] = (mptsc_real_t)0;
    for (l = 0; l < MPTSC_NP; ++l) {
        for (n = 0; n < c->n_bounded; ++n) {
            const int ii = c->bounded[n];
            const mptsc_real_t bl = w->b[l][ii], g = t->gamma[l][ii], lo = c->x_min[ii], hi = c->x_max[ii];
            for (j = 0; j < MPTSC_NU; ++j) {
                const mptsc_real_t xh = bl + c->inputs[j] * g, a = xh - hi, d = lo - xh;
                mptsc_real_t v = 0;
                if (a > v) v = a;
                if (d > v) v = d;
                violation[j] += v;
            }
        }
    }
}

/* The feasible input interval of a step whose predictions are finite (mptsc.kernel's
 * _feasible_interval in this precision): every u with in[0] < u < in[1] keeps every bounded
 * prediction fl(b + fl(u gamma)) within its bounds, every finite u < out[0] or u > out[1] has
 * one outside. fl(b + fl(u gamma)) is monotone in u, so per point and bounded state the inputs
 * it keeps within [lo, hi] form an interval with ends (lo - b)/gamma, (hi - b)/gamma up to
 * rounding; the margin MPTSC_MARGIN (|b| + |lo| + |hi|) / |gamma| exceeds that rounding (a few
 * ulp of those magnitudes) by more than 100x. Returns 0 when nothing can be claimed (bounds
 * NaN or crossed, gamma too small to invert): the caller sums. Divisions: one per point and
 * bounded state, none per candidate. */
static int mptsc_feasible_interval(const mptsc_tables_t *t, const mptsc_candidates_t *c, const mptsc_work_t *w,
                                   mptsc_real_t in[2], mptsc_real_t out[2])
{
    const mptsc_real_t inf = (mptsc_real_t)INFINITY, zero = (mptsc_real_t)0;
    mptsc_real_t lower = -inf, upper = inf, spread = zero, scale_max = zero, scale_min = inf, m, cap;
    int derived = 1, l, n;
    for (l = 0; l < MPTSC_NP; ++l) {
        for (n = 0; n < c->n_bounded; ++n) {
            const int ii = c->bounded[n];
            const mptsc_real_t lo = c->x_min[ii], hi = c->x_max[ii], bl = w->b[l][ii], g = t->gamma[l][ii];
            mptsc_real_t inv, scale, size, t_lo, t_hi;
            if (!(lo <= hi)) derived = 0;
            if (g == zero) { /* xh = b for every finite u: all inside or all outside */
                if (!(lo <= bl && bl <= hi)) lower = inf;
                continue;
            }
            inv = (mptsc_real_t)1 / g;
            scale = MPTSC_RABS(inv);
            size = MPTSC_RABS(bl) + (lo > -inf ? MPTSC_RABS(lo) : zero) + (hi < inf ? MPTSC_RABS(hi) : zero);
            if (size * scale > spread) spread = size * scale;
            if (scale > scale_max) scale_max = scale;
            if (scale < scale_min) scale_min = scale;
            t_lo = (lo - bl) * inv;
            t_hi = (hi - bl) * inv;
            if ((t_lo < t_hi ? t_lo : t_hi) > lower) lower = t_lo < t_hi ? t_lo : t_hi;
            if ((t_lo > t_hi ? t_lo : t_hi) < upper) upper = t_lo > t_hi ? t_lo : t_hi;
        }
    }
    m = MPTSC_MARGIN * spread + MPTSC_TINY * scale_max + MPTSC_TINY;
    if (!(m < MPTSC_MARGIN_LIMIT)) derived = 0;
    cap = MPTSC_SAFE_MAGNITUDE * scale_min;
    in[0] = lower + m > -cap ? lower + m : -cap;
    in[1] = upper - m < cap ? upper - m : cap;
    out[0] = lower - m;
    out[1] = upper + m;
    return derived;
}

/* One candidate's term at one point: w (sum_q (z_q + u h_q)^2) + (r u) u, w = zeta where the
 * prediction of x1 crosses the reference (its offset a0 + u g0 from x_ref has the sign opposite
 * to side), else 1; with_effort 0 leaves the effort out (r = 0: it is +0 for every finite u,
 * and adding +0 changes at most the sign of a zero). */
static mptsc_real_t mptsc_term(mptsc_real_t u, mptsc_real_t a0, mptsc_real_t g0, mptsc_real_t side,
                               mptsc_real_t zeta, const mptsc_real_t *zq, const mptsc_real_t *hq, mptsc_real_t r,
                               int with_effort)
{
    const mptsc_real_t wt = (a0 + u * g0) * side < (mptsc_real_t)0 ? zeta : (mptsc_real_t)1;
    const mptsc_real_t e0 = zq[0] + u * hq[0];
    mptsc_real_t square = e0 * e0, term; /* = 0 + e0 e0: a square is never -0 */
    int q;
    MPTSC_UNROLL_ALL
    for (q = 1; q < MPTSC_M; ++q) {
        const mptsc_real_t e = zq[q] + u * hq[q];
        square += e * e;
    }
    term = wt * square;
    if (with_effort) term += r * u * u;
    return term;
}

/* The cost of every candidate, one pass over the candidates per point (the point's numbers in
 * registers, one load and store of the running cost per candidate and point):
 * costs[j] = sum_l weight_l term_l(u_j), added in the order of l (the mirror's and the kernel's
 * order; the first term is stored, not added to 0, which changes at most the sign of a zero). */
static void mptsc_costs(const mptsc_tables_t *t, const mptsc_candidates_t *c, const mptsc_work_t *w,
                        const mptsc_real_t *x, const mptsc_real_t *x_f, mptsc_real_t *costs)
{
    const mptsc_real_t x_ref = x_f[0], side = x[0] - x_ref, r = t->r, zeta = t->zeta;
    const mptsc_real_t *inputs = c->inputs;
    int l, q, j;
    for (l = 0; l < MPTSC_NP; ++l) {
        const mptsc_real_t weight = t->weights[l], a0 = w->b[l][0] - x_ref, g0 = t->gamma[l][0];
        mptsc_real_t zq[MPTSC_M], hq[MPTSC_M];
        for (q = 0; q < MPTSC_M; ++q) {
            zq[q] = w->z[l][q];
            hq[q] = t->gamma_f[l][q];
        }
        if (r != (mptsc_real_t)0) {
            if (l == 0) {
                MPTSC_UNROLL_TWO
                for (j = 0; j < MPTSC_NU; ++j) costs[j] = weight * mptsc_term(inputs[j], a0, g0, side, zeta, zq, hq, r, 1);
            } else {
                MPTSC_UNROLL_TWO
                for (j = 0; j < MPTSC_NU; ++j) costs[j] += weight * mptsc_term(inputs[j], a0, g0, side, zeta, zq, hq, r, 1);
            }
        } else {
            if (l == 0) {
                MPTSC_UNROLL_TWO
                for (j = 0; j < MPTSC_NU; ++j) costs[j] = weight * mptsc_term(inputs[j], a0, g0, side, zeta, zq, hq, r, 0);
            } else {
                MPTSC_UNROLL_TWO
                for (j = 0; j < MPTSC_NU; ++j) costs[j] += weight * mptsc_term(inputs[j], a0, g0, side, zeta, zq, hq, r, 0);
            }
        }
    }
}

MPTSC_API int mptsc_select(const mptsc_tables_t *t, const mptsc_candidates_t *c, const mptsc_real_t *x,
                           const mptsc_real_t *x_f, mptsc_work_t *w)
{
    const mptsc_real_t inf = (mptsc_real_t)INFINITY, zero = (mptsc_real_t)0;
    const mptsc_real_t *inputs = c->inputs;
    int safe = 1, l, i, k, q, j;
    /* per step, independent of the candidates: the free response b_l = Phi_l x and its
     * weighted error F (b_l - x_f) */
    for (l = 0; l < MPTSC_NP; ++l) {
        for (i = 0; i < MPTSC_PC; ++i) {
            mptsc_real_t s = 0;
            MPTSC_UNROLL_ALL
            for (k = 0; k < MPTSC_PC; ++k) s += t->phi[l][i][k] * x[k];
            w->b[l][i] = s;
            if (!(MPTSC_RABS(s) + t->reach[l][i] < MPTSC_SAFE_MAGNITUDE)) safe = 0;
        }
        for (q = 0; q < MPTSC_M; ++q) {
            mptsc_real_t s = 0;
            MPTSC_UNROLL_ALL
            for (k = 0; k < MPTSC_PC; ++k) s += t->factor[q][k] * (w->b[l][k] - x_f[k]);
            w->z[l][q] = s;
        }
    }
    mptsc_costs(t, c, w, x, x_f, w->costs);
    if (!safe) { /* every state, a non-finite prediction makes the candidate infeasible */
        for (j = 0; j < MPTSC_NU; ++j) w->violation[j] = zero;
        for (l = 0; l < MPTSC_NP; ++l) {
            for (i = 0; i < MPTSC_PC; ++i) {
                const mptsc_real_t bl = w->b[l][i], g = t->gamma[l][i], lo = c->x_min[i], hi = c->x_max[i];
                for (j = 0; j < MPTSC_NU; ++j) {
                    const mptsc_real_t xh = bl + inputs[j] * g;
                    if (!isfinite(xh)) w->violation[j] = inf;
                    else if (xh > hi) w->violation[j] += xh - hi;
                    else if (xh < lo) w->violation[j] += lo - xh;
                }
            }
        }
    } else if (c->n_bounded > 0) {
        /* inside the feasible interval: violation 0; finite beyond its outer ends: infeasible
         * (+inf; the choice among feasible candidates does not look at the sums); anything else
         * (within rounding of an end), or no candidate inside: the sums, as the reference has them */
        mptsc_real_t in[2], out[2];
        int inside = 0, band = 0;
        if (mptsc_feasible_interval(t, c, w, in, out)) {
            for (j = 0; j < MPTSC_NU; ++j) {
                const mptsc_real_t u = inputs[j];
                const int inner = u > in[0] && u < in[1];
                const int beyond = (u < out[0] || u > out[1]) && MPTSC_RABS(u) < inf;
                w->violation[j] = inner ? zero : inf;
                inside += inner;
                band += !(inner || beyond);
            }
        } else {
            band = 1;
        }
        if (band || !inside) mptsc_summed_violation(t, c, w, w->violation);
    } else {
        for (j = 0; j < MPTSC_NU; ++j) w->violation[j] = zero;
    }
    return mptsc_choose_index(w->costs, w->violation);
}

MPTSC_API int mptsc_schedule_index(const mptsc_lreal_t *thresholds, int n, mptsc_lreal_t ref_dev, mptsc_lreal_t x1_dev)
{
    const mptsc_lreal_t e = MPTSC_LABS(ref_dev - x1_dev);
    int m = 0, t;
    for (t = 0; t < n; ++t)
        if (e >= thresholds[t]) m += 1;
    return m;
}

static int mptsc_load(mptsc_real_t *out, const double *flat, int n)
{
    int i, bad = 0;
    for (i = 0; i < n; ++i) {
        if (!isfinite(flat[i])) bad = 1;
        out[i] = (mptsc_real_t)flat[i];
    }
    return bad;
}

MPTSC_API int mptsc_tables_load(mptsc_tables_t *t, const double *flat)
{
    int bad = 0;
    bad |= mptsc_load(&t->phi[0][0][0], flat, MPTSC_NP * MPTSC_PC * MPTSC_PC);
    flat += MPTSC_NP * MPTSC_PC * MPTSC_PC;
    bad |= mptsc_load(&t->gamma[0][0], flat, MPTSC_NP * MPTSC_PC);
    flat += MPTSC_NP * MPTSC_PC;
    bad |= mptsc_load(&t->factor[0][0], flat, MPTSC_M * MPTSC_PC);
    flat += MPTSC_M * MPTSC_PC;
    bad |= mptsc_load(&t->gamma_f[0][0], flat, MPTSC_NP * MPTSC_M);
    flat += MPTSC_NP * MPTSC_M;
    bad |= mptsc_load(t->weights, flat, MPTSC_NP);
    flat += MPTSC_NP;
    bad |= mptsc_load(&t->reach[0][0], flat, MPTSC_NP * MPTSC_PC);
    flat += MPTSC_NP * MPTSC_PC;
    bad |= mptsc_load(&t->r, flat, 1);
    bad |= mptsc_load(&t->zeta, flat + 1, 1);
    return bad ? -1 : 0;
}

MPTSC_API void mptsc_candidates_init(mptsc_candidates_t *c, const mptsc_set_t *set)
{
    int i;
    for (i = 0; i < MPTSC_NU; ++i) c->inputs[i] = (mptsc_real_t)set->inputs[i];
    c->n_bounded = 0;
    for (i = 0; i < MPTSC_PC; ++i) {
        c->x_min[i] = (mptsc_real_t)set->x_min[i];
        c->x_max[i] = (mptsc_real_t)set->x_max[i];
        if (isfinite(set->x_min[i]) || isfinite(set->x_max[i])) c->bounded[c->n_bounded++] = i;
    }
}

static mptsc_lreal_t mptsc_clip(mptsc_lreal_t c, mptsc_lreal_t lo, mptsc_lreal_t hi)
{
    return c < lo ? lo : (c > hi ? hi : c);
}

MPTSC_API void mptsc_fill_adaptive(const mptsc_lreal_t pattern[5], mptsc_lreal_t v_prev, mptsc_lreal_t *inputs)
{
    const int n_coarse = (int)pattern[0], last = n_coarse - 1, m = (MPTSC_NU - n_coarse - 1) / 2;
    const mptsc_lreal_t step = pattern[1], lo = pattern[2], hi = pattern[3];
    const mptsc_lreal_t ratio = pattern[4], spacing = (hi - lo) / (mptsc_lreal_t)last;
    int i;
    for (i = 0; i < last; ++i) inputs[i] = (mptsc_lreal_t)i * spacing + lo;
    inputs[last] = hi;
    if (ratio == (mptsc_lreal_t)0) {
        for (i = 0; i < MPTSC_NU - n_coarse; ++i)
            inputs[n_coarse + i] = mptsc_clip(v_prev + (mptsc_lreal_t)(i - m) * step, lo, hi);
    } else { /* geometric: v_prev, v_prev +- step ratio^(k-1), by repeated multiplication */
        mptsc_lreal_t d = step;
        inputs[n_coarse + m] = mptsc_clip(v_prev, lo, hi);
        for (i = 1; i <= m; ++i) {
            inputs[n_coarse + m + i] = mptsc_clip(v_prev + d, lo, hi);
            inputs[n_coarse + m - i] = mptsc_clip(v_prev - d, lo, hi);
            d = d * ratio;
        }
    }
}

static int mptsc_model_states(const mptsc_loop_t *c) { return c->input_rate ? MPTSC_PC - 1 : MPTSC_PC; }

/* the input disturbance d: the observer's last state (present when MPTSC_PO = pm + 1;
 * indexed so that a build without it has no out-of-bounds code) */
#define MPTSC_D_STATE (MPTSC_PO - 1)

MPTSC_API int mptsc_loop_check(const mptsc_loop_t *c)
{
    const int pm = mptsc_model_states(c);
    if (!c->observer_on || (MPTSC_PO != pm && MPTSC_PO != pm + 1)) return -1;
    if (c->pattern[0] > 0 && !(c->pattern[0] >= 2 && c->pattern[0] <= (mptsc_lreal_t)MPTSC_NU)) return -1;
    return 0;
}

MPTSC_API void mptsc_loop_begin(const mptsc_loop_t *c, const mptsc_set_t *set, mptsc_loop_state_t *s,
                                mptsc_lreal_t start, mptsc_lreal_t u_hold, mptsc_lreal_t ff)
{
    const int pm = mptsc_model_states(c);
    const mptsc_lreal_t dstart = start - c->x_op;
    int i;
    s->u = u_hold - ff;
    for (i = 0; i < MPTSC_PO; ++i) s->xhat[i] = 0;
    for (i = 0; i < pm; ++i) s->xhat[i] = dstart * c->target[0][i];
    if (MPTSC_PO > pm && c->input_rate) s->xhat[MPTSC_D_STATE] = dstart * c->target[0][pm] - (s->u - c->u_op);
    s->v_prev = 0;
    s->model = 0;
    s->index = 0;
    for (i = 0; i < MPTSC_NU; ++i) s->inputs[i] = set->inputs[i];
    mptsc_candidates_init(&s->cand, set);
}

MPTSC_API mptsc_lreal_t mptsc_loop_step(const mptsc_loop_t *c, const mptsc_tables_t *tables, mptsc_loop_state_t *s,
                                        mptsc_lreal_t y, mptsc_lreal_t ref, mptsc_lreal_t ff)
{
    const int pm = mptsc_model_states(c);
    const mptsc_lreal_t ref_dev = ref - c->x_op;
    mptsc_lreal_t xnew[MPTSC_PO], v;
    mptsc_real_t z[MPTSC_PC], x_f[MPTSC_PC];
    int i, k;
    /* 1-2. schedule, target, controller state (mptsc.loop: schedule_index, target_entry,
     * state_entry, input_entry) */
    s->model = mptsc_schedule_index(c->thresholds, MPTSC_N_MODELS - 1, ref_dev, s->xhat[0]);
    for (i = 0; i < MPTSC_PC; ++i) x_f[i] = (mptsc_real_t)(ref_dev * c->target[s->model][i]);
    for (i = 0; i < pm; ++i) z[i] = (mptsc_real_t)s->xhat[i];
    if (c->input_rate) {
        mptsc_lreal_t zu = s->u - c->u_op;
        if (MPTSC_PO > pm) {
            const mptsc_lreal_t d = s->xhat[MPTSC_D_STATE];
            zu += d;
            if (c->shift_bounds) { /* 3. bounds_moved */
                s->cand.x_min[pm] = (mptsc_real_t)(c->u_min - ff - c->u_op + d);
                s->cand.x_max[pm] = (mptsc_real_t)(c->u_max - ff - c->u_op + d);
            }
        }
        z[pm] = (mptsc_real_t)zu;
    }
    if (c->pattern[0] > 0) { /* 4. the adaptive set around the previous choice */
        mptsc_fill_adaptive(c->pattern, s->v_prev, s->inputs);
        for (i = 0; i < MPTSC_NU; ++i) s->cand.inputs[i] = (mptsc_real_t)s->inputs[i];
    }
    /* 5. the step */
    s->index = mptsc_select(&tables[s->model], &s->cand, z, x_f, &s->work);
    v = s->inputs[s->index];
    s->v_prev = v;
    /* 6. integrate */
    if (c->input_rate) {
        const mptsc_lreal_t lo = c->u_min - ff, hi = c->u_max - ff;
        mptsc_lreal_t un = s->u + v * c->dt;
        if (lo > un) un = lo;
        if (un > hi) un = hi;
        s->u = un;
    } else {
        s->u = v;
    }
    /* 7. the observer, predictor form (observer_start, then the Phi xhat terms in order) */
    {
        const mptsc_lreal_t innovation = (y - c->x_op) - s->xhat[0];
        for (i = 0; i < MPTSC_PO; ++i) {
            mptsc_lreal_t sum = c->obs_gamma[i] * (s->u - c->u_op) + c->obs_L[i] * innovation;
            for (k = 0; k < MPTSC_PO; ++k) sum += c->obs_phi[i][k] * s->xhat[k];
            xnew[i] = sum;
        }
        for (i = 0; i < MPTSC_PO; ++i) s->xhat[i] = xnew[i];
    }
    return s->u + ff;
}
